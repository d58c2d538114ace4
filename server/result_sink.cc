#include "server/result_sink.h"

namespace moana::server {

void InMemoryResultSink::OnStreamOpened(const StreamRecord& stream) {
  std::lock_guard<std::mutex> lock(mu_);
  opened_.push_back(stream);
}

void InMemoryResultSink::OnStep(const StepRecord& step) {
  std::lock_guard<std::mutex> lock(mu_);
  steps_[step.stream_id].push_back(step);
}

void InMemoryResultSink::OnStreamClosed(const StreamRecord& stream, const StepRecord& final_step) {
  std::lock_guard<std::mutex> lock(mu_);
  closed_.push_back(stream);
  steps_[stream.stream_id].push_back(final_step);
}

absl::Status InMemoryResultSink::Flush() {
  std::lock_guard<std::mutex> lock(mu_);
  ++flushes_;
  return absl::OkStatus();
}

std::vector<StreamRecord> InMemoryResultSink::opened() const {
  std::lock_guard<std::mutex> lock(mu_);
  return opened_;
}

std::vector<StreamRecord> InMemoryResultSink::closed() const {
  std::lock_guard<std::mutex> lock(mu_);
  return closed_;
}

std::vector<StepRecord> InMemoryResultSink::steps(const std::string& stream_id) const {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = steps_.find(stream_id);
  return it == steps_.end() ? std::vector<StepRecord>() : it->second;
}

int InMemoryResultSink::flushes() const {
  std::lock_guard<std::mutex> lock(mu_);
  return flushes_;
}

}  // namespace moana::server
