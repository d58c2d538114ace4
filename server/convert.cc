// proto <-> core conversion for the server (see convert.h).
#include "server/convert.h"

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdlib>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "proto/tracker_options_proto.h"

namespace moana::server {

absl::Status ApplyProtoTrackerOptions(const v1::TrackerOptions& p, core::TrackerOptions* o) {
  return proto::ApplyTrackerOptionsProto(p, "open.options.", o);
}

double TimestampSeconds(int64_t timestamp_us) { return static_cast<double>(timestamp_us) / 1e6; }

int64_t TimestampMicros(double timestamp_s) { return std::llround(timestamp_s * 1e6); }

int64_t NowUnixMicros() {
  return std::chrono::duration_cast<std::chrono::microseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

namespace {

absl::Status CheckOpenShape(const v1::OpenStream& open, int64_t max_frame_pixels) {
  if (!(open.frame_rate_hz() > 0) || !std::isfinite(open.frame_rate_hz())) {
    return absl::InvalidArgumentError(
        absl::StrCat("open.frame_rate_hz is ", open.frame_rate_hz(), ": must be > 0"));
  }
  if (open.image_width() < 0 || open.image_height() < 0 ||
      (open.image_width() == 0) != (open.image_height() == 0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("open.image_width x open.image_height ", open.image_width(), "x",
                     open.image_height(), ": both > 0, or both 0 (unknown)"));
  }
  if (static_cast<int64_t>(open.image_width()) * open.image_height() > max_frame_pixels) {
    return absl::InvalidArgumentError(absl::StrCat(
        "open.image_width x open.image_height ", open.image_width(), "x", open.image_height(),
        ": over the server's max_frame_pixels ", max_frame_pixels));
  }
  return absl::OkStatus();
}

absl::Status CheckBoxField(int i, const char* field, double v, bool positive) {
  if (!std::isfinite(v) || (positive && !(v > 0))) {
    return absl::InvalidArgumentError(absl::StrCat("frame.detections[", i, "].box.", field, " is ",
                                                   v, ": must be finite",
                                                   positive ? " and > 0" : ""));
  }
  return absl::OkStatus();
}

absl::Status CheckDetection(int i, const v1::Detection& d) {
  MOANA_RETURN_IF_ERROR(CheckBoxField(i, "left", d.box().left(), false));
  MOANA_RETURN_IF_ERROR(CheckBoxField(i, "top", d.box().top(), false));
  MOANA_RETURN_IF_ERROR(CheckBoxField(i, "width", d.box().width(), true));
  MOANA_RETURN_IF_ERROR(CheckBoxField(i, "height", d.box().height(), true));
  if (!std::isfinite(d.score())) {
    return absl::InvalidArgumentError(
        absl::StrCat("frame.detections[", i, "].score is ", d.score(), ": must be finite"));
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<StreamRecord> StreamRecordFromOpen(const v1::OpenStream& open,
                                                  const std::string& site,
                                                  const core::TrackerOptions& defaults,
                                                  int64_t max_frame_pixels,
                                                  bool export_galleries) {
  MOANA_RETURN_IF_ERROR(CheckOpenShape(open, max_frame_pixels));
  StreamRecord record;
  record.stream_id = open.stream_id();
  record.site = site;
  record.camera_id = open.camera_id();
  record.frame_rate_hz = open.frame_rate_hz();
  record.image_width = open.image_width();
  record.image_height = open.image_height();
  record.calibration = open.calibration();
  record.options = defaults;
  MOANA_RETURN_IF_ERROR(ApplyProtoTrackerOptions(open.options(), &record.options));
  record.options.frame_rate_hz = open.frame_rate_hz();
  record.options.image_width = open.image_width();
  record.options.image_height = open.image_height();
  record.options.export_galleries = export_galleries;
  const absl::Status st = record.options.Validate();
  if (!st.ok()) return absl::InvalidArgumentError(absl::StrCat("open.options: ", st.message()));
  return record;
}

absl::StatusOr<std::shared_ptr<const core::Camera>> ParseCalibrationText(const std::string& text) {
  absl::StatusOr<std::unique_ptr<core::Camera>> cam;
  if (absl::StartsWith(text, "moana-camera")) {
    cam = core::ParseCamera(text, "open.calibration");
  } else {
    // Other formats are recognised by LoadCamera from a file's content.
    char path[] = "/tmp/moana-calib-XXXXXX";
    const int fd = mkstemp(path);
    if (fd < 0) return absl::InternalError("open.calibration: cannot create a temporary file");
    const bool written = write(fd, text.data(), text.size()) == static_cast<ssize_t>(text.size());
    close(fd);
    if (written) cam = core::LoadCamera(path);
    unlink(path);
    if (!written) return absl::InternalError("open.calibration: cannot write a temporary file");
  }
  if (!cam.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("open.calibration: ", cam.status().message()));
  }
  return std::shared_ptr<const core::Camera>(std::move(*cam));
}

absl::Status FrameFromProto(const v1::Frame& frame, core::FrameInput* in) {
  in->frame_index = frame.frame_index();
  in->timestamp_s = TimestampSeconds(frame.timestamp_us());
  in->detections.reserve(frame.detections_size());
  for (int i = 0; i < frame.detections_size(); ++i) {
    const v1::Detection& d = frame.detections(i);
    MOANA_RETURN_IF_ERROR(CheckDetection(i, d));
    core::Detection det;
    det.box = {d.box().left(), d.box().top(), d.box().width(), d.box().height()};
    det.score = d.score();
    det.class_id = d.has_class_id() ? d.class_id() : -1;
    in->detections.push_back(det);
  }
  return absl::OkStatus();
}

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

namespace {

// What a stream was opened with, from a StreamRecord or a stored
// storage::StreamInfo (the same field names).
template <typename Opened>
v1::StreamInfo OpenedStreamInfo(const Opened& s, bool has_camera, int64_t opened_unix_us) {
  v1::StreamInfo info;
  info.set_stream_id(s.stream_id);
  info.set_camera_id(s.camera_id);
  info.set_site(s.site);
  info.set_frame_rate_hz(s.frame_rate_hz);
  info.set_image_width(s.image_width);
  info.set_image_height(s.image_height);
  info.set_has_camera(has_camera);
  info.set_opened_unix_us(opened_unix_us);
  return info;
}

}  // namespace

v1::StreamInfo StreamInfoFromRecord(const StreamRecord& record, bool has_camera) {
  return OpenedStreamInfo(record, has_camera, record.opened_unix_us);
}

void TrackerStateToProto(const core::TrackerStats& stats, const core::CameraStatus& camera,
                         const core::SelfCalibrationStatus& self_calibration,
                         v1::StreamInfo* info) {
  info->set_active_targets(stats.active_targets);
  info->set_lost_targets(stats.lost_targets);
  info->set_confirmed_total(stats.confirmed_total);
  info->set_camera_state(core::CameraStateName(camera.state));
  info->set_camera_note(camera.reason);
  info->set_camera_dropped_at_frame(camera.dropped_at_frame);
  info->set_camera_moving(camera.moving);
  info->set_detections(stats.detections);
  info->set_rejected_score(stats.rejected_score);
  info->set_rejected_geometry(stats.rejected_geometry);
  info->set_rejected_duplicate(stats.rejected_duplicate);
  info->set_warning(core::QuietStreamWarning(stats));
  if (self_calibration.state != core::SelfCalibrationState::kOff) {
    SelfCalibrationToProto(self_calibration, info->mutable_self_calibration());
  }
}

v1::StreamInfo StreamInfoFromStored(const storage::StreamInfo& stored) {
  v1::StreamInfo info =
      OpenedStreamInfo(stored, !stored.calibration.empty(), stored.opened_at_us);
  if (!stored.self_calibration.empty()) {
    absl::StatusOr<core::SelfCalibrationStatus> cal =
        core::ParseSelfCalibrationText(stored.self_calibration);
    if (cal.ok()) SelfCalibrationToProto(*cal, info.mutable_self_calibration());
  }
  return info;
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
