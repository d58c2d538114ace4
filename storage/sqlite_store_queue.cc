// SqliteTrackStore::Impl: the bounded write queue (Enqueue), tickets and
// waiting for them (WaitDurable, Flush), error records and health.
#include "storage/sqlite_store_impl.h"

#include <algorithm>
#include <string>

#include "absl/strings/str_cat.h"
#include "core/common/logging.h"
#include "storage/quoted_input.h"

namespace moana::storage {

using internal::Op;
using internal::QueuedBytes;

namespace {

// RecordErrorLocked logs at most one error this often.
constexpr absl::Duration kErrorLogInterval = absl::Seconds(10);

}  // namespace

namespace internal {

int64_t QueuedBytes(const Op& op) {
  const size_t n = sizeof(Op) + op.points.size() * sizeof(PointRecord) + op.stream_id.size() +
                   op.info.stream_id.size() + op.info.site.size() + op.info.camera_id.size() +
                   op.info.calibration.size() + op.info.self_calibration.size() +
                   op.info.options.size() + op.gallery.model.size() + op.snapshot.blob.size() +
                   op.text.size();
  return static_cast<int64_t>(n);
}

}  // namespace internal

// ---------------------------------------------------------------------------
// Queue.

absl::StatusOr<Ticket> SqliteTrackStore::Impl::Enqueue(Op op, size_t weight) {
  absl::MutexLock l(&mu_);
  if (!accepting_) {
    return absl::UnavailableError(absl::StrCat(options_.path, ": the track store is closed"));
  }
  if (!health_.writer_status.ok()) return health_.writer_status;
  if (op.kind != Op::Kind::kOpenStream && !known_streams_.contains(op.stream_id)) {
    return absl::NotFoundError(absl::StrCat("stream_id ", QuoteInput(op.stream_id),
                                            " is not open in the track store"));
  }
  const int64_t w = static_cast<int64_t>(weight);
  op.queued_bytes = QueuedBytes(op);
  const int64_t b = op.queued_bytes;
  auto has_room = [&]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    // An oversized write is admitted into an empty queue, so it is never
    // refused for good.
    return queue_.empty() ||
           (static_cast<int64_t>(queue_.size()) < options_.max_queue_items &&
            queued_points_ + w <= options_.max_queue_points &&
            queued_bytes_ + b <= options_.max_queue_bytes);
  };
  if (!has_room() && options_.enqueue_wait > absl::ZeroDuration()) {
    const absl::Time deadline = absl::Now() + options_.enqueue_wait;
    while (!has_room() && accepting_ && absl::Now() < deadline) {
      room_cv_.WaitWithDeadline(&mu_, deadline);
    }
    if (!accepting_) {
      return absl::UnavailableError(absl::StrCat(options_.path, ": the track store is closed"));
    }
  }
  if (!has_room()) {
    ++health_.rejected_full;
    std::string why = absl::StrCat(options_.path, ": the write queue is full (", queue_.size(),
                                   " writes, ", queued_points_, " points, ", queued_bytes_,
                                   " bytes waiting; max_queue_bytes ", options_.max_queue_bytes,
                                   ")");
    if (!health_.last_error.ok()) {
      absl::StrAppend(&why, "; last write error: ", health_.last_error.message());
    }
    return absl::ResourceExhaustedError(why);
  }
  if (op.kind == Op::Kind::kOpenStream) known_streams_.insert(op.stream_id);
  const bool was_empty = queue_.empty();
  op.ticket = ++next_ticket_;
  const Ticket ticket = op.ticket;
  queued_points_ += w;
  queued_bytes_ += b;
  queue_.push_back(std::move(op));
  if (was_empty || queued_points_ >= options_.batch_max_points ||
      static_cast<int64_t>(queue_.size()) >= options_.batch_max_items) {
    work_cv_.Signal();
  }
  return ticket;
}

absl::Status SqliteTrackStore::Impl::FailureSinceLocked(Ticket after, Ticket through) const {
  for (auto it = failures_.rbegin(); it != failures_.rend(); ++it) {
    if (it->hi > after && it->lo <= through) return it->status;
  }
  return absl::OkStatus();
}

absl::Status SqliteTrackStore::Impl::WaitDurable(Ticket ticket, absl::Time deadline) {
  absl::MutexLock l(&mu_);
  if (ticket <= 0 || ticket > next_ticket_) {
    return absl::InvalidArgumentError(absl::StrCat("ticket ", ticket, " was never issued"));
  }
  while (durable_through_ < ticket) {
    if (durable_cv_.WaitWithDeadline(&mu_, deadline) && durable_through_ < ticket) {
      return absl::DeadlineExceededError(absl::StrCat(
          options_.path, ": ticket ", ticket, " not yet committed (committed through ",
          durable_through_, ")"));
    }
  }
  for (auto it = failures_.rbegin(); it != failures_.rend(); ++it) {
    if (it->lo <= ticket && ticket <= it->hi) return it->status;
  }
  return absl::OkStatus();
}

absl::Status SqliteTrackStore::Impl::Flush(absl::Time deadline) {
  absl::MutexLock l(&mu_);
  const Ticket target = next_ticket_;
  flush_through_ = std::max(flush_through_, target);
  work_cv_.Signal();
  while (durable_through_ < target) {
    if (durable_cv_.WaitWithDeadline(&mu_, deadline) && durable_through_ < target) {
      return absl::DeadlineExceededError(
          absl::StrCat(options_.path, ": flush not finished by its deadline (",
                       target - durable_through_, " writes not yet committed)"));
    }
  }
  absl::Status s = FailureSinceLocked(flush_reported_through_, target);
  flush_reported_through_ = std::max(flush_reported_through_, target);
  return s;
}

void SqliteTrackStore::Impl::RecordErrorLocked(const absl::Status& s) {
  health_.last_error = s;
  health_.last_error_time = absl::Now();
  // At most one line per kErrorLogInterval: a full disk fails every write,
  // and the log is often on the same disk.
  if (health_.last_error_time - last_error_logged_ < kErrorLogInterval) {
    ++errors_not_logged_;
    return;
  }
  last_error_logged_ = health_.last_error_time;
  MOANA_LOG(ERROR) << "track store: " << s.ToString()
                   << (errors_not_logged_ > 0
                           ? absl::StrCat(" (", errors_not_logged_, " more errors not logged)")
                           : std::string());
  errors_not_logged_ = 0;
}

absl::StatusOr<int64_t> SqliteTrackStore::Impl::DurableFrameIndex(
    absl::string_view stream_id) const {
  absl::MutexLock l(&mu_);
  if (!known_streams_.contains(stream_id)) {
    return absl::NotFoundError(absl::StrCat("stream_id ", QuoteInput(stream_id), " is not known"));
  }
  auto it = durable_frame_.find(stream_id);
  return it == durable_frame_.end() ? -1 : it->second;
}

StoreHealth SqliteTrackStore::Impl::health() const {
  absl::MutexLock l(&mu_);
  StoreHealth h = health_;
  h.queued_items = static_cast<int64_t>(queue_.size());
  h.queued_points = queued_points_;
  h.queued_bytes = queued_bytes_;
  h.max_queued_bytes = options_.max_queue_bytes;
  h.durable_through = durable_through_;
  return h;
}

}  // namespace moana::storage
