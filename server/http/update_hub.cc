#include "server/http/update_hub.h"

#include <algorithm>
#include <utility>

namespace moana::http {

UpdateHub::UpdateHub(int capacity) : capacity_(std::max(1, capacity)) {}

int64_t UpdateHub::Publish(FrameUpdate update) {
  absl::MutexLock lock(&mu_);
  if (closed_) return 0;
  update.seq = ++last_seq_;
  ring_.push_back(std::move(update));
  while (static_cast<int>(ring_.size()) > capacity_) ring_.pop_front();
  // absl::Mutex wakes the waiters whose Await condition now holds.
  return last_seq_;
}

UpdateHub::Read UpdateHub::WaitAfter(int64_t after, absl::Time deadline, int max_updates) {
  absl::MutexLock lock(&mu_);
  if (after < 0) after = last_seq_;
  auto ready = [this, after]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    return closed_ || last_seq_ > after;
  };
  mu_.AwaitWithDeadline(absl::Condition(&ready), deadline);
  Read r;
  r.closed = closed_;
  r.last_seq = last_seq_;
  if (last_seq_ <= after) return r;
  const int64_t oldest = ring_.empty() ? last_seq_ + 1 : ring_.front().seq;
  if (after + 1 < oldest) {
    r.behind = true;
    return r;
  }
  // ring_ holds consecutive numbers, so the first wanted one is at an offset.
  for (size_t i = static_cast<size_t>(after + 1 - oldest);
       i < ring_.size() && static_cast<int>(r.updates.size()) < max_updates; ++i) {
    r.updates.push_back(ring_[i]);
  }
  return r;
}

void UpdateHub::Close() {
  absl::MutexLock lock(&mu_);
  closed_ = true;
}

int64_t UpdateHub::last_seq() const {
  absl::MutexLock lock(&mu_);
  return last_seq_;
}

}  // namespace moana::http
