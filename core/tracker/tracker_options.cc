#include "core/tracker/tracker_options.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <type_traits>
#include <utility>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"

namespace moana::core {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Interval builders: Closed(a, b) is [a, b], OpenClosed(a, b) is (a, b], ...
OptionBounds Closed(double a, double b) { return {a, b, true, true}; }
OptionBounds OpenClosed(double a, double b) { return {a, b, false, true}; }
OptionBounds ClosedOpen(double a, double b) { return {a, b, true, false}; }
OptionBounds Open(double a, double b) { return {a, b, false, false}; }
// Bools and enums: bounded by their words.
const OptionBounds kNoBounds = {0, 0, false, false};

template <typename T>
OptionValue ToValue(T v) {
  if constexpr (std::is_same_v<T, bool>) {
    return v;
  } else if constexpr (std::is_enum_v<T>) {
    return static_cast<int64_t>(v);
  } else if constexpr (std::is_same_v<T, uint64_t>) {
    return v;
  } else if constexpr (std::is_integral_v<T>) {
    return static_cast<int64_t>(v);
  } else {
    static_assert(std::is_same_v<T, double>);
    return v;
  }
}

template <typename T>
T FromValue(const OptionValue& v) {
  if constexpr (std::is_same_v<T, bool>) {
    return std::get<bool>(v);
  } else if constexpr (std::is_enum_v<T>) {
    return static_cast<T>(std::get<int64_t>(v));
  } else if constexpr (std::is_same_v<T, uint64_t>) {
    return std::get<uint64_t>(v);
  } else if constexpr (std::is_integral_v<T>) {
    return static_cast<T>(std::get<int64_t>(v));
  } else {
    return std::get<double>(v);
  }
}

template <typename T>
constexpr OptionType TypeOf() {
  if constexpr (std::is_same_v<T, bool>) return OptionType::kBool;
  else if constexpr (std::is_enum_v<T>) return OptionType::kEnum;
  else if constexpr (std::is_same_v<T, uint64_t>) return OptionType::kUint64;
  else if constexpr (std::is_same_v<T, int64_t>) return OptionType::kInt64;
  else if constexpr (std::is_same_v<T, int>) return OptionType::kInt;
  else return OptionType::kDouble;
}

template <typename C, typename T>
T MemberTypeOf(T C::*);

// Access to a field of TrackerOptions (Top) or of one of its nested structs
// (Nested), by pointer-to-member; the table's get and set are made from it.
template <auto M>
struct Top {
  using T = decltype(MemberTypeOf(M));
  static T& Ref(TrackerOptions& o) { return o.*M; }
  static const T& Ref(const TrackerOptions& o) { return o.*M; }
};
template <auto P, auto M>
struct Nested {
  using T = decltype(MemberTypeOf(M));
  static T& Ref(TrackerOptions& o) { return (o.*P).*M; }
  static const T& Ref(const TrackerOptions& o) { return (o.*P).*M; }
};

template <typename A>
OptionValue Get(const TrackerOptions& o) {
  return ToValue(A::Ref(o));
}
template <typename A>
void Set(TrackerOptions& o, const OptionValue& v) {
  A::Ref(o) = FromValue<typename A::T>(v);
}

template <typename A>
OptionField Make(const char* name, const char* flag, const char* help, OptionBounds bounds,
                 std::vector<const char*> words, typename A::T paper, typename A::T tuned,
                 OptionOrigin origin = OptionOrigin::kUser) {
  OptionField f{name, flag, help, TypeOf<typename A::T>(), bounds, std::move(words),
                ToValue(paper), ToValue(tuned), origin, &Get<A>, &Set<A>};
  return f;
}
// A numeric field.
template <typename A>
OptionField Num(const char* name, const char* flag, const char* help, OptionBounds bounds,
                typename A::T paper) {
  return Make<A>(name, flag, help, bounds, {}, paper, paper);
}
template <typename A>
OptionField Num(const char* name, const char* flag, const char* help, OptionBounds bounds,
                typename A::T paper, typename A::T tuned) {
  return Make<A>(name, flag, help, bounds, {}, paper, tuned);
}
// A bool (`off`, `on` its words) or enum field.
template <typename A>
OptionField Word(const char* name, const char* flag, const char* help,
                 std::vector<const char*> words, typename A::T paper) {
  return Make<A>(name, flag, help, kNoBounds, std::move(words), paper, paper);
}
template <typename A>
OptionField Word(const char* name, const char* flag, const char* help,
                 std::vector<const char*> words, typename A::T paper, typename A::T tuned) {
  return Make<A>(name, flag, help, kNoBounds, std::move(words), paper, tuned);
}

using O = TrackerOptions;
using AO = AppearanceOptions;
using KO = KalmanOptions;
using PO = PropertyModelOptions;
using CC = CameraCheckOptions;
using CM = CameraMotionOptions;
using Rep = AppearanceOptions::Representation;
using Occ = TrackerOptions::OcclusionPolicy;
template <auto M>
using A = Nested<&O::appearance, M>;
template <auto M>
using K = Nested<&O::kalman, M>;
template <auto M>
using P = Nested<&O::properties, M>;
template <auto M>
using C = Nested<&O::camera_check, M>;
template <auto M>
using CMo = Nested<&O::camera_motion, M>;

const std::vector<const char*> kOnOff = {"off", "on"};

// The bounds are the ranges where the tracker's arithmetic and the paper's
// meaning hold, wide enough for any experiment we have run; the upper bounds
// of times and distances are there to catch unit mistakes (a time in ms, a
// distance in mm), not to tune.
std::vector<OptionField> BuildTable() {
  std::vector<OptionField> t = {
      // The stream's rate, from the stream (seqinfo.ini, OpenStream).
      Make<Top<&O::frame_rate_hz>>("frame_rate_hz", "", "frame rate of the stream (Hz)",
                                   OpenClosed(0, 1000), {}, 0.0, 0.0, OptionOrigin::kStream),
      // Paper parameters (section IV). Tuned on PETS09-S2L1 + TUD-Stadtmitte
      // (BENCHMARKS.md): tau_P 1.5 m, tau_s 0.10.
      Num<Top<&O::tau_p_m>>("tau_p_m", "tau-p", "association distance tau_P (m)",
                            OpenClosed(0, 100), 2.0, 1.5),
      Num<Top<&O::eta_d>>("eta_d", "eta-d", "depth step eta_D of eq. 6", Closed(0, 10),
                          1.0 / 30.0),
      Num<Top<&O::c_d>>("c_d", "c-d", "constant c_D of eq. 6", OpenClosed(0, 100), 1.0),
      Num<Top<&O::tau_s>>("tau_s", "tau-s", "re-identification threshold tau_s (eq. 10 score)",
                          Closed(0, 1), 0.30, 0.10),
      // n = round(seconds x rate) is clamped to 1..255 samples anyway; ten
      // minutes catches a value given in frames or milliseconds.
      Num<Top<&O::appearance_seconds>>("appearance_seconds", "n-seconds",
                                       "appearance memory n in seconds", OpenClosed(0, 600),
                                       3.0),
      Word<Top<&O::use_appearance>>("use_appearance", "use-appearance",
                                    "appearance model (off: motion-only, no image work)",
                                    kOnOff, true),
      Word<Top<&O::cross_matching>>("cross_matching", "cross-matching",
                                    "cross-matching of grouped observations (eq. 11)", kOnOff,
                                    true),
      Word<Top<&O::reidentification>>("reidentification", "reidentification",
                                      "re-identification of lost targets (eq. 12)", kOnOff,
                                      true),
      Word<Top<&O::property_model>>("property_model", "property-model",
                                    "three-sigma rejection of implausible sizes", kOnOff, true),
      Word<Top<&O::interpolate_gaps>>("interpolate_gaps", "interpolate-gaps",
                                      "fill re-identified gaps linearly", kOnOff, true),
      // Appearance (section III-C, Table V).
      Num<A<&AO::template_width>>("appearance.template_width", "template-width",
                                  "template width w (cells)", Closed(2, 1024), 64),
      Num<A<&AO::template_height>>("appearance.template_height", "template-height",
                                   "template height h (cells)", Closed(2, 1024), 64),
      Word<A<&AO::use_rgb>>("appearance.use_rgb", "use-rgb", "RGB feature group", kOnOff, true),
      Word<A<&AO::use_lbp>>("appearance.use_lbp", "use-lbp", "LBP feature group", kOnOff, true),
      Word<A<&AO::use_gradient>>("appearance.use_gradient", "use-gradient",
                                 "gradient feature group", kOnOff, false),
      Word<A<&AO::representation>>("appearance.representation", "representation",
                                   "pixel templates or feature histograms",
                                   {"pixel_template", "histogram"}, Rep::kPixelTemplate),
      Num<A<&AO::tau_color>>("appearance.tau_color", "tau-color",
                             "feature distance threshold tau_f of colour", OpenClosed(0, 255),
                             30.0),
      Num<A<&AO::tau_lbp>>("appearance.tau_lbp", "tau-lbp",
                           "feature distance threshold tau_f of LBP", OpenClosed(0, 255), 30.0),
      Num<A<&AO::tau_gradient>>("appearance.tau_gradient", "tau-gradient",
                                "feature distance threshold tau_f of gradients",
                                OpenClosed(0, 255), 30.0),
      Word<A<&AO::adaptive_update>>("appearance.adaptive_update", "adaptive-update",
                                    "eq. 8's learning rate (off: rate 1)", kOnOff, true),
      Word<A<&AO::spatial_weighting>>("appearance.spatial_weighting", "spatial-weighting",
                                      "eq. 9's Gaussian weighting of the update", kOnOff, true),
      Word<A<&AO::raw_pixel_template>>("appearance.raw_pixel_template", "raw-pixel-template",
                                       "one template replaced on every update (RPT)", kOnOff,
                                       false),
      Word<A<&AO::learn_novel>>("appearance.learn_novel", "learn-novel",
                                "eq. 8 read as prose: novel features learnt more", kOnOff,
                                false),
      // Tuned: with the paper's eq. 10 an absolute tau_s cannot re-identify a
      // target lost within seconds of its birth (AppearanceOptions).
      Word<A<&AO::normalize_by_stored>>("appearance.normalize_by_stored", "normalize-by-stored",
                                        "eq. 10 over the stored samples (off: visible cells x n)",
                                        kOnOff, false, true),
      Word<A<&AO::area_resize>>("appearance.area_resize", "area-resize",
                                "INTER_AREA when shrinking boxes onto the template", kOnOff,
                                false),
      // Kalman filter.
      Num<K<&KO::acceleration_sigma>>("kalman.acceleration_sigma", "accel-sigma",
                                      "Kalman acceleration noise (m/s^2)", OpenClosed(0, 100),
                                      1.5),
      Num<K<&KO::size_sigma>>("kalman.size_sigma", "size-sigma",
                              "random-walk rate of the box size (m per sqrt(s))",
                              OpenClosed(0, 10), 0.05),
      Num<K<&KO::width_sigma>>("kalman.width_sigma", "width-sigma",
                               "measurement noise of the width (m)", OpenClosed(0, 10), 0.08),
      Num<K<&KO::height_sigma>>("kalman.height_sigma", "height-sigma",
                                "measurement noise of the height (m)", OpenClosed(0, 10), 0.10),
      Num<K<&KO::initial_velocity_sigma>>("kalman.initial_velocity_sigma",
                                          "initial-velocity-sigma",
                                          "initial velocity uncertainty (m/s)",
                                          OpenClosed(0, 100), 1.5),
      // Property model (section III-A).
      Num<P<&PO::min_samples>>("properties.min_samples", "property-min-samples",
                               "samples of each property before the three-sigma rule applies",
                               Closed(1, 1e9), int64_t{50}),
      Num<P<&PO::sigmas>>("properties.sigmas", "property-sigmas",
                          "acceptance band in standard deviations", OpenClosed(0, 100), 3.0),
      Num<P<&PO::min_size_sigma_m>>("properties.min_size_sigma_m", "property-min-size-sigma",
                                    "floor on the size standard deviation (m)", Closed(0, 10),
                                    0.08),
      // Our choices where the paper is silent (tracker.h says why).
      Num<Top<&O::visibility_threshold>>("visibility_threshold", "visibility",
                                         "serious-occlusion threshold on the visible fraction",
                                         Closed(0, 1), 0.5),
      Num<Top<&O::max_lost_s>>("max_lost_s", "max-lost",
                               "seconds a lost target waits for re-identification",
                               OpenClosed(0, 3600), 3.0),
      Num<Top<&O::confirm_hits>>("confirm_hits", "confirm",
                                 "observations in a row before a new target is confirmed",
                                 Closed(1, 100), 3),
      Num<Top<&O::min_score_quantile>>("min_score_quantile", "min-score-q",
                                       "ignore detections below this quantile of the stream's "
                                       "recent scores (0 = off)",
                                       ClosedOpen(0, 1), 0.10),
      Num<Top<&O::birth_score_quantile>>("birth_score_quantile", "birth-score-q",
                                         "only detections at or above this quantile start "
                                         "targets (0 = off)",
                                         ClosedOpen(0, 1), 0.20),
      Num<Top<&O::score_window>>("score_window", "score-window",
                                 "recent scores the quantiles are taken over",
                                 Closed(1, 1000000), 1000),
      Word<Top<&O::two_stage_association>>("two_stage_association", "stages",
                                           "two: weak boxes (below the birth limit) matched "
                                           "only to the targets the strong ones left",
                                           {"one", "two"}, false),
      // Absolute limits in the detector's own scale; -inf is no limit, +inf
      // would reject every detection.
      Num<Top<&O::min_score>>("min_score", "min-score",
                              "absolute score limit on top of the quantile (-inf = none)",
                              ClosedOpen(-kInf, kInf), -kInf),
      Num<Top<&O::birth_min_score>>("birth_min_score", "birth-score",
                                    "absolute birth score limit on top of the quantile "
                                    "(-inf = none)",
                                    ClosedOpen(-kInf, kInf), -kInf),
      Word<Top<&O::check_camera>>("check_camera", "camera-check",
                                  "drop a camera whose measurements of the first detections "
                                  "are not people's (2D then)",
                                  kOnOff, true),
      Num<C<&CC::boxes>>("camera_check.boxes", "camera-check-boxes",
                         "boxes seen before the camera check decides", Closed(1, 100000), 30),
      Num<C<&CC::min_plausible_share>>("camera_check.min_plausible_share",
                                       "camera-check-min-share",
                                       "share of boxes that must measure a plausible height",
                                       OpenClosed(0, 1), 0.6),
      Num<C<&CC::min_height_m>>("camera_check.min_height_m", "camera-check-min-height",
                                "lowest plausible person height (m)", OpenClosed(0, 10), 0.8),
      Num<C<&CC::max_height_m>>("camera_check.max_height_m", "camera-check-max-height",
                                "highest plausible person height (m)", OpenClosed(0, 10), 2.8),
      Num<C<&CC::min_median_height_m>>("camera_check.min_median_height_m",
                                       "camera-check-min-median-height",
                                       "lowest accepted median height (m)", OpenClosed(0, 10),
                                       1.2),
      Num<C<&CC::max_median_height_m>>("camera_check.max_median_height_m",
                                       "camera-check-max-median-height",
                                       "highest accepted median height (m)", OpenClosed(0, 10),
                                       2.4),
      Word<Top<&O::compensate_camera_motion>>("compensate_camera_motion", "camera-motion",
                                              "find a moving camera from the frames, then "
                                              "track in 2D with its image motion compensated",
                                              kOnOff, true),
      Num<CMo<&CM::work_width>>("camera_motion.work_width", "camera-motion-work-width",
                                "width frames are downscaled to (px)", Closed(32, 4096), 320),
      Num<CMo<&CM::probe_every>>("camera_motion.probe_every", "camera-motion-probe-every",
                                 "frames between probes of a static camera", Closed(1, 1000000),
                                 10),
      Num<CMo<&CM::moving_threshold>>("camera_motion.moving_threshold",
                                      "camera-motion-threshold",
                                      "background speed above which the camera moves "
                                      "(image diagonals per second)",
                                      OpenClosed(0, 100), 0.005),
      Num<CMo<&CM::confirm_frames>>("camera_motion.confirm_frames", "camera-motion-confirm",
                                    "fast estimates in a row before the camera counts as moving",
                                    Closed(0, 1000), 2),
      Num<CMo<&CM::max_features>>("camera_motion.max_features", "camera-motion-max-features",
                                  "background corners of a per-frame estimate",
                                  Closed(3, 10000), 100),
      Num<CMo<&CM::probe_features>>("camera_motion.probe_features",
                                    "camera-motion-probe-features",
                                    "background corners of a static probe (<= max features)",
                                    Closed(3, 10000), 40),
      Num<CMo<&CM::feature_quality>>("camera_motion.feature_quality",
                                     "camera-motion-feature-quality",
                                     "corner quality relative to the best corner", Open(0, 1),
                                     0.01),
      Num<CMo<&CM::min_feature_distance_px>>("camera_motion.min_feature_distance_px",
                                             "camera-motion-feature-distance",
                                             "least distance between corners (work px)",
                                             OpenClosed(0, 4096), 8.0),
      Num<CMo<&CM::box_margin>>("camera_motion.box_margin", "camera-motion-box-margin",
                                "growth of the boxes masked out of the background",
                                Closed(0, 10), 0.1),
      Num<CMo<&CM::lk_window_px>>("camera_motion.lk_window_px", "camera-motion-lk-window",
                                  "Lucas-Kanade window (odd, work px)", Closed(5, 101), 11),
      Num<CMo<&CM::lk_pyramid_levels>>("camera_motion.lk_pyramid_levels",
                                       "camera-motion-lk-levels", "Lucas-Kanade pyramid levels",
                                       Closed(0, 8), 3),
      Num<CMo<&CM::ransac_threshold_px>>("camera_motion.ransac_threshold_px",
                                         "camera-motion-ransac-threshold",
                                         "RANSAC inlier threshold of the fit (work px)",
                                         OpenClosed(0, 4096), 1.0),
      Num<CMo<&CM::min_inliers>>("camera_motion.min_inliers", "camera-motion-min-inliers",
                                 "fewest inliers of an estimate (<= probe features)",
                                 Closed(3, 10000), 12),
      // Online self-calibration of a stream without a camera (issue 10).
      // Default off: see BENCHMARKS.md, "Online self-calibration in the
      // service (issue 10)", for the figures behind it.
      Word<Top<&O::self_calibrate>>("self_calibrate", "self-calibrate",
                                    "without a camera: calibrate one online from the first "
                                    "self_calibration_s seconds and track in 3D",
                                    kOnOff, false),
      Num<Top<&O::self_calibration_s>>("self_calibration_s", "self-calibration-s",
                                       "warm-up of the online self-calibration (s)",
                                       OpenClosed(0, 86400), 30.0),
      Word<Top<&O::freeze_calibration>>("freeze_calibration", "freeze-calibration",
                                        "keep the first self-calibrated camera (off: refine "
                                        "it at 2, 4, 8 x the warm-up)",
                                        kOnOff, true),
      // The stream's image size, from the stream (seqinfo.ini, OpenStream).
      Make<Top<&O::image_width>>("image_width", "", "image width of the stream (px; 0: unknown)",
                                 Closed(0, 1000000), {}, 0, 0, OptionOrigin::kStream),
      Make<Top<&O::image_height>>("image_height", "",
                                  "image height of the stream (px; 0: unknown)",
                                  Closed(0, 1000000), {}, 0, 0, OptionOrigin::kStream),
      // Noise models. Tuned (BENCHMARKS.md: tau_P in {1.3, 1.5, 1.7} x tau_s
      // in {0.08, 0.12} x pixel noise in {0.03, 0.05, 0.08}): the camera
      // noise model at 0.05 shaping the gate and the written ground
      // position; the association filter keeps the round noise
      // (camera_noise_filter measured worse).
      Num<Top<&O::position_sigma_m>>("position_sigma_m", "pos-sigma",
                                     "ground-position measurement noise at w_D = 1 (m)",
                                     OpenClosed(0, 100), 0.15),
      Num<Top<&O::pixel_noise_frac>>("pixel_noise_frac", "pixel-noise",
                                     "camera noise model: box-edge pixel noise as a fraction of "
                                     "the box height (0 = off)",
                                     Closed(0, 1), 0.0, 0.05),
      Word<Top<&O::anisotropic_gate>>("anisotropic_gate", "gate",
                                      "association distances shaped by the camera noise",
                                      {"euclid", "camera"}, false, true),
      Word<Top<&O::camera_noise_filter>>("camera_noise_filter", "filter-noise",
                                         "association Kalman measurement noise",
                                         {"iso", "camera"}, false),
      Word<Top<&O::camera_noise_output>>("camera_noise_output", "ground-out",
                                         "written ground X, Y from the association filter or "
                                         "a second filter fed the camera noise",
                                         {"kf", "camera"}, false, true),
      Num<Top<&O::reid_min_gap_s>>("reid_min_gap_s", "reid-min-gap",
                                   "floor of the time term of eq. 12 (s)", Closed(0, 1e9), 1.0),
      // 1e9 s, the default, is no ceiling.
      Num<Top<&O::reid_max_gap_s>>("reid_max_gap_s", "reid-max-gap",
                                   "ceiling of the time term of eq. 12 (s; 1e9 = none)",
                                   Closed(0, 1e9), 1e9),
      Num<Top<&O::max_speed_mps>>("max_speed_mps", "max-speed",
                                  "a target moves at most this fast between observations "
                                  "(m/s, pseudo-m/s in 2D; 1e9 = no limit)",
                                  OpenClosed(0, 1e9), 8.0),
      Num<Top<&O::reach_slack_m>>("reach_slack_m", "reach-slack",
                                  "measurement noise added to that reach (m at w_D = 1)",
                                  Closed(0, 1e9), 0.5),
      Num<Top<&O::edge_exit_margin>>("edge_exit_margin", "edge-exit",
                                     "a target lost this near an image edge it walked towards "
                                     "(x its box height) is re-found only at that edge, gap not "
                                     "filled (0 = off)",
                                     Closed(0, 10), 0.05),
      Num<Top<&O::edge_entry_margin>>("edge_entry_margin", "edge-entry",
                                      "how near that edge (x the box height) its re-found "
                                      "observation must be",
                                      Closed(0, 10), 0.25),
      Num<Top<&O::nms_iou>>("nms_iou", "nms",
                            "drop detections overlapping a better one by more IoU (1 = off)",
                            OpenClosed(0, 1), 0.4),
      Word<Top<&O::occlusion_policy>>("occlusion_policy", "occlusion",
                                      "lose (paper: occluded targets wait for re-id) | coast "
                                      "(they stay active, not updated)",
                                      {"lose", "coast"}, Occ::kLose),
      Num<Top<&O::coast_s>>("coast_s", "coast",
                            "seconds a missed target stays active before it is lost",
                            Closed(0, 3600), 0.0),
      Word<Top<&O::scale_gate_2d>>("scale_gate_2d", "gate-2d",
                                   "2D mode: distances in units of each box's own height",
                                   {"fixed", "box"}, false),
      Word<Top<&O::row_size_2d>>("row_size_2d", "row-size-2d",
                                 "2D mode: judge box sizes against the height boxes have at "
                                 "their foot row, learned from the stream",
                                 kOnOff, true),
      Num<Top<&O::assumed_person_height_m>>("assumed_person_height_m", "person-height",
                                            "person height the 2D mode assumes (m)",
                                            OpenClosed(0, 10), 1.7),
      Num<Top<&O::max_targets>>("max_targets", "max-targets",
                                "limit on live targets (RESOURCE_EXHAUSTED beyond)",
                                Closed(1, 10000000), 5000),
      // Every seed is a seed.
      Num<Top<&O::seed>>("seed", "seed", "random seed of the appearance updates",
                         Closed(0, 18446744073709551615.0), uint64_t{1}),
      Make<Top<&O::export_galleries>>("export_galleries", "",
                                      "attach appearance models to lost and deleted events",
                                      kNoBounds, kOnOff, false, false, OptionOrigin::kServer),
  };
  return t;
}

}  // namespace

bool OptionBounds::Contains(double v) const {
  if (std::isnan(v)) return false;
  const bool above = min_inclusive ? v >= min : v > min;
  const bool below = max_inclusive ? v <= max : v < max;
  return above && below;
}

std::string OptionBounds::ToString() const {
  return absl::StrCat(min_inclusive ? "[" : "(", min, ", ", max, max_inclusive ? "]" : ")");
}

const std::vector<OptionField>& TrackerOptionFields() {
  static const std::vector<OptionField>* const kTable = new std::vector<OptionField>(BuildTable());
  return *kTable;
}

const OptionField* FindTrackerOption(absl::string_view name) {
  for (const OptionField& f : TrackerOptionFields()) {
    if (name == f.name) return &f;
  }
  return nullptr;
}

std::string FormatOptionValue(const OptionField& field, const OptionValue& value) {
  switch (field.type) {
    case OptionType::kDouble:
      return absl::StrFormat("%.17g", std::get<double>(value));
    case OptionType::kInt:
    case OptionType::kInt64:
      return absl::StrCat(std::get<int64_t>(value));
    case OptionType::kUint64:
      return absl::StrCat(std::get<uint64_t>(value));
    case OptionType::kBool:
      return field.words[std::get<bool>(value) ? 1 : 0];
    case OptionType::kEnum: {
      const int64_t i = std::get<int64_t>(value);
      if (i >= 0 && i < static_cast<int64_t>(field.words.size())) return field.words[i];
      return absl::StrCat("#", i);
    }
  }
  return "?";
}

absl::StatusOr<OptionValue> ParseOptionValue(const OptionField& field, absl::string_view text) {
  auto bad = [&](absl::string_view what) {
    return absl::InvalidArgumentError(
        absl::StrCat(field.name, ": '", text, "' is not ", what));
  };
  switch (field.type) {
    case OptionType::kDouble: {
      double v;
      if (!absl::SimpleAtod(text, &v)) return bad("a number");
      return OptionValue(v);
    }
    case OptionType::kInt:
    case OptionType::kInt64: {
      int64_t v;
      if (!absl::SimpleAtoi(text, &v)) return bad("an integer");
      return OptionValue(v);
    }
    case OptionType::kUint64: {
      uint64_t v;
      if (!absl::SimpleAtoi(text, &v)) return bad("an unsigned integer");
      return OptionValue(v);
    }
    case OptionType::kBool:
      if (text == field.words[0] || text == "false") return OptionValue(false);
      if (text == field.words[1] || text == "true") return OptionValue(true);
      return bad(absl::StrCat(field.words[0], " or ", field.words[1]));
    case OptionType::kEnum:
      for (size_t i = 0; i < field.words.size(); ++i) {
        if (text == field.words[i]) return OptionValue(static_cast<int64_t>(i));
      }
      return bad(absl::StrJoin(field.words, " or "));
  }
  return bad("a value");
}

absl::Status CheckOptionBounds(const OptionField& field, const OptionValue& value,
                               absl::string_view prefix) {
  double v = 0;
  switch (field.type) {
    case OptionType::kBool:
      return absl::OkStatus();
    case OptionType::kEnum: {
      const int64_t i = std::get<int64_t>(value);
      if (i >= 0 && i < static_cast<int64_t>(field.words.size())) return absl::OkStatus();
      return absl::InvalidArgumentError(absl::StrCat(prefix, field.name, ": ", i,
                                                     " is not one of ",
                                                     absl::StrJoin(field.words, ", ")));
    }
    case OptionType::kDouble:
      v = std::get<double>(value);
      break;
    case OptionType::kInt:
    case OptionType::kInt64:
      v = static_cast<double>(std::get<int64_t>(value));
      break;
    case OptionType::kUint64:
      v = static_cast<double>(std::get<uint64_t>(value));
      break;
  }
  if (field.bounds.Contains(v)) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat(prefix, field.name, ": ",
                                                 FormatOptionValue(field, value), " is not in ",
                                                 field.bounds.ToString()));
}

absl::Status ValidateOptionBounds(const TrackerOptions& options) {
  for (const OptionField& f : TrackerOptionFields()) {
    if (f.origin == OptionOrigin::kServer) continue;
    absl::Status st = CheckOptionBounds(f, f.get(options), "tracker.");
    if (!st.ok()) return st;
  }
  return absl::OkStatus();
}

std::string TrackerOptionsText(const TrackerOptions& options) {
  std::vector<std::string> parts;
  for (const OptionField& f : TrackerOptionFields()) {
    parts.push_back(absl::StrCat(f.name, "=", FormatOptionValue(f, f.get(options))));
  }
  std::sort(parts.begin(), parts.end());
  return absl::StrJoin(parts, " ");
}

}  // namespace moana::core
