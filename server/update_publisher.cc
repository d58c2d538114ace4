#include "server/update_publisher.h"

#include <utility>

#include "storage/core_records.h"

namespace moana::server {
namespace {

const char* EventName(core::TrackEventType type) {
  switch (type) {
    case core::TrackEventType::kConfirmed: return "confirmed";
    case core::TrackEventType::kLost: return "lost";
    case core::TrackEventType::kReidentified: return "reidentified";
    case core::TrackEventType::kDeleted: return "deleted";
  }
  return "unknown";
}

}  // namespace

UpdatePublisher::UpdatePublisher(std::shared_ptr<ResultSink> inner, http::UpdateHub* hub)
    : inner_(std::move(inner)), hub_(hub) {}

http::FrameUpdate UpdatePublisher::ToUpdate(const StepRecord& step, const char* kind) {
  LiveSpace space = LiveSpace::kGround;
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = space_.find(step.stream_id);
    if (it != space_.end()) space = it->second;
  }
  const bool image_space =
      space == LiveSpace::kImage || (space == LiveSpace::kMixed && !step.metric);
  http::FrameUpdate u;
  if (space == LiveSpace::kMixed) u.space = image_space ? "image_px" : "ground_m";
  u.stream_id = step.stream_id;
  u.kind = kind;
  u.frame_index = step.frame_index;
  u.timestamp_us = step.timestamp_us;
  u.points.reserve(step.result.points.size());
  for (const core::TrackPoint& p : step.result.points) {
    http::LivePoint lp;
    lp.track_id = p.track_id;
    lp.frame_index = p.frame_index;
    lp.timestamp_us = storage::ToMicros(p.timestamp_s);
    lp.x_m = image_space ? p.box.foot_x() : p.ground_m.x();
    lp.y_m = image_space ? p.box.foot_y() : p.ground_m.y();
    lp.confidence = p.confidence;
    lp.interpolated = p.interpolated;
    u.points.push_back(lp);
  }
  for (const core::TrackEvent& e : step.result.events) {
    u.events.push_back({e.track_id, EventName(e.type), storage::ToMicros(e.timestamp_s)});
  }
  return u;
}

void UpdatePublisher::OnStreamOpened(const StreamRecord& stream) {
  inner_->OnStreamOpened(stream);
  {
    std::lock_guard<std::mutex> lock(mu_);
    space_[stream.stream_id] = !stream.calibration.empty()        ? LiveSpace::kGround
                               : stream.self_calibration.empty() ? LiveSpace::kImage
                                                                 : LiveSpace::kMixed;
  }
  StepRecord open;
  open.stream_id = stream.stream_id;
  open.timestamp_us = stream.opened_unix_us;
  hub_->Publish(ToUpdate(open, "open"));
}

void UpdatePublisher::OnStep(const StepRecord& step) {
  inner_->OnStep(step);
  hub_->Publish(ToUpdate(step, "frame"));
}

void UpdatePublisher::OnStreamClosed(const StreamRecord& stream, const StepRecord& final_step) {
  inner_->OnStreamClosed(stream, final_step);
  StepRecord last = final_step;
  if (last.stream_id.empty()) last.stream_id = stream.stream_id;
  hub_->Publish(ToUpdate(last, "close"));
  std::lock_guard<std::mutex> lock(mu_);
  space_.erase(stream.stream_id);
}

void UpdatePublisher::OnSnapshot(const std::string& stream_id, int64_t last_frame_index,
                                 std::string blob) {
  inner_->OnSnapshot(stream_id, last_frame_index, std::move(blob));
}

absl::Status UpdatePublisher::Flush() { return inner_->Flush(); }

}  // namespace moana::server
