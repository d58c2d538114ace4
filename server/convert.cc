#include "server/convert.h"

#include <cmath>

#include "absl/strings/str_cat.h"

namespace moana::server {

absl::Status ApplyProtoTrackerOptions(const v1::TrackerOptions& p, core::TrackerOptions* o) {
#define MOANA_COPY_(src, dst, field) \
  if ((src).has_##field()) (dst).field = (src).field()
  MOANA_COPY_(p, *o, tau_p_m);
  MOANA_COPY_(p, *o, eta_d);
  MOANA_COPY_(p, *o, c_d);
  MOANA_COPY_(p, *o, tau_s);
  MOANA_COPY_(p, *o, appearance_seconds);
  MOANA_COPY_(p, *o, use_appearance);
  MOANA_COPY_(p, *o, cross_matching);
  MOANA_COPY_(p, *o, reidentification);
  MOANA_COPY_(p, *o, property_model);
  MOANA_COPY_(p, *o, interpolate_gaps);
  MOANA_COPY_(p, *o, visibility_threshold);
  MOANA_COPY_(p, *o, max_lost_s);
  MOANA_COPY_(p, *o, confirm_hits);
  MOANA_COPY_(p, *o, min_score);
  MOANA_COPY_(p, *o, position_sigma_m);
  MOANA_COPY_(p, *o, reid_min_gap_s);
  MOANA_COPY_(p, *o, assumed_person_height_m);
  MOANA_COPY_(p, *o, max_targets);
  MOANA_COPY_(p, *o, seed);
  MOANA_COPY_(p, *o, birth_min_score);
  MOANA_COPY_(p, *o, nms_iou);
  MOANA_COPY_(p, *o, reid_max_gap_s);
  MOANA_COPY_(p, *o, coast_s);
  MOANA_COPY_(p, *o, pixel_noise_frac);
  MOANA_COPY_(p, *o, anisotropic_gate);
  MOANA_COPY_(p, *o, camera_noise_filter);
  MOANA_COPY_(p, *o, camera_noise_output);
  MOANA_COPY_(p, *o, min_score_quantile);
  MOANA_COPY_(p, *o, birth_score_quantile);
  MOANA_COPY_(p, *o, score_window);
  MOANA_COPY_(p, *o, check_camera);
  MOANA_COPY_(p, *o, two_stage_association);
  switch (p.occlusion_policy()) {
    case v1::TrackerOptions::OCCLUSION_POLICY_UNSPECIFIED:
      break;
    case v1::TrackerOptions::OCCLUSION_POLICY_LOSE:
      o->occlusion_policy = core::TrackerOptions::OcclusionPolicy::kLose;
      break;
    case v1::TrackerOptions::OCCLUSION_POLICY_COAST:
      o->occlusion_policy = core::TrackerOptions::OcclusionPolicy::kCoast;
      break;
    default:
      return absl::InvalidArgumentError(absl::StrCat(
          "open.options.occlusion_policy: unknown value ", static_cast<int>(p.occlusion_policy())));
  }
  const v1::AppearanceOptions& pa = p.appearance();
  core::AppearanceOptions& a = o->appearance;
  MOANA_COPY_(pa, a, template_width);
  MOANA_COPY_(pa, a, template_height);
  MOANA_COPY_(pa, a, use_rgb);
  MOANA_COPY_(pa, a, use_lbp);
  MOANA_COPY_(pa, a, use_gradient);
  MOANA_COPY_(pa, a, tau_color);
  MOANA_COPY_(pa, a, tau_lbp);
  MOANA_COPY_(pa, a, tau_gradient);
  MOANA_COPY_(pa, a, adaptive_update);
  MOANA_COPY_(pa, a, spatial_weighting);
  MOANA_COPY_(pa, a, raw_pixel_template);
  MOANA_COPY_(pa, a, learn_novel);
  MOANA_COPY_(pa, a, normalize_by_stored);
  switch (pa.representation()) {
    case v1::AppearanceOptions::REPRESENTATION_UNSPECIFIED:
      break;
    case v1::AppearanceOptions::REPRESENTATION_PIXEL_TEMPLATE:
      a.representation = core::AppearanceOptions::Representation::kPixelTemplate;
      break;
    case v1::AppearanceOptions::REPRESENTATION_HISTOGRAM:
      a.representation = core::AppearanceOptions::Representation::kHistogram;
      break;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat("open.options.appearance.representation: unknown value ",
                       static_cast<int>(pa.representation())));
  }
  const v1::KalmanOptions& pk = p.kalman();
  MOANA_COPY_(pk, o->kalman, acceleration_sigma);
  MOANA_COPY_(pk, o->kalman, size_sigma);
  MOANA_COPY_(pk, o->kalman, width_sigma);
  MOANA_COPY_(pk, o->kalman, height_sigma);
  MOANA_COPY_(pk, o->kalman, initial_velocity_sigma);
  const v1::PropertyModelOptions& pp = p.properties();
  MOANA_COPY_(pp, o->properties, min_samples);
  MOANA_COPY_(pp, o->properties, sigmas);
  MOANA_COPY_(pp, o->properties, min_size_sigma_m);
  MOANA_COPY_(pp, o->properties, min_speed_sigma_mps);
#undef MOANA_COPY_
  return absl::OkStatus();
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
