#include "core/tracker/tracker.h"

#include <algorithm>
#include <array>
#include <cstring>
#include <type_traits>
#include <cmath>
#include <limits>
#include <optional>
#include <utility>

#include "Eigen/Cholesky"
#include "Eigen/LU"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/logging.h"
#include "core/common/median.h"
#include "core/common/random.h"
#include "core/common/status_macros.h"
#include "core/common/assignment.h"
#include "core/tracker/score_gate.h"
#include "core/tracker/tracker_options.h"

namespace moana::core {

const char* CameraStateName(CameraState state) {
  switch (state) {
    case CameraState::kNone:
      return "none";
    case CameraState::kChecking:
      return "checking";
    case CameraState::kInUse:
      return "in use";
    case CameraState::kDropped:
      return "dropped";
  }
  return "unknown";
}

std::string QuietStreamWarning(const TrackerStats& s, int64_t min_detections) {
  if (s.detections < std::max<int64_t>(1, min_detections) || s.confirmed_total > 0) return "";
  const double n = static_cast<double>(s.detections);
  const int64_t rest = s.detections - s.rejected_score - s.rejected_geometry - s.rejected_duplicate;
  return absl::StrFormat(
      "%d detections received and not one track confirmed: %.0f %% were below the score "
      "limits, %.0f %% could not be measured by the camera or had an implausible size, "
      "%.0f %% were duplicates, and the other %.0f %% never matched in enough consecutive "
      "frames. Check the score limits (--min-score, --birth-score, the quantiles), the "
      "camera (--calib none tracks in 2D) and the frame rate",
      s.detections, 100 * s.rejected_score / n, 100 * s.rejected_geometry / n,
      100 * s.rejected_duplicate / n, 100 * rest / n);
}

absl::Status TrackerOptions::Validate() const {
  // The bounds of every field come from the options table; what follows are
  // the rules between fields.
  MOANA_RETURN_IF_ERROR(ValidateOptionBounds(*this));
  if ((anisotropic_gate || camera_noise_filter || camera_noise_output) &&
      !(pixel_noise_frac > 0)) {
    return absl::InvalidArgumentError(
        "tracker.pixel_noise_frac must be > 0 when anisotropic_gate, camera_noise_filter or "
        "camera_noise_output is set");
  }
  if (!(reid_max_gap_s >= reid_min_gap_s)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "tracker.reid_max_gap_s must be >= reid_min_gap_s, got ", reid_max_gap_s));
  }
  // The components' own checks hold their cross-field rules (min < max
  // heights, probe_features <= max_features, an odd LK window, at least one
  // feature group).
  if (check_camera) MOANA_RETURN_IF_ERROR(camera_check.Validate());
  if (compensate_camera_motion) {
    absl::Status st = camera_motion.Validate();
    if (!st.ok()) {
      return absl::InvalidArgumentError(absl::StrCat("tracker.camera_motion: ", st.message()));
    }
  }
  if (use_appearance) {
    AppearanceOptions a = appearance;
    a.samples = SamplesPerCell();
    MOANA_RETURN_IF_ERROR(a.Validate());
  }
  return absl::OkStatus();
}

TrackerOptions TrackerOptions::Tuned() {
  // The tuned values, and why, are in the options table.
  TrackerOptions o;
  for (const OptionField& f : TrackerOptionFields()) f.set(o, f.tuned);
  return o;
}

int TrackerOptions::SamplesPerCell() const {
  const double n = std::round(appearance_seconds * frame_rate_hz);
  return static_cast<int>(std::clamp(n, 1.0, 255.0));
}

namespace {

constexpr double kMinDistanceM = 0.05;  // keeps 1/distance finite
constexpr double kDepth2dM = 10.0;      // the depth every observation has in 2D mode
constexpr int kMaxInterpolatedFrames = 10000;  // one re-identified gap, at most
constexpr int kScaleBoxes = 5;          // 2D mode: boxes the pixel scale is taken from
constexpr int kRowWindow = 1000;        // 2D mode: boxes the row model is fitted to
constexpr double kSimilarityFloor = 1e-3;

enum class TargetState { kTentative, kActive, kLost };

struct Target {
  int64_t id = 0;  // 0 while tentative
  TargetState state = TargetState::kTentative;
  GroundKalmanFilter kf;        // association (prediction, gating)
  GroundKalmanFilter output_kf;  // the written ground position (camera_noise_output)
  std::optional<AppearanceModel> model;
  int hits = 0;
  int64_t last_frame = 0;
  double last_t = 0;
  Box last_box;
  Eigen::Vector2d last_ground = Eigen::Vector2d::Zero();
  double last_conf = 0;
  std::vector<TrackPoint> pending;  // points of a tentative target
};

// Per-detection working data of one step.
struct Obs {
  bool valid = false;
  Eigen::Vector2d p = Eigen::Vector2d::Zero();
  double depth = 0, width = 0, height = 0;
  // The sizes the property model judges: width and height in metres with a
  // camera; in 2D the box's size relative to the height expected at its
  // foot row (RowHeightModel), in pseudo-metres.
  double size_w = 0, size_h = 0;
  double wd = 1;
  // Covariance of (X, Y, W, H) from the camera noise model; absent without
  // it, in 2D mode, or when the box is too near the horizon to measure it.
  std::optional<KalmanMeasurementNoise> noise;
  double visible = 1;
  std::vector<Box> occluders;
  int observation_state = 0;  // 0 not extracted, 1 ready, 2 unavailable
  Observation observation;
};

// The distance of eq. 5, 11 and 12 between a prediction and an observation,
// `delta` apart. With `shape` (the observation's ground covariance,
// anisotropic_gate): sqrt(delta' S^-1 delta) x det(S)^(1/4), the Mahalanobis
// distance in metres of a circle of the same area, so that tau_P keeps its
// scale while the gate follows the line of sight. Otherwise Euclidean.
double AssociationDistance(const Eigen::Vector2d& delta, const Eigen::Matrix2d* shape) {
  if (shape == nullptr) return delta.norm();
  const double det = shape->determinant();
  if (!(det > 0) || !std::isfinite(det)) return delta.norm();
  return std::sqrt(delta.dot(shape->ldlt().solve(delta))) * std::sqrt(std::sqrt(det));
}

class SnapshotReader;

class MoanaTracker final : public Tracker {
 public:
  MoanaTracker(const TrackerOptions& options, std::shared_ptr<const Camera> camera)
      : options_(options),
        camera_(std::move(camera)),
        rng_(options.seed),
        properties_(options.properties),
        row_heights_(kRowWindow),
        score_gate_(options.score_window),
        camera_check_(options.camera_check) {
    if (camera_ != nullptr) {
      camera_status_.state = options_.check_camera ? CameraState::kChecking : CameraState::kInUse;
    }
    if (options_.compensate_camera_motion) motion_.emplace(options_.camera_motion);
    appearance_options_ = options_.appearance;
    appearance_options_.samples = options_.SamplesPerCell();
    if (options_.use_appearance) extractor_.emplace(appearance_options_);
    if (camera_ == nullptr && options_.self_calibrate) {
      calibrator_.emplace(OnlineCalibrator::Params{
          options_.self_calibration_s, options_.freeze_calibration,
          options_.assumed_person_height_m, options_.image_width, options_.image_height});
    }
  }

  absl::StatusOr<StepResult> Step(const FrameInput& frame) override;
  StepResult Finish() override;
  TrackerStats Stats() const override;
  CameraStatus camera_status() const override {
    CameraStatus s = camera_status_;
    s.moving = motion_.has_value() && motion_->moving();
    return s;
  }
  SelfCalibrationStatus self_calibration() const override {
    return calibrator_ ? calibrator_->status() : SelfCalibrationStatus{};
  }
  const TrackerOptions& options() const override { return options_; }
  std::string Snapshot() const override;
  int64_t last_frame_index() const override { return started_ ? last_frame_ : 0; }
  absl::Status LoadSnapshot(absl::string_view bytes);
  absl::Status LoadVersion3State(SnapshotReader& r);
  absl::Status LoadVersion4State(SnapshotReader& r);
  absl::Status LoadVersion5State(SnapshotReader& r);

 private:
  absl::Status ValidateFrame(const FrameInput& frame) const;
  absl::Status ValidateCrops(const FrameInput& frame) const;
  void GateScores(const FrameInput& frame);
  void SetPixelScale(const FrameInput& frame);
  void RescaleTargets(double ratio);
  void CheckCamera(const FrameInput& frame);
  void DropCamera(const FrameInput& frame, const std::string& reason);
  // The target's predicted foot point in the image (px) and its image
  // velocity (px/s), from its state in the current mode (2D or camera).
  std::pair<Eigen::Vector2d, Eigen::Vector2d> ImageMotion(const Target& t) const;
  // Online self-calibration: calibrates when due (before this frame's
  // prediction) and, on success, switches to the new camera.
  void MaybeSelfCalibrate(const FrameInput& frame, StepResult& result);
  // Collects this frame's poles with the track ids of its outcomes.
  void CollectPoles(const FrameInput& frame, const StepResult& result);
  // Makes `camera` the stream's camera (checked as any camera) and gives
  // every target a ground state in it, keeping its id: position from its
  // predicted foot point, velocity from its image motion, sizes from its last
  // box. A target the camera cannot measure is deleted (kDeleted event).
  void AdoptCamera(const FrameInput& frame, std::shared_ptr<const Camera> camera,
                   StepResult& result);
  // The camera motion of this frame (nullopt without frames or estimator);
  // fails, with the state unchanged, on a frame the estimator refuses.
  absl::StatusOr<std::optional<FrameMotion>> EstimateCameraMotion(const FrameInput& frame);
  void FollowCameraMotion(const FrameInput& frame, const std::optional<FrameMotion>& motion);
  void WarpTargets(const Eigen::Matrix<double, 2, 3>& affine);
  void Measure(const FrameInput& frame, std::vector<Obs>& obs);
  void ComputeVisibility(const FrameInput& frame, std::vector<Obs>& obs) const;
  double Distance(const Eigen::Vector2d& prediction, const Obs& o) const;
  // Whether an observation at association distance d from target t's
  // prediction is within the reach of max_speed_mps since t was last seen
  // (plus reach_slack_m, both in units of the observation's w_D; in 2D
  // in metres at its foot row, by the row model).
  bool WithinReach(const Target& t, const FrameInput& frame, double d, const Obs& o) const;
  // The image size of this frame: the options', else the frame's (image or
  // crops); 0 x 0 when unknown.
  cv::Size ImageSize(const FrameInput& frame) const;
  // The image edges (EdgeBits) target t may have left the view through: those
  // its last box reached within edge_exit_margin of its height while its
  // image velocity pointed out of them. 0 when none, or the size is unknown.
  int ExitEdges(const Target& t, const cv::Size& image) const;
  const Observation* GetObservation(const FrameInput& frame, int j, std::vector<Obs>& obs);
  double Similarity(Target& t, const FrameInput& frame, int j, std::vector<Obs>& obs);
  void Observe(Target& t, const FrameInput& frame, int j, std::vector<Obs>& obs,
               bool kalman_mode, StepResult& result);
  TrackPoint MakePoint(const Target& t, const FrameInput& frame, const Detection& det) const;
  TrackEvent GalleryEvent(TrackEventType type, const Target& t, int64_t frame_index,
                          double timestamp_s) const;
  void EmitOrHold(Target& t, TrackPoint point, StepResult& result);

  TrackerOptions options_;
  AppearanceOptions appearance_options_;
  std::shared_ptr<const Camera> camera_;
  std::optional<FeatureExtractor> extractor_;
  common::Rng rng_;
  PropertyModel properties_;
  RowHeightModel row_heights_;  // 2D mode: box height by foot row
  std::vector<Target> targets_;
  int64_t next_id_ = 1;
  int64_t last_frame_ = std::numeric_limits<int64_t>::min();
  double last_t_ = 0;
  bool started_ = false;
  double pixel_scale_ = 0;  // 2D mode: pseudo-metres per pixel
  std::vector<double> scale_heights_;  // 2D mode: the first kScaleBoxes box heights
  TrackerStats stats_;
  ScoreGate score_gate_;
  // This frame's score limits (the options' quantiles of the gate's window,
  // and the absolute limits).
  double min_score_now_ = -std::numeric_limits<double>::infinity();
  double birth_score_now_ = -std::numeric_limits<double>::infinity();
  CameraCheck camera_check_;
  CameraStatus camera_status_;
  std::optional<CameraMotionEstimator> motion_;
  // Online self-calibration (created without a camera, self_calibrate on).
  std::optional<OnlineCalibrator> calibrator_;
  bool self_camera_ = false;  // camera_ came from calibrator_
};

absl::Status MoanaTracker::ValidateFrame(const FrameInput& frame) const {
  if (started_ && frame.frame_index <= last_frame_) {
    return absl::InvalidArgumentError(absl::StrCat("frame_index ", frame.frame_index,
                                                   " does not follow ", last_frame_));
  }
  if (!std::isfinite(frame.timestamp_s)) {
    return absl::InvalidArgumentError("timestamp is not finite");
  }
  if (started_ && frame.timestamp_s < last_t_) {
    return absl::InvalidArgumentError(absl::StrCat("timestamp ", frame.timestamp_s,
                                                   " s goes backwards (last ", last_t_, " s)"));
  }
  if (frame.image != nullptr && !frame.image->empty() && frame.image->type() != CV_8UC3) {
    return absl::InvalidArgumentError("image must be 8-bit 3-channel BGR");
  }
  if (absl::Status st = ValidateCrops(frame); !st.ok()) return st;
  for (size_t j = 0; j < frame.detections.size(); ++j) {
    const Detection& d = frame.detections[j];
    const Box& b = d.box;
    if (!std::isfinite(b.left) || !std::isfinite(b.top) || !std::isfinite(b.width) ||
        !std::isfinite(b.height)) {
      return absl::InvalidArgumentError(absl::StrCat("detections[", j, "].box is not finite"));
    }
    if (!(b.width > 0) || !(b.height > 0)) {
      return absl::InvalidArgumentError(absl::StrCat("detections[", j, "].box has size ",
                                                     b.width, " x ", b.height, ": must be > 0"));
    }
    if (!std::isfinite(d.score)) {
      return absl::InvalidArgumentError(absl::StrCat("detections[", j, "].score is not finite"));
    }
  }
  return absl::OkStatus();
}

absl::Status MoanaTracker::ValidateCrops(const FrameInput& frame) const {
  if (frame.crops.empty()) return absl::OkStatus();
  if (frame.crops.size() != frame.detections.size()) {
    return absl::InvalidArgumentError(absl::StrCat("crops: ", frame.crops.size(),
                                                   " patches for ", frame.detections.size(),
                                                   " detections: one per detection or none"));
  }
  if (frame.image_size.width <= 0 || frame.image_size.height <= 0) {
    return absl::InvalidArgumentError(absl::StrCat("image_size ", frame.image_size.width, "x",
                                                   frame.image_size.height,
                                                   ": must be positive with crops"));
  }
  const int w = appearance_options_.template_width, h = appearance_options_.template_height;
  for (size_t j = 0; j < frame.crops.size(); ++j) {
    const cv::Mat& c = frame.crops[j];
    if (c.type() != CV_8UC3 || c.cols != w || c.rows != h) {
      return absl::InvalidArgumentError(absl::StrCat("crops[", j, "] is ", c.cols, "x", c.rows,
                                                     " of type ", c.type(), ": must be ", w, "x",
                                                     h, " 8-bit BGR (the template size)"));
    }
  }
  return absl::OkStatus();
}

void MoanaTracker::GateScores(const FrameInput& frame) {
  std::vector<double> scores;
  scores.reserve(frame.detections.size());
  for (const Detection& d : frame.detections) scores.push_back(d.score);
  score_gate_.Add(scores);
  auto limit = [&](double quantile, double absolute) {
    return quantile > 0 ? std::max(absolute, score_gate_.Quantile(quantile)) : absolute;
  };
  min_score_now_ = limit(options_.min_score_quantile, options_.min_score);
  birth_score_now_ = limit(options_.birth_score_quantile, options_.birth_min_score);
  stats_.detections += static_cast<int64_t>(frame.detections.size());
}

void MoanaTracker::CheckCamera(const FrameInput& frame) {
  if (camera_ == nullptr || camera_status_.state != CameraState::kChecking) return;
  for (const Detection& d : frame.detections) {
    if (d.score >= min_score_now_) camera_check_.Add(*camera_, d.box);
  }
  switch (camera_check_.state()) {
    case CameraCheck::State::kPending:
      return;
    case CameraCheck::State::kUsable:
      camera_status_.state = CameraState::kInUse;
      camera_status_.reason = camera_check_.reason();
      return;
    case CameraCheck::State::kUnusable:
      MOANA_LOG(WARNING) << "frame " << frame.frame_index << ": " << camera_check_.reason()
                         << "; tracking in 2D from now on";
      DropCamera(frame, camera_check_.reason());
      return;
  }
}

absl::StatusOr<std::optional<FrameMotion>> MoanaTracker::EstimateCameraMotion(
    const FrameInput& frame) {
  if (!motion_ || frame.image == nullptr || frame.image->empty()) return std::nullopt;
  std::vector<Box> boxes;
  boxes.reserve(frame.detections.size());
  for (const Detection& d : frame.detections) boxes.push_back(d.box);
  absl::StatusOr<FrameMotion> m = motion_->Next(*frame.image, boxes, frame.timestamp_s);
  if (!m.ok()) return m.status();
  return std::optional<FrameMotion>(*m);
}

void MoanaTracker::FollowCameraMotion(const FrameInput& frame,
                                      const std::optional<FrameMotion>& m) {
  if (!m.has_value() || !motion_->moving()) return;
  if (camera_ != nullptr) {
    const std::string reason = absl::StrFormat(
        "the camera moves (background %.1f px between frames): no single calibration holds; "
        "tracking in 2D with camera-motion compensation", m->displacement_px);
    MOANA_LOG(WARNING) << "frame " << frame.frame_index << ": " << reason;
    DropCamera(frame, reason);
  }
  if (m->estimated) WarpTargets(m->affine);
}

void MoanaTracker::WarpTargets(const Eigen::Matrix<double, 2, 3>& affine) {
  if (pixel_scale_ == 0) return;  // no target has a state yet
  // The 2D state is pixels x pixel_scale_: the image motion applies to the
  // position in pixels, its linear part to the velocity, its scale to the
  // size; the covariance follows the same linear map.
  const Eigen::Matrix2d lin = affine.leftCols<2>();
  const Eigen::Vector2d shift = affine.col(2);
  const double scale = std::sqrt(std::abs(lin.determinant()));
  KalmanCovariance j = KalmanCovariance::Zero();
  j.block<2, 2>(0, 0) = lin;
  j.block<2, 2>(2, 2) = lin;
  j(4, 4) = j(5, 5) = scale;
  auto warp = [&](GroundKalmanFilter& kf) {
    KalmanState x = kf.state();
    x.head<2>() = (lin * (x.head<2>() / pixel_scale_) + shift) * pixel_scale_;
    x.segment<2>(2) = lin * x.segment<2>(2);
    x.tail<2>() *= scale;
    kf.set_state(x, j * kf.covariance() * j.transpose());
  };
  // last_box stays in the coordinates of the frame it was seen in: a
  // re-identified gap is interpolated between the boxes as they were seen.
  for (Target& t : targets_) {
    warp(t.kf);
    warp(t.output_kf);
  }
}

std::pair<Eigen::Vector2d, Eigen::Vector2d> MoanaTracker::ImageMotion(const Target& t) const {
  constexpr double kStepS = 0.1;
  const KalmanState& x = t.kf.state();
  Eigen::Vector2d foot(t.last_box.foot_x(), t.last_box.foot_y());
  Eigen::Vector2d velocity = Eigen::Vector2d::Zero();
  if (camera_ == nullptr) {
    // 2D: the state is the foot point in pixels x pixel_scale_.
    if (pixel_scale_ > 0) {
      foot = x.head<2>() / pixel_scale_;
      velocity = x.segment<2>(2) / pixel_scale_;
    }
    return {foot, velocity};
  }
  const std::optional<Eigen::Vector2d> now = camera_->Project({x(0), x(1), 0});
  const std::optional<Eigen::Vector2d> soon =
      camera_->Project({x(0) + kStepS * x(2), x(1) + kStepS * x(3), 0});
  if (now && soon && now->allFinite() && soon->allFinite()) {
    foot = *now;
    velocity = (*soon - *now) / kStepS;
  }
  return {foot, velocity};
}

void MoanaTracker::DropCamera(const FrameInput& frame, const std::string& reason) {
  if (self_camera_ && calibrator_) {
    calibrator_->Reject(absl::StrCat("the self-calibrated camera was dropped at frame ",
                                     frame.frame_index, ": ", reason),
                        /*final=*/motion_.has_value() && motion_->moving());
  }
  self_camera_ = false;
  // Each target's image motion as the camera sees it, before it goes.
  std::vector<std::pair<Eigen::Vector2d, Eigen::Vector2d>> image;
  image.reserve(targets_.size());
  for (const Target& t : targets_) image.push_back(ImageMotion(t));
  camera_status_ = {CameraState::kDropped, reason, frame.frame_index};
  camera_.reset();
  pixel_scale_ = 0;
  SetPixelScale(frame);
  if (pixel_scale_ == 0) pixel_scale_ = options_.assumed_person_height_m / 100;  // no box yet
  // The targets' states were in metres: restart each filter in the 2D frame
  // at its predicted ground point and velocity as the camera sees them
  // (identities and appearance models stay; a lost target keeps moving as
  // it was), and forget the sizes learnt in metres.
  properties_ = PropertyModel(options_.properties);
  const double wd = kDepth2dM * options_.eta_d + options_.c_d;
  for (size_t i = 0; i < targets_.size(); ++i) {
    Target& t = targets_[i];
    const auto& [foot, velocity] = image[i];
    KalmanMeasurement z;
    z << foot.x() * pixel_scale_, foot.y() * pixel_scale_, t.last_box.width * pixel_scale_,
        t.last_box.height * pixel_scale_;
    t.kf = GroundKalmanFilter(options_.kalman);
    t.kf.Initialize(z, t.kf.IsotropicNoise(options_.position_sigma_m * wd));
    KalmanState x2 = t.kf.state();
    x2.segment<2>(2) = velocity * pixel_scale_;
    t.kf.set_state(x2, t.kf.covariance());
    t.output_kf = t.kf;
    t.last_ground = z.head<2>();
  }
}

void MoanaTracker::MaybeSelfCalibrate(const FrameInput& frame, StepResult& result) {
  if (!calibrator_ || !calibrator_->Due(frame.timestamp_s)) return;
  if (motion_.has_value() && motion_->moving()) {
    calibrator_->Reject("the camera moves: no single calibration holds; tracking in 2D with "
                        "camera-motion compensation",
                        /*final=*/true);
    return;
  }
  std::unique_ptr<Camera> camera = calibrator_->Calibrate(frame.frame_index, frame.timestamp_s);
  MOANA_LOG(INFO) << "frame " << frame.frame_index << ": " << calibrator_->status().reason;
  if (camera == nullptr) return;
  // The camera its text describes (what a snapshot restores), so that a
  // restored tracker computes with the very same numbers.
  absl::StatusOr<std::unique_ptr<Camera>> reread =
      ParseCamera(calibrator_->status().camera, "self-calibration");
  if (reread.ok()) camera = *std::move(reread);
  AdoptCamera(frame, std::shared_ptr<const Camera>(std::move(camera)), result);
}

void MoanaTracker::CollectPoles(const FrameInput& frame, const StepResult& result) {
  if (!calibrator_ || !calibrator_->active()) return;
  std::vector<int64_t> ids;
  ids.reserve(result.detections.size());
  for (const DetectionOutcome& o : result.detections) ids.push_back(o.track_id);
  calibrator_->Add(frame.frame_index, frame.timestamp_s, frame.image, frame.detections, ids);
}

void MoanaTracker::AdoptCamera(const FrameInput& frame, std::shared_ptr<const Camera> camera,
                               StepResult& result) {
  constexpr double kStepS = 0.1;
  // Faster than this (m/s) is a foot point near the horizon, not a walk.
  constexpr double kMaxSpeedMps = 4.0;
  std::vector<std::pair<Eigen::Vector2d, Eigen::Vector2d>> image;
  image.reserve(targets_.size());
  for (const Target& t : targets_) image.push_back(ImageMotion(t));
  camera_ = std::move(camera);
  self_camera_ = true;
  camera_check_ = CameraCheck(options_.camera_check);
  camera_status_ = {options_.check_camera ? CameraState::kChecking : CameraState::kInUse,
                    calibrator_ ? calibrator_->status().reason : "", 0};
  // Sizes learnt in pseudo-metres mean nothing in metres.
  properties_ = PropertyModel(options_.properties);
  std::vector<bool> keep(targets_.size(), true);
  for (size_t i = 0; i < targets_.size(); ++i) {
    Target& t = targets_[i];
    // The last box moved to the predicted foot point.
    auto measure_at = [&](const Eigen::Vector2d& foot) {
      Box b = t.last_box;
      b.left += foot.x() - b.foot_x();
      b.top += foot.y() - b.foot_y();
      return MeasureBox(*camera_, b);
    };
    absl::StatusOr<BoxGeometry> g = measure_at(image[i].first);
    if (!g.ok() || !(g->height_m > 0)) g = MeasureBox(*camera_, t.last_box);
    if (!g.ok() || !(g->height_m > 0) || !g->foot_m.allFinite()) {
      keep[i] = false;
      if (t.id > 0) {
        result.events.push_back(
            GalleryEvent(TrackEventType::kDeleted, t, frame.frame_index, frame.timestamp_s));
      }
      continue;
    }
    const absl::StatusOr<BoxGeometry> soon = measure_at(image[i].first + kStepS * image[i].second);
    Eigen::Vector2d velocity = Eigen::Vector2d::Zero();
    if (soon.ok() && soon->foot_m.allFinite()) velocity = (soon->foot_m - g->foot_m) / kStepS;
    if (velocity.norm() > kMaxSpeedMps) velocity *= kMaxSpeedMps / velocity.norm();
    KalmanMeasurement z;
    z << g->foot_m.x(), g->foot_m.y(), g->width_m, g->height_m;
    const double wd = g->depth_m * options_.eta_d + options_.c_d;
    t.kf = GroundKalmanFilter(options_.kalman);
    t.kf.Initialize(z, t.kf.IsotropicNoise(options_.position_sigma_m * wd));
    KalmanState x = t.kf.state();
    x.segment<2>(2) = velocity;
    t.kf.set_state(x, t.kf.covariance());
    t.output_kf = t.kf;
    const absl::StatusOr<BoxGeometry> last = MeasureBox(*camera_, t.last_box);
    t.last_ground = last.ok() ? last->foot_m : g->foot_m;
    for (TrackPoint& p : t.pending) {
      const absl::StatusOr<BoxGeometry> pg = MeasureBox(*camera_, p.box);
      p.ground_m = pg.ok() ? pg->foot_m : g->foot_m;
    }
  }
  size_t w = 0;
  for (size_t i = 0; i < targets_.size(); ++i) {
    if (!keep[i]) continue;
    if (w != i) targets_[w] = std::move(targets_[i]);
    ++w;
  }
  targets_.resize(w);
}

void MoanaTracker::SetPixelScale(const FrameInput& frame) {
  // 2D: the pseudo-metre scale is the assumed person height over the median
  // box height of the stream's first kScaleBoxes boxes, refined frame by
  // frame until then (one tiny or huge box in the first frame must not fix
  // the scale for good); the targets' states follow each refinement.
  if (camera_ != nullptr || frame.detections.empty() ||
      static_cast<int>(scale_heights_.size()) >= kScaleBoxes) {
    return;
  }
  for (const Detection& d : frame.detections) {
    if (static_cast<int>(scale_heights_.size()) < kScaleBoxes) {
      scale_heights_.push_back(d.box.height);
    }
  }
  const double scale = options_.assumed_person_height_m / common::Median(scale_heights_);
  if (pixel_scale_ != 0 && scale != pixel_scale_) RescaleTargets(scale / pixel_scale_);
  pixel_scale_ = scale;
}

void MoanaTracker::RescaleTargets(double r) {
  // Every state component (position, velocity, size) is pixels x scale.
  auto rescale = [r](GroundKalmanFilter& kf) {
    kf.set_state(kf.state() * r, kf.covariance() * (r * r));
  };
  for (Target& t : targets_) {
    rescale(t.kf);
    rescale(t.output_kf);
    t.last_ground *= r;
  }
  for (RunningStat* st : {&properties_.mutable_speed(), &properties_.mutable_width(),
                          &properties_.mutable_height()}) {
    st->Restore(st->count(), st->mean() * r, st->m2() * r * r);
  }
}

void MoanaTracker::Measure(const FrameInput& frame, std::vector<Obs>& obs) {
  GateScores(frame);
  CheckCamera(frame);
  SetPixelScale(frame);
  for (size_t j = 0; j < frame.detections.size(); ++j) {
    const Detection& d = frame.detections[j];
    Obs& o = obs[j];
    if (d.score < min_score_now_) {
      ++stats_.rejected_score;
      continue;
    }
    if (camera_ != nullptr) {
      absl::StatusOr<BoxGeometry> g = MeasureBox(*camera_, d.box);
      if (!g.ok() || !std::isfinite(g->height_m) || g->height_m <= 0) {
        ++stats_.rejected_geometry;
        continue;
      }
      o.p = g->foot_m;
      o.depth = g->depth_m;
      o.width = g->width_m;
      o.height = g->height_m;
    } else {
      o.p = Eigen::Vector2d(d.box.foot_x(), d.box.foot_y()) * pixel_scale_;
      o.depth = kDepth2dM;
      o.width = d.box.width * pixel_scale_;
      o.height = d.box.height * pixel_scale_;
    }
    o.size_w = o.width;
    o.size_h = o.height;
    if (camera_ == nullptr && options_.row_size_2d) {
      if (const std::optional<double> e = row_heights_.Expected(d.box.foot_y())) {
        const double k = options_.assumed_person_height_m / *e;
        o.size_w = d.box.width * k;
        o.size_h = d.box.height * k;
      }
    }
    if (options_.property_model && !properties_.AcceptsSize(o.size_w, o.size_h)) {
      ++stats_.rejected_geometry;
      continue;
    }
    o.wd = o.depth * options_.eta_d + options_.c_d;  // eq. 6
    if (camera_ == nullptr && options_.scale_gate_2d) {
      // 2D: the gate and the noise at the person's own scale (a box twice as
      // tall as the reference is twice as near: its pixels are half the
      // metres), which the camera gives in 3D and a fixed pixel scale lacks.
      o.wd *= pixel_scale_ * d.box.height / options_.assumed_person_height_m;
    }
    o.valid = true;
  }
  if (camera_ == nullptr && options_.row_size_2d) {
    // This frame's boxes teach the row model after they were judged by it
    // (every box that could start a target, accepted or not: a model
    // taught only by the boxes it accepts could never correct itself).
    for (const Detection& d : frame.detections) {
      if (d.score >= birth_score_now_) row_heights_.Add(d.box.foot_y(), d.box.height);
    }
  }
  if (options_.nms_iou < 1.0) {
    // Greedy NMS by score (ties: input order), over the valid detections.
    std::vector<int> order;
    for (int j = 0; j < static_cast<int>(obs.size()); ++j) {
      if (obs[j].valid) order.push_back(j);
    }
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
      return frame.detections[a].score > frame.detections[b].score;
    });
    for (size_t a = 0; a < order.size(); ++a) {
      if (!obs[order[a]].valid) continue;
      for (size_t b = a + 1; b < order.size(); ++b) {
        if (obs[order[b]].valid && Iou(frame.detections[order[a]].box,
                                       frame.detections[order[b]].box) > options_.nms_iou) {
          obs[order[b]].valid = false;
          ++stats_.rejected_duplicate;
        }
      }
    }
  }
  if (camera_ != nullptr && options_.pixel_noise_frac > 0 &&
      (options_.anisotropic_gate || options_.camera_noise_filter ||
       options_.camera_noise_output)) {
    for (size_t j = 0; j < obs.size(); ++j) {
      if (!obs[j].valid) continue;
      const Box& b = frame.detections[j].box;
      const double s = options_.pixel_noise_frac * b.height;
      // The box's own measurement is the one Measure() made above.
      const Obs& o = obs[j];
      const BoxGeometry measured{o.p, o.depth, o.height, o.width};
      absl::StatusOr<Eigen::Matrix4d> r =
          MeasureBoxCovariance(*camera_, b, {s, s, s, s}, measured);
      // A box that cannot be measured one sigma either side (at the horizon)
      // keeps the isotropic noise.
      if (r.ok() && r->allFinite() && r->topLeftCorner<2, 2>().determinant() > 0) {
        obs[j].noise = *r;
      }
    }
  }
}

double MoanaTracker::Distance(const Eigen::Vector2d& prediction, const Obs& o) const {
  Eigen::Matrix2d shape;
  const bool anisotropic = options_.anisotropic_gate && o.noise.has_value();
  if (anisotropic) shape = o.noise->topLeftCorner<2, 2>();
  return AssociationDistance(prediction - o.p, anisotropic ? &shape : nullptr);
}

bool MoanaTracker::WithinReach(const Target& t, const FrameInput& frame, double d,
                               const Obs& o) const {
  const double seen_s = std::max(frame.timestamp_s - t.last_t, 0.0);
  // 2D: pseudo-metres are pixels x one scale; at the observation's foot
  // row a metre is o.height / o.size_h of them (the row model's expected
  // height there against the assumed person height; 1 without the model).
  const double metre = camera_ == nullptr && o.size_h > 0 ? o.height / o.size_h : 1.0;
  return d / o.wd <= (options_.max_speed_mps * seen_s + options_.reach_slack_m) * metre;
}

cv::Size MoanaTracker::ImageSize(const FrameInput& frame) const {
  if (options_.image_width > 0 && options_.image_height > 0) {
    return {options_.image_width, options_.image_height};
  }
  if (frame.image != nullptr && !frame.image->empty()) return frame.image->size();
  if (frame.image_size.width > 0 && frame.image_size.height > 0) return frame.image_size;
  return {0, 0};
}

// Image edges as bits of a mask.
enum EdgeBits { kEdgeLeft = 1, kEdgeRight = 2, kEdgeTop = 4, kEdgeBottom = 8 };

// The edges of an image of size `image` that box `b` reaches within
// `margin` px (a box past an edge reaches it).
int EdgesReached(const Box& b, const cv::Size& image, double margin) {
  int edges = 0;
  if (b.left <= margin) edges |= kEdgeLeft;
  if (b.left + b.width >= image.width - margin) edges |= kEdgeRight;
  if (b.top <= margin) edges |= kEdgeTop;
  if (b.top + b.height >= image.height - margin) edges |= kEdgeBottom;
  return edges;
}

int MoanaTracker::ExitEdges(const Target& t, const cv::Size& image) const {
  if (options_.edge_exit_margin <= 0 || image.width <= 0 || image.height <= 0) return 0;
  int edges = EdgesReached(t.last_box, image, options_.edge_exit_margin * t.last_box.height);
  if (edges == 0) return 0;
  // Only the edges it was walking towards: someone standing at the edge, or
  // a near person whose head the top edge cuts, has not left.
  const Eigen::Vector2d v = ImageMotion(t).second;
  if (!(v.x() < 0)) edges &= ~kEdgeLeft;
  if (!(v.x() > 0)) edges &= ~kEdgeRight;
  if (!(v.y() < 0)) edges &= ~kEdgeTop;
  if (!(v.y() > 0)) edges &= ~kEdgeBottom;
  return edges;
}

void MoanaTracker::ComputeVisibility(const FrameInput& frame, std::vector<Obs>& obs) const {
  // A detection is occluded by the valid detections closer to the camera
  // (foot point lower in the image) that could start a target themselves. Visibility is measured on a grid over
  // the box's inscribed ellipse.
  constexpr int kGrid = 16;
  const size_t n = obs.size();
  for (size_t j = 0; j < n; ++j) {
    if (!obs[j].valid) continue;
    const Box& bj = frame.detections[j].box;
    for (size_t k = 0; k < n; ++k) {
      // Weak detections (below the birth score) do not hide others: they are
      // often a second, shifted box of the same person.
      if (k == j || !obs[k].valid || frame.detections[k].score < birth_score_now_) continue;
      const Box& bk = frame.detections[k].box;
      const bool closer = bk.bottom() > bj.bottom() || (bk.bottom() == bj.bottom() && k < j);
      if (closer && IntersectionArea(bj, bk) > 0) obs[j].occluders.push_back(bk);
    }
    if (obs[j].occluders.empty()) continue;
    int inside = 0, visible = 0;
    for (int gy = 0; gy < kGrid; ++gy) {
      for (int gx = 0; gx < kGrid; ++gx) {
        const double ux = (gx + 0.5) / kGrid * 2 - 1, uy = (gy + 0.5) / kGrid * 2 - 1;
        if (ux * ux + uy * uy > 1) continue;
        ++inside;
        const double x = bj.left + (gx + 0.5) / kGrid * bj.width;
        const double y = bj.top + (gy + 0.5) / kGrid * bj.height;
        bool covered = false;
        for (const Box& c : obs[j].occluders) {
          if (x >= c.left && x < c.right() && y >= c.top && y < c.bottom()) {
            covered = true;
            break;
          }
        }
        if (!covered) ++visible;
      }
    }
    obs[j].visible = inside > 0 ? static_cast<double>(visible) / inside : 0.0;
  }
}

const Observation* MoanaTracker::GetObservation(const FrameInput& frame, int j,
                                                std::vector<Obs>& obs) {
  Obs& o = obs[j];
  if (o.observation_state == 0) {
    o.observation_state = 2;
    absl::StatusOr<Observation> r = Observation();
    if (extractor_ && !frame.crops.empty()) {
      r = extractor_->ExtractFromTemplate(frame.crops[j], frame.image_size,
                                          frame.detections[j].box, o.occluders);
    } else if (extractor_ && frame.image != nullptr && !frame.image->empty()) {
      r = extractor_->Extract(*frame.image, frame.detections[j].box, o.occluders);
    }
    if (r.ok() && !r->empty()) {
      o.observation = *std::move(r);
      o.observation_state = 1;
    }
  }
  return o.observation_state == 1 ? &o.observation : nullptr;
}

double MoanaTracker::Similarity(Target& t, const FrameInput& frame, int j, std::vector<Obs>& obs) {
  if (!t.model || t.model->empty()) return 0.0;
  const Observation* observation = GetObservation(frame, j, obs);
  if (observation == nullptr) return 0.0;
  ++stats_.similarity_evaluations;
  return t.model->Similarity(*observation);
}

TrackPoint MoanaTracker::MakePoint(const Target& t, const FrameInput& frame,
                                   const Detection& det) const {
  TrackPoint p;
  p.track_id = t.id;
  p.frame_index = frame.frame_index;
  p.timestamp_s = frame.timestamp_s;
  p.box = det.box;
  p.ground_m = options_.camera_noise_output ? t.output_kf.state().head<2>()
                                             : t.kf.state().head<2>();
  p.confidence = det.score;
  return p;
}

TrackEvent MoanaTracker::GalleryEvent(TrackEventType type, const Target& t, int64_t frame_index,
                                      double timestamp_s) const {
  TrackEvent e{type, t.id, frame_index, timestamp_s, {}};
  if (options_.export_galleries && t.model && !t.model->empty()) {
    e.appearance_model = t.model->Serialize();
  }
  return e;
}

void MoanaTracker::EmitOrHold(Target& t, TrackPoint point, StepResult& result) {
  if (t.id == 0) {
    t.pending.push_back(point);
  } else {
    result.points.push_back(point);
  }
}

void MoanaTracker::Observe(Target& t, const FrameInput& frame, int j, std::vector<Obs>& obs,
                           bool kalman_mode, StepResult& result) {
  const Obs& o = obs[j];
  const Detection& det = frame.detections[j];
  KalmanMeasurement z;
  z << o.p.x(), o.p.y(), o.width, o.height;
  if (t.hits == 0) {
    t.kf = GroundKalmanFilter(options_.kalman);
    t.output_kf = GroundKalmanFilter(options_.kalman);
  }
  const KalmanMeasurementNoise isotropic =
      t.kf.IsotropicNoise(options_.position_sigma_m * o.wd);
  const KalmanMeasurementNoise& camera_noise = o.noise ? *o.noise : isotropic;
  const KalmanMeasurementNoise& r = options_.camera_noise_filter ? camera_noise : isotropic;
  if (t.hits == 0) {
    t.kf.Initialize(z, r);
    if (options_.camera_noise_output) t.output_kf.Initialize(z, camera_noise);
  } else {
    t.kf.Update(z, r);
    if (options_.camera_noise_output) t.output_kf.Update(z, camera_noise);
  }
  // Saturating: a target followed for 2^31 frames (years of a 24/7 stream,
  // or a damaged snapshot) must not overflow.
  if (t.hits < std::numeric_limits<int>::max()) ++t.hits;
  if (kalman_mode && options_.property_model && t.hits > 2) {
    properties_.Learn(t.kf.state().segment<2>(2).norm(), o.size_w, o.size_h);
  }
  if (options_.use_appearance && o.visible >= options_.visibility_threshold) {
    const Observation* observation = GetObservation(frame, j, obs);
    if (observation != nullptr) {
      if (!t.model) t.model.emplace(appearance_options_);
      t.model->Update(*observation, rng_);
    }
  }
  TrackPoint point = MakePoint(t, frame, det);
  EmitOrHold(t, point, result);
  t.last_frame = frame.frame_index;
  t.last_t = frame.timestamp_s;
  t.last_box = det.box;
  t.last_ground = point.ground_m;
  t.last_conf = det.score;
  if (t.state == TargetState::kTentative && t.hits >= options_.confirm_hits) {
    t.state = TargetState::kActive;
    t.id = next_id_++;
    ++stats_.confirmed_total;
    for (TrackPoint& p : t.pending) {
      p.track_id = t.id;
      result.points.push_back(p);
    }
    t.pending.clear();
    result.events.push_back({TrackEventType::kConfirmed, t.id, frame.frame_index,
                             frame.timestamp_s, {}});
  }
}

absl::StatusOr<StepResult> MoanaTracker::Step(const FrameInput& frame) {
  MOANA_RETURN_IF_ERROR(ValidateFrame(frame));
  MOANA_ASSIGN_OR_RETURN(const std::optional<FrameMotion> motion, EstimateCameraMotion(frame));
  const double dt = started_ ? frame.timestamp_s - last_t_ : 0.0;
  started_ = true;
  last_frame_ = frame.frame_index;
  last_t_ = frame.timestamp_s;
  ++stats_.frames;

  StepResult result;
  const int num_obs = static_cast<int>(frame.detections.size());
  result.detections.assign(num_obs, DetectionOutcome{});
  MaybeSelfCalibrate(frame, result);
  for (Target& t : targets_) {
    t.kf.Predict(dt);
    if (options_.camera_noise_output) t.output_kf.Predict(dt);
  }
  FollowCameraMotion(frame, motion);

  std::vector<Obs> obs(num_obs);
  Measure(frame, obs);
  ComputeVisibility(frame, obs);

  // --- Association of live targets: confirmed ones first, then tentative
  // ones on the observations left (a duplicate detection's young track must
  // not take a confirmed target's observation).
  std::vector<int> live;
  for (int i = 0; i < static_cast<int>(targets_.size()); ++i) {
    if (targets_[i].state == TargetState::kActive) live.push_back(i);
  }
  const int num_active = static_cast<int>(live.size());
  for (int i = 0; i < static_cast<int>(targets_.size()); ++i) {
    if (targets_[i].state == TargetState::kTentative) live.push_back(i);
  }
  const int num_live = static_cast<int>(live.size());
  Eigen::MatrixXd dist(num_live, num_obs);
  for (int a = 0; a < num_live; ++a) {
    const Target& t = targets_[live[a]];
    const Eigen::Vector2d pred = t.kf.state().head<2>();
    for (int j = 0; j < num_obs; ++j) {
      dist(a, j) = obs[j].valid ? Distance(pred, obs[j]) : kForbidden;
      if (dist(a, j) != kForbidden && !WithinReach(t, frame, dist(a, j), obs[j])) {
        dist(a, j) = kForbidden;
      }
    }
  }
  std::vector<int> obs_target(num_obs, -1);  // live index matched to each observation
  std::vector<int> target_obs(num_live, -1);
  std::vector<bool> kalman_mode(num_live, false);
  // `usable(j)`: the observations this pass may give out.
  auto match_group = [&](int begin, int end, auto usable) {
    // Candidates by eq. 5 among the group's unmatched targets and the free
    // observations.
    std::vector<std::vector<int>> cand(num_obs);
    std::vector<int> times_candidate(num_live, 0);
    const std::vector<int> matched_before = target_obs;
    for (int a = begin; a < end; ++a) {
      if (target_obs[a] >= 0) continue;
      for (int j = 0; j < num_obs; ++j) {
        if (obs_target[j] < 0 && obs[j].valid && usable(j) &&
            dist(a, j) / obs[j].wd < options_.tau_p_m) {
          cand[j].push_back(a);
          ++times_candidate[a];
        }
      }
    }
    auto solve = [&](const Eigen::MatrixXd& cost) {
      const std::vector<int> m = SolveAssignment(cost);
      for (int a = begin; a < end; ++a) {
        if (m[a - begin] >= 0) {
          target_obs[a] = m[a - begin];
          obs_target[m[a - begin]] = a;
        }
      }
    };
    // Stage 1: ambiguous pairs (an observation near several predictions, or
    // a prediction near several observations) by cross-matching, eq. 11.
    Eigen::MatrixXd cost = Eigen::MatrixXd::Constant(end - begin, num_obs, kForbidden);
    bool any = false;
    for (int j = 0; j < num_obs; ++j) {
      for (int a : cand[j]) {
        if (cand[j].size() < 2 && times_candidate[a] < 2) continue;
        any = true;
        const double d = std::max(dist(a, j), kMinDistanceM);
        if (options_.cross_matching && options_.use_appearance) {
          const double sim = Similarity(targets_[live[a]], frame, j, obs);
          cost(a - begin, j) = -std::max(sim, kSimilarityFloor) * obs[j].wd / d;
        } else {
          cost(a - begin, j) = d / obs[j].wd;
        }
      }
    }
    if (any) solve(cost);
    // Stage 2: the rest by distance (a free observation takes its only
    // nearby prediction: Kalman mode).
    cost.setConstant(kForbidden);
    any = false;
    for (int j = 0; j < num_obs; ++j) {
      if (obs_target[j] >= 0) continue;
      for (int a : cand[j]) {
        if (target_obs[a] >= 0) continue;
        cost(a - begin, j) = dist(a, j) / obs[j].wd;
        any = true;
      }
    }
    if (any) solve(cost);
    for (int a = begin; a < end; ++a) {
      const int j = target_obs[a];
      if (j >= 0 && matched_before[a] < 0) {
        kalman_mode[a] = cand[j].size() == 1 && times_candidate[a] == 1;
      }
    }
  };
  auto any_obs = [](int) { return true; };
  if (options_.two_stage_association) {
    // ByteTrack's order: boxes that could start a target first, then the
    // weak ones for the targets still unmatched.
    auto strong = [&](int j) { return frame.detections[j].score >= birth_score_now_; };
    auto weak = [&](int j) { return frame.detections[j].score < birth_score_now_; };
    match_group(0, num_active, strong);
    match_group(0, num_active, weak);
    match_group(num_active, num_live, any_obs);
  } else {
    match_group(0, num_active, any_obs);
    match_group(num_active, num_live, any_obs);
  }

  std::vector<bool> remove(targets_.size(), false);
  for (int a = 0; a < num_live; ++a) {
    Target& t = targets_[live[a]];
    const int j = target_obs[a];
    if (j >= 0 && obs[j].visible >= options_.visibility_threshold) {
      Observe(t, frame, j, obs, kalman_mode[a], result);
      result.detections[j] = {t.id, t.id > 0 ? DetectionStatus::kTracked
                                             : DetectionStatus::kTentative};
      continue;
    }
    if (j >= 0) result.detections[j] = {0, DetectionStatus::kOccluded};
    // Missed or seriously occluded: a tentative target is dropped, an active
    // one leaves the active set with its model frozen (section III-D), unless
    // the options let it coast.
    const bool coast =
        t.state == TargetState::kActive &&
        ((j >= 0 && options_.occlusion_policy == TrackerOptions::OcclusionPolicy::kCoast) ||
         frame.timestamp_s - t.last_t <= options_.coast_s);
    if (coast) continue;
    if (t.state == TargetState::kTentative) {
      remove[live[a]] = true;
    } else {
      t.state = TargetState::kLost;
      result.events.push_back(
          GalleryEvent(TrackEventType::kLost, t, frame.frame_index, frame.timestamp_s));
    }
  }

  // --- Re-identification of lost targets (eq. 12, Algorithm 2) ------------
  std::vector<int> entering;
  for (int j = 0; j < num_obs; ++j) {
    if (!obs[j].valid) {
      result.detections[j] = {0, DetectionStatus::kRejected};
    } else if (obs_target[j] < 0 && obs[j].visible >= options_.visibility_threshold) {
      entering.push_back(j);
    } else if (obs_target[j] < 0) {
      result.detections[j] = {0, DetectionStatus::kOccluded};
    }
  }
  std::vector<int> lost;
  for (int i = 0; i < static_cast<int>(targets_.size()); ++i) {
    // Targets that became lost in this very frame are not candidates.
    if (targets_[i].state == TargetState::kLost && targets_[i].last_frame != frame.frame_index &&
        !remove[i] && targets_[i].last_t < frame.timestamp_s) {
      lost.push_back(i);
    }
  }
  std::vector<bool> taken(entering.size(), false);
  const cv::Size image = ImageSize(frame);
  std::vector<int> exits(lost.size(), 0);  // ExitEdges of each lost target
  if (options_.reidentification && !lost.empty() && !entering.empty()) {
    Eigen::MatrixXd cost = Eigen::MatrixXd::Constant(lost.size(), entering.size(), kForbidden);
    bool any = false;
    // The image edges each entering observation reaches: the ways back into view.
    std::vector<int> entries(entering.size(), 0);
    for (size_t e = 0; e < entering.size(); ++e) {
      const Box& b = frame.detections[entering[e]].box;
      entries[e] = EdgesReached(b, image, options_.edge_entry_margin * b.height);
    }
    for (size_t l = 0; l < lost.size(); ++l) {
      Target& t = targets_[lost[l]];
      const Eigen::Vector2d pred = t.kf.state().head<2>();
      const double gap = std::clamp(frame.timestamp_s - t.last_t, options_.reid_min_gap_s,
                                    options_.reid_max_gap_s);
      exits[l] = ExitEdges(t, image);
      for (size_t e = 0; e < entering.size(); ++e) {
        const int j = entering[e];
        const double d = std::max(Distance(pred, obs[j]), kMinDistanceM);
        if (d / (gap * obs[j].wd) >= options_.tau_p_m) continue;
        // The time floor must not let a target lost a frame ago jump metres.
        if (!WithinReach(t, frame, d, obs[j])) continue;
        // Out of view: back only through the edge it left by.
        if (exits[l] != 0 && (entries[e] & exits[l]) == 0) continue;
        const double s = options_.use_appearance ? Similarity(t, frame, j, obs) : 1.0;
        const double sr = s * gap * obs[j].wd / d;
        MOANA_LOG(DEBUG) << "reid frame " << frame.frame_index << " track " << t.id << " det " << j
                         << " s=" << s << " gap=" << gap << " d=" << d << " s_r=" << sr;
        if (sr > options_.tau_s) {
          cost(l, e) = -sr;
          any = true;
        }
      }
    }
    if (any) {
      const std::vector<int> m = SolveAssignment(cost);
      for (size_t l = 0; l < lost.size(); ++l) {
        if (m[l] < 0) continue;
        Target& t = targets_[lost[l]];
        const int j = entering[m[l]];
        taken[m[l]] = true;
        // Linear interpolation of the gap (frames strictly between). Frame
        // numbers and times are the client's: a gap of more frames than its
        // time (at most max_lost_s) holds at the stream's rate, or of more
        // than kMaxInterpolatedFrames, gets no interpolated points, which
        // would otherwise be millions in one step.
        const int64_t f0 = t.last_frame, f1 = frame.frame_index;
        const double gap_s = std::min(frame.timestamp_s - t.last_t, options_.max_lost_s);
        const double fill_bound = std::min(2 * std::ceil(gap_s * options_.frame_rate_hz) + 1,
                                           static_cast<double>(kMaxInterpolatedFrames));
        if (options_.interpolate_gaps && exits[l] == 0 &&
            static_cast<double>(f1) - static_cast<double>(f0) - 1 <= fill_bound) {
          for (int64_t f = f0 + 1; f < f1; ++f) {
            const double r = static_cast<double>(f - f0) / static_cast<double>(f1 - f0);
            const Box& b0 = t.last_box;
            const Box& b1 = frame.detections[j].box;
            TrackPoint p;
            p.track_id = t.id;
            p.frame_index = f;
            p.timestamp_s = t.last_t + r * (frame.timestamp_s - t.last_t);
            p.box = {b0.left + r * (b1.left - b0.left), b0.top + r * (b1.top - b0.top),
                     b0.width + r * (b1.width - b0.width), b0.height + r * (b1.height - b0.height)};
            p.ground_m = t.last_ground + r * (obs[j].p - t.last_ground);
            p.confidence = t.last_conf;
            p.interpolated = true;
            result.points.push_back(p);
          }
        }
        t.state = TargetState::kActive;
        ++stats_.reidentifications;
        Observe(t, frame, j, obs, /*kalman_mode=*/false, result);
        result.detections[j] = {t.id, DetectionStatus::kTracked};
        result.events.push_back(
            {TrackEventType::kReidentified, t.id, frame.frame_index, frame.timestamp_s, {}});
      }
    }
  }

  // --- Births -------------------------------------------------------------
  for (size_t e = 0; e < entering.size(); ++e) {
    if (taken[e]) continue;
    const int j = entering[e];
    if (frame.detections[j].score < birth_score_now_) {
      result.detections[j] = {0, DetectionStatus::kRejected};
      continue;
    }
    if (static_cast<int>(targets_.size()) >= options_.max_targets) {
      return absl::ResourceExhaustedError(
          absl::StrCat("stream has ", targets_.size(), " targets, the limit (max_targets)"));
    }
    targets_.emplace_back();
    remove.push_back(false);
    Target& t = targets_.back();
    Observe(t, frame, j, obs, /*kalman_mode=*/false, result);
    result.detections[j] = {t.id, t.id > 0 ? DetectionStatus::kTracked
                                           : DetectionStatus::kTentative};
  }

  // --- Deletion -----------------------------------------------------------
  for (size_t i = 0; i < targets_.size(); ++i) {
    Target& t = targets_[i];
    if (t.state == TargetState::kLost && frame.timestamp_s - t.last_t > options_.max_lost_s) {
      remove[i] = true;
      result.events.push_back(
          GalleryEvent(TrackEventType::kDeleted, t, frame.frame_index, frame.timestamp_s));
    }
  }
  size_t w = 0;
  for (size_t i = 0; i < targets_.size(); ++i) {
    if (!remove[i]) {
      if (w != i) targets_[w] = std::move(targets_[i]);
      ++w;
    }
  }
  targets_.resize(w);
  CollectPoles(frame, result);
  return result;
}

StepResult MoanaTracker::Finish() {
  StepResult result;
  for (const Target& t : targets_) {
    if (t.id > 0) {
      result.events.push_back(GalleryEvent(TrackEventType::kDeleted, t, last_frame_, last_t_));
    }
  }
  targets_.clear();
  return result;
}

TrackerStats MoanaTracker::Stats() const {
  TrackerStats s = stats_;
  s.active_targets = s.lost_targets = s.tentative_targets = 0;
  s.appearance_bytes = 0;
  for (const Target& t : targets_) {
    if (t.state == TargetState::kActive) ++s.active_targets;
    if (t.state == TargetState::kLost) ++s.lost_targets;
    if (t.state == TargetState::kTentative) ++s.tentative_targets;
    if (t.model) s.appearance_bytes += t.model->MemoryBytes();
  }
  return s;
}


// Little-endian appends and bounds-checked reads for snapshots.
class SnapshotWriter {
 public:
  template <typename T>
  void Put(const T& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    const char* p = reinterpret_cast<const char*>(&v);
    out_.append(p, sizeof(T));
  }
  template <int R, int C>
  void Put(const Eigen::Matrix<double, R, C>& m) {
    for (int i = 0; i < R * C; ++i) Put(m.data()[i]);
  }
  void PutBytes(const std::string& b) {
    Put<uint64_t>(b.size());
    out_ += b;
  }
  std::string Take() { return std::move(out_); }

 private:
  std::string out_;
};

class SnapshotReader {
 public:
  explicit SnapshotReader(absl::string_view in) : in_(in) {}
  template <typename T>
  bool Get(T& v) {
    if (in_.size() - pos_ < sizeof(T) || pos_ > in_.size()) return false;
    std::memcpy(&v, in_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return true;
  }
  template <int R, int C>
  bool Get(Eigen::Matrix<double, R, C>& m) {
    for (int i = 0; i < R * C; ++i) {
      if (!Get(m.data()[i])) return false;
    }
    return true;
  }
  bool GetBytes(std::string& b) {
    uint64_t n = 0;
    if (!Get(n) || n > in_.size() - pos_) return false;
    b.assign(in_.data() + pos_, n);
    pos_ += n;
    return true;
  }
  bool done() const { return pos_ == in_.size(); }

 private:
  absl::string_view in_;
  size_t pos_ = 0;
};

constexpr char kSnapshotMagic[4] = {'M', 'O', 'T', 'S'};
// Version 2 added each target's output filter (camera_noise_output);
// version 3 the score gate, the camera check and the rejection counters;
// version 4 the online self-calibration (its poles, schedule and camera);
// version 5 the 2D mode's row model (RowHeightModel).
constexpr uint32_t kSnapshotVersion = 5;

void PutPoint(SnapshotWriter& w, const TrackPoint& p) {
  w.Put(p.track_id);
  w.Put(p.frame_index);
  w.Put(p.timestamp_s);
  w.Put(p.box);
  w.Put(p.ground_m.x());
  w.Put(p.ground_m.y());
  w.Put(p.confidence);
  w.Put<uint8_t>(p.interpolated);
}

bool GetPoint(SnapshotReader& r, TrackPoint& p) {
  double gx = 0, gy = 0;
  uint8_t interpolated = 0;
  const bool ok = r.Get(p.track_id) && r.Get(p.frame_index) && r.Get(p.timestamp_s) &&
                  r.Get(p.box) && r.Get(gx) && r.Get(gy) && r.Get(p.confidence) &&
                  r.Get(interpolated);
  p.ground_m = Eigen::Vector2d(gx, gy);
  p.interpolated = interpolated != 0;
  return ok;
}

std::string MoanaTracker::Snapshot() const {
  SnapshotWriter w;
  for (char c : kSnapshotMagic) w.Put(c);
  w.Put(kSnapshotVersion);
  w.Put<int32_t>(options_.use_appearance ? options_.SamplesPerCell() : 0);
  w.Put(next_id_);
  w.Put(last_frame_);
  w.Put(last_t_);
  w.Put<uint8_t>(started_);
  w.Put(pixel_scale_);
  w.Put(rng_.state());
  w.Put(stats_.frames);
  w.Put(stats_.confirmed_total);
  w.Put(stats_.reidentifications);
  w.Put(stats_.similarity_evaluations);
  for (const RunningStat* st : {&properties_.speed(), &properties_.width(), &properties_.height()}) {
    w.Put(st->count());
    w.Put(st->mean());
    w.Put(st->m2());
  }
  w.Put<uint64_t>(targets_.size());
  for (const Target& t : targets_) {
    w.Put(t.id);
    w.Put<int32_t>(static_cast<int32_t>(t.state));
    w.Put(t.kf.state());
    w.Put(t.kf.covariance());
    w.Put(t.output_kf.state());
    w.Put(t.output_kf.covariance());
    w.Put<int32_t>(t.hits);
    w.Put(t.last_frame);
    w.Put(t.last_t);
    w.Put(t.last_box);
    w.Put(t.last_ground.x());
    w.Put(t.last_ground.y());
    w.Put(t.last_conf);
    w.Put<uint8_t>(t.model.has_value());
    if (t.model) w.PutBytes(t.model->Serialize());
    w.Put<uint64_t>(t.pending.size());
    for (const TrackPoint& p : t.pending) PutPoint(w, p);
  }
  // Version 3.
  w.Put(stats_.detections);
  w.Put(stats_.rejected_score);
  w.Put(stats_.rejected_geometry);
  w.Put(stats_.rejected_duplicate);
  const std::vector<double> recent = score_gate_.Recent();
  w.Put<uint64_t>(recent.size());
  for (double s : recent) w.Put(s);
  w.Put<int32_t>(static_cast<int32_t>(camera_status_.state));
  w.PutBytes(camera_status_.reason);
  w.Put(camera_status_.dropped_at_frame);
  const CameraCheck::Saved check = camera_check_.Save();
  for (int v : {check.state, check.seen, check.measured, check.behind_or_above, check.plausible}) {
    w.Put<int32_t>(v);
  }
  w.Put<uint64_t>(check.heights.size());
  for (double h : check.heights) w.Put(h);
  w.PutBytes(check.reason);
  w.Put<uint64_t>(scale_heights_.size());
  for (double h : scale_heights_) w.Put(h);
  w.Put<uint8_t>(motion_.has_value());
  if (motion_) w.PutBytes(motion_->Serialize());
  // Version 4.
  w.Put<uint8_t>(calibrator_.has_value());
  if (calibrator_) w.PutBytes(calibrator_->Save());
  w.Put<uint8_t>(self_camera_);
  // Version 5.
  const RowHeightModel::State rows = row_heights_.SaveState();
  w.Put<uint64_t>(rows.samples.size());
  for (const auto& [y, h] : rows.samples) {
    w.Put(y);
    w.Put(h);
  }
  w.Put<int32_t>(rows.since_fit);
  w.Put<uint8_t>(rows.fitted);
  w.Put(rows.a);
  w.Put(rows.b);
  w.Put(rows.floor);
  return w.Take();
}

absl::Status MoanaTracker::LoadVersion3State(SnapshotReader& r) {
  auto bad = [](const char* what) {
    return absl::InvalidArgumentError(absl::StrCat("tracker snapshot: ", what));
  };
  uint64_t n = 0;
  if (!r.Get(stats_.detections) || !r.Get(stats_.rejected_score) ||
      !r.Get(stats_.rejected_geometry) || !r.Get(stats_.rejected_duplicate) || !r.Get(n) ||
      n > static_cast<uint64_t>(options_.score_window)) {
    return bad("truncated or bad score gate");
  }
  std::vector<double> recent(n);
  for (double& s : recent) {
    if (!r.Get(s)) return bad("truncated score gate");
  }
  score_gate_.Restore(recent);
  int32_t state = 0;
  if (!r.Get(state) || state < 0 || state > 3 || !r.GetBytes(camera_status_.reason) ||
      !r.Get(camera_status_.dropped_at_frame)) {
    return bad("truncated or bad camera status");
  }
  camera_status_.state = static_cast<CameraState>(state);
  // A self-calibrating stream's camera comes from the snapshot (version 4).
  if ((camera_status_.state == CameraState::kNone) != (camera_ == nullptr) &&
      camera_status_.state != CameraState::kDropped && !calibrator_.has_value()) {
    return bad("taken with a camera and restored without one, or the other way round");
  }
  if (camera_status_.state == CameraState::kDropped) camera_.reset();
  CameraCheck::Saved check;
  int32_t v[5];
  for (int32_t& x : v) {
    if (!r.Get(x)) return bad("truncated camera check");
  }
  check.state = v[0];
  check.seen = v[1];
  check.measured = v[2];
  check.behind_or_above = v[3];
  check.plausible = v[4];
  if (!r.Get(n) || n > 1000000) return bad("bad camera check");
  check.heights.resize(n);
  for (double& h : check.heights) {
    if (!r.Get(h)) return bad("truncated camera check");
  }
  if (!r.GetBytes(check.reason)) return bad("truncated camera check");
  camera_check_.Load(check);
  if (!r.Get(n) || n > static_cast<uint64_t>(kScaleBoxes)) return bad("bad pixel-scale boxes");
  scale_heights_.resize(n);
  for (double& h : scale_heights_) {
    if (!r.Get(h)) return bad("truncated pixel-scale boxes");
  }
  uint8_t has_motion = 0;
  if (!r.Get(has_motion) || (has_motion != 0) != motion_.has_value()) {
    return bad("taken with other camera-motion options");
  }
  if (has_motion) {
    std::string blob;
    if (!r.GetBytes(blob)) return bad("truncated camera motion");
    absl::StatusOr<CameraMotionEstimator> m =
        CameraMotionEstimator::Deserialize(blob, options_.camera_motion);
    if (!m.ok()) return m.status();
    motion_ = *std::move(m);
  }
  return absl::OkStatus();
}

absl::Status MoanaTracker::LoadVersion4State(SnapshotReader& r) {
  auto bad = [](const char* what) {
    return absl::InvalidArgumentError(absl::StrCat("tracker snapshot: ", what));
  };
  uint8_t has_calibrator = 0, self_camera = 0;
  if (!r.Get(has_calibrator) || (has_calibrator != 0) != calibrator_.has_value()) {
    return bad("taken with other self-calibration options (self_calibrate, or a camera)");
  }
  if (has_calibrator) {
    std::string blob;
    if (!r.GetBytes(blob)) return bad("truncated self-calibration");
    MOANA_RETURN_IF_ERROR(calibrator_->Load(blob));
  }
  if (!r.Get(self_camera)) return bad("truncated self-calibration");
  self_camera_ = self_camera != 0;
  if (self_camera_) {
    if (!calibrator_ || calibrator_->status().state != SelfCalibrationState::kAdopted) {
      return bad("a self-calibrated camera without its calibration");
    }
    absl::StatusOr<std::unique_ptr<Camera>> camera =
        ParseCamera(calibrator_->status().camera, "tracker snapshot self-calibration");
    if (!camera.ok()) return camera.status();
    camera_ = std::shared_ptr<const Camera>(*std::move(camera));
  }
  return absl::OkStatus();
}

absl::Status MoanaTracker::LoadVersion5State(SnapshotReader& r) {
  auto bad = [](const char* what) {
    return absl::InvalidArgumentError(absl::StrCat("tracker snapshot: ", what));
  };
  RowHeightModel::State rows;
  uint64_t n = 0;
  if (!r.Get(n) || n > static_cast<uint64_t>(kRowWindow)) return bad("bad row model");
  rows.samples.resize(n);
  for (auto& [y, h] : rows.samples) {
    if (!r.Get(y) || !r.Get(h)) return bad("truncated row model");
    if (!std::isfinite(y) || !std::isfinite(h) || !(h > 0)) return bad("bad row model sample");
  }
  int32_t since_fit = 0;
  uint8_t fitted = 0;
  if (!r.Get(since_fit) || !r.Get(fitted) || !r.Get(rows.a) || !r.Get(rows.b) ||
      !r.Get(rows.floor)) {
    return bad("truncated row model");
  }
  if (since_fit < 0 || !std::isfinite(rows.a) || !std::isfinite(rows.b) ||
      !std::isfinite(rows.floor)) {
    return bad("bad row model fit");
  }
  rows.since_fit = since_fit;
  rows.fitted = fitted != 0;
  row_heights_.Restore(rows);
  return absl::OkStatus();
}

absl::Status MoanaTracker::LoadSnapshot(absl::string_view bytes) {
  auto bad = [](const char* what) {
    return absl::InvalidArgumentError(absl::StrCat("tracker snapshot: ", what));
  };
  SnapshotReader r(bytes);
  char magic[4];
  for (char& c : magic) {
    if (!r.Get(c)) return bad("truncated header");
  }
  if (std::memcmp(magic, kSnapshotMagic, 4) != 0) return bad("not a MOANA tracker snapshot");
  uint32_t version = 0;
  int32_t samples = 0;
  if (!r.Get(version)) return bad("truncated header");
  if (version < 1 || version > kSnapshotVersion) {
    return absl::InvalidArgumentError(
        absl::StrCat("tracker snapshot: version ", version, " is not ", kSnapshotVersion));
  }
  if (!r.Get(samples)) return bad("truncated header");
  if (samples != (options_.use_appearance ? options_.SamplesPerCell() : 0)) {
    return bad("taken with other appearance options");
  }
  uint8_t started = 0;
  std::array<uint64_t, 2> rng_state{};
  if (!r.Get(next_id_) || !r.Get(last_frame_) || !r.Get(last_t_) || !r.Get(started) ||
      !r.Get(pixel_scale_) || !r.Get(rng_state) || !r.Get(stats_.frames) ||
      !r.Get(stats_.confirmed_total) || !r.Get(stats_.reidentifications) ||
      !r.Get(stats_.similarity_evaluations)) {
    return bad("truncated state");
  }
  started_ = started != 0;
  rng_.set_state(rng_state);
  for (RunningStat* st : {&properties_.mutable_speed(), &properties_.mutable_width(),
                          &properties_.mutable_height()}) {
    int64_t count = 0;
    double mean = 0, m2 = 0;
    if (!r.Get(count) || !r.Get(mean) || !r.Get(m2)) return bad("truncated property model");
    st->Restore(count, mean, m2);
  }
  uint64_t n = 0;
  if (!r.Get(n) || n > static_cast<uint64_t>(options_.max_targets)) return bad("bad target count");
  targets_.clear();
  for (uint64_t i = 0; i < n; ++i) {
    Target t;
    int32_t state = 0, hits = 0;
    KalmanState x;
    KalmanCovariance p;
    double gx = 0, gy = 0;
    uint8_t has_model = 0;
    if (!r.Get(t.id) || !r.Get(state) || !r.Get(x) || !r.Get(p)) return bad("truncated target");
    KalmanState output_x = x;
    KalmanCovariance output_p = p;
    // Version 1 has no output filter: it starts from the association one.
    if (version >= 2 && (!r.Get(output_x) || !r.Get(output_p))) return bad("truncated target");
    if (!r.Get(hits) || !r.Get(t.last_frame) || !r.Get(t.last_t) || !r.Get(t.last_box) ||
        !r.Get(gx) || !r.Get(gy) || !r.Get(t.last_conf) || !r.Get(has_model)) {
      return bad("truncated target");
    }
    if (state < 0 || state > 2) return bad("bad target state");
    t.state = static_cast<TargetState>(state);
    t.kf = GroundKalmanFilter(options_.kalman);
    t.kf.set_state(x, p);
    t.output_kf = GroundKalmanFilter(options_.kalman);
    t.output_kf.set_state(output_x, output_p);
    t.hits = hits;
    t.last_ground = Eigen::Vector2d(gx, gy);
    if (has_model) {
      std::string blob;
      if (!r.GetBytes(blob)) return bad("truncated appearance model");
      absl::StatusOr<AppearanceModel> m = AppearanceModel::Deserialize(blob, appearance_options_);
      if (!m.ok()) return m.status();
      t.model.emplace(*std::move(m));
    }
    uint64_t pending = 0;
    if (!r.Get(pending) || pending > 100000) return bad("bad pending count");
    for (uint64_t k = 0; k < pending; ++k) {
      TrackPoint pt;
      if (!GetPoint(r, pt)) return bad("truncated pending point");
      t.pending.push_back(pt);
    }
    targets_.push_back(std::move(t));
  }
  if (version >= 3) {
    MOANA_RETURN_IF_ERROR(LoadVersion3State(r));
    if (version >= 4) MOANA_RETURN_IF_ERROR(LoadVersion4State(r));
    if (version >= 5) MOANA_RETURN_IF_ERROR(LoadVersion5State(r));
    const bool metric = camera_status_.state == CameraState::kChecking ||
                        camera_status_.state == CameraState::kInUse;
    if (metric != (camera_ != nullptr)) {
      return bad("its camera state does not match the camera it was restored with");
    }
  } else {
    if (camera_ != nullptr) camera_status_.state = CameraState::kInUse;  // taken before cameras were checked
    // Versions 1 and 2 were taken when a 2D scale came from the first
    // frame's boxes alone: once set it is final (taken again from the next
    // boxes, it would rescale every ground coordinate in mid-stream).
    if (camera_ == nullptr && pixel_scale_ != 0) {
      scale_heights_.assign(kScaleBoxes, options_.assumed_person_height_m / pixel_scale_);
    }
  }
  if (!r.done()) return bad("trailing bytes");
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<std::unique_ptr<Tracker>> Tracker::Create(const TrackerOptions& options,
                                                         std::shared_ptr<const Camera> camera) {
  MOANA_RETURN_IF_ERROR(options.Validate());
  return std::unique_ptr<Tracker>(new MoanaTracker(options, std::move(camera)));
}

absl::StatusOr<std::unique_ptr<Tracker>> Tracker::Restore(const TrackerOptions& options,
                                                          std::shared_ptr<const Camera> camera,
                                                          absl::string_view snapshot) {
  MOANA_RETURN_IF_ERROR(options.Validate());
  auto tracker = std::make_unique<MoanaTracker>(options, std::move(camera));
  MOANA_RETURN_IF_ERROR(tracker->LoadSnapshot(snapshot));
  return std::unique_ptr<Tracker>(std::move(tracker));
}

}  // namespace moana::core
