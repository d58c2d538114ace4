#include "server/convert.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "proto/tracker_options_proto.h"

namespace moana::server {

absl::Status ApplyProtoTrackerOptions(const v1::TrackerOptions& p, core::TrackerOptions* o) {
  return proto::ApplyTrackerOptionsProto(p, "open.options.", o);
}

double TimestampSeconds(int64_t timestamp_us) { return static_cast<double>(timestamp_us) / 1e6; }

int64_t TimestampMicros(double timestamp_s) { return std::llround(timestamp_s * 1e6); }

namespace {

v1::DetectionStatus StatusToProto(core::DetectionStatus s) {
  switch (s) {
    case core::DetectionStatus::kTracked: return v1::DETECTION_STATUS_TRACKED;
    case core::DetectionStatus::kTentative: return v1::DETECTION_STATUS_TENTATIVE;
    case core::DetectionStatus::kOccluded: return v1::DETECTION_STATUS_OCCLUDED;
    case core::DetectionStatus::kRejected: return v1::DETECTION_STATUS_REJECTED;
  }
  return v1::DETECTION_STATUS_UNSPECIFIED;
}

v1::TrackEventType EventTypeToProto(core::TrackEventType t) {
  switch (t) {
    case core::TrackEventType::kConfirmed: return v1::TRACK_EVENT_TYPE_CONFIRMED;
    case core::TrackEventType::kLost: return v1::TRACK_EVENT_TYPE_LOST;
    case core::TrackEventType::kReidentified: return v1::TRACK_EVENT_TYPE_REIDENTIFIED;
    case core::TrackEventType::kDeleted: return v1::TRACK_EVENT_TYPE_DELETED;
  }
  return v1::TRACK_EVENT_TYPE_UNSPECIFIED;
}

}  // namespace

void SelfCalibrationToProto(const core::SelfCalibrationStatus& s, v1::SelfCalibration* out) {
  out->set_state(core::SelfCalibrationStateName(s.state));
  out->set_attempts(s.attempts);
  out->set_frame_index(s.frame_index);
  out->set_poles(s.poles);
  out->set_lean_poles(s.lean_poles);
  out->set_focal_px(s.focal_px);
  out->set_focal_sd_px(s.focal_sd_px);
  out->set_tilt_deg(s.tilt_deg);
  out->set_tilt_sd_deg(s.tilt_sd_deg);
  out->set_roll_deg(s.roll_deg);
  out->set_roll_sd_deg(s.roll_sd_deg);
  out->set_camera_height_m(s.camera_height_m);
  out->set_camera_height_sd_m(s.camera_height_sd_m);
  out->set_focal_from_prior(s.focal_from_prior);
  out->set_camera(s.camera);
  out->set_reason(s.reason);
}

v1::TrackEvent EventToProto(const core::TrackEvent& e) {
  v1::TrackEvent out;
  out.set_type(EventTypeToProto(e.type));
  out.set_track_id(e.track_id);
  out.set_frame_index(e.frame_index);
  out.set_timestamp_us(TimestampMicros(e.timestamp_s));
  out.set_timestamp_s(e.timestamp_s);
  return out;
}

void StepToProto(const core::StepResult& step, int64_t frame_index, bool has_camera,
                 v1::FrameResult* out) {
  for (const core::DetectionOutcome& d : step.detections) {
    v1::DetectionResult* r = out->add_detections();
    r->set_track_id(d.track_id);
    r->set_status(StatusToProto(d.status));
  }
  for (const core::TrackEvent& e : step.events) *out->add_events() = EventToProto(e);
  for (const core::TrackPoint& p : step.points) {
    v1::TrackPoint* q = out->add_points();
    q->set_track_id(p.track_id);
    q->set_frame_index(p.frame_index);
    q->set_timestamp_us(TimestampMicros(p.timestamp_s));
    q->set_timestamp_s(p.timestamp_s);
    v1::Box* b = q->mutable_box();
    b->set_left(p.box.left);
    b->set_top(p.box.top);
    b->set_width(p.box.width);
    b->set_height(p.box.height);
    q->set_has_ground(has_camera);
    q->set_ground_x_m(p.ground_m.x());
    q->set_ground_y_m(p.ground_m.y());
    q->set_confidence(p.confidence);
    q->set_interpolated(p.interpolated);
    q->set_backfilled(!p.interpolated && p.frame_index < frame_index);
  }
}

}  // namespace moana::server
