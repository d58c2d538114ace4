// The MOANA online multi-object tracker (paper section III): 3D Kalman
// tracking on the ground plane, the online property model, the adaptive
// appearance model, cross-matching of grouped observations (eq. 11,
// Algorithm 1), re-identification of lost targets (eq. 12, Algorithm 2) and
// linear interpolation of re-identified gaps.
//
// One Tracker follows one camera stream. Frames go in strictly in order; each
// Step returns, in the order of the input detections, the track ID given to
// each detection, plus the trajectory points and events of the step (points
// may lie in the past: the back-filled start of a newly confirmed track, and
// the interpolated gap of a re-identified one).
//
//   TrackerOptions options;
//   options.frame_rate_hz = 7;
//   MOANA_ASSIGN_OR_RETURN(std::unique_ptr<Tracker> tracker,
//                          Tracker::Create(options, camera));  // camera may be null: 2D mode
//   for (each frame) {
//     MOANA_ASSIGN_OR_RETURN(StepResult r, tracker->Step({frame, t, &image, dets}));
//   }
//   StepResult last = tracker->Finish();
//
// Determinism: the same options (seed included), camera and inputs give the
// same outputs, bit for bit. Thread-compatible: one thread at a time.
#ifndef MOANA_CORE_TRACKER_TRACKER_H_
#define MOANA_CORE_TRACKER_TRACKER_H_

#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/appearance/appearance_model.h"
#include "core/common/types.h"
#include "core/geometry/camera.h"
#include "core/geometry/camera_check.h"
#include "core/motion/camera_motion.h"
#include "core/tracker/kalman_filter.h"
#include "core/tracker/online_calibration.h"
#include "core/tracker/property_model.h"
#include "core/tracker/row_height_model.h"
#include "opencv2/core.hpp"

namespace moana::core {

struct TrackerOptions {
  // Frame rate of the stream (Hz), > 0. Converts the appearance memory from
  // seconds to samples.
  double frame_rate_hz = 0;

  // Paper parameters (section IV), with the paper's defaults.
  double tau_p_m = 2.0;           // association distance threshold tau_P
  double eta_d = 1.0 / 30.0;      // depth step size eta_D of eq. 6
  double c_d = 1.0;               // constant c_D of eq. 6
  double tau_s = 0.30;            // re-identification threshold tau_s
  double appearance_seconds = 3;  // n in seconds (n = round(s x rate), 1..255)

  // Components (the ablations of Table IV). All off but Kalman = baseline.
  bool use_appearance = true;     // false: motion-only (no image work at all)
  bool cross_matching = true;     // false: grouped observations go to the nearest
  bool reidentification = true;   // false: a lost target never comes back
  bool property_model = true;     // false: no three-sigma rejection
  bool interpolate_gaps = true;   // fill re-identified gaps linearly

  AppearanceOptions appearance;   // samples is overwritten from appearance_seconds
  KalmanOptions kalman;
  PropertyModelOptions properties;

  // Our choices where the paper is silent.
  // An observation with less visible area than this is seriously occluded
  // (section III-D): its target leaves the active set, frozen.
  double visibility_threshold = 0.5;
  // How long a lost target waits for re-identification before it is deleted.
  double max_lost_s = 3.0;
  // A new target is tentative until it has been observed this many times in
  // a row; tentative targets that miss a frame are dropped as false positives.
  int confirm_hits = 3;
  // Detection scores. No detector's scale is assumed (ACF scores run about
  // 0..120, Faster R-CNN / YOLO give probabilities, DPM and SVMs margins
  // around 0): each score is ranked among the stream's last score_window
  // scores (ScoreGate), and the limits are quantiles of that window. A
  // detection below the min_score_quantile-th quantile is ignored; one below
  // the birth_score_quantile-th may continue an existing target but does
  // not start a new one (low-score boxes are mostly false positives or
  // people half hidden, whose targets already exist). Any increasing
  // rescaling of the scores gives the same tracks. 0 turns a limit off.
  double min_score_quantile = 0.10;
  double birth_score_quantile = 0.20;
  int score_window = 1000;
  // Associate the confirmed targets with the boxes at or above the birth
  // limit first, and only then the weak boxes with the targets left (as
  // ByteTrack does), so that a weak duplicate or a neighbour's half-hidden
  // box cannot take a target whose own strong box is there.
  bool two_stage_association = false;
  // Absolute limits, on top of the quantiles, for a user who knows the
  // detector's scale. -infinity (no limit) by default.
  double min_score = -std::numeric_limits<double>::infinity();
  double birth_min_score = -std::numeric_limits<double>::infinity();
  // The camera (a file, or self-calibrated) is checked against the stream's
  // first detections (CameraCheck: are they measurable, are they people's
  // heights?). One that fails is dropped and the stream is tracked in 2D,
  // with the reason in camera_status(). The frames before the decision are
  // tracked with the camera.
  bool check_camera = true;
  CameraCheckOptions camera_check;
  // Camera motion (a panning, shaking or carried camera), found from the
  // frames by CameraMotionEstimator (streams without frames have none). Once
  // the camera is found moving, a ground-plane camera is dropped (no single
  // calibration holds) and each frame's estimated image motion is applied to
  // the targets' 2D predictions before association, as BoT-SORT's camera
  // motion compensation does. A static camera pays one probe every
  // camera_motion.probe_every frames.
  bool compensate_camera_motion = true;
  CameraMotionOptions camera_motion;
  // Online self-calibration (OnlineCalibrator) of a tracker created without
  // a camera: it tracks in 2D while people's poles are collected from the
  // frames and detections (with their 2D track ids) for self_calibration_s
  // seconds, then calibrates the camera, checks it like any camera
  // (check_camera) and goes on on the ground plane; targets keep their ids.
  // A refusal (the data cannot determine a camera) keeps the stream in 2D,
  // with the reason in self_calibration(). freeze_calibration false refines
  // the camera at 2, 4 and 8 times the warm-up; true keeps the first.
  // No effect on a tracker created with a camera.
  bool self_calibrate = false;
  double self_calibration_s = 30;
  bool freeze_calibration = true;
  // The stream's image size (set by the caller from the stream; 0: unknown,
  // taken from the first frame's image). Self-calibration needs it: the
  // principal point is the image centre.
  int image_width = 0;
  int image_height = 0;
  // Ground-position measurement noise at w_D = 1 (m); scales with w_D. Used
  // when pixel_noise_frac is 0 or there is no camera.
  double position_sigma_m = 0.15;
  // Camera noise model (needs a camera; no effect in 2D mode): an
  // observation's (X, Y, W, H) noise is its box's pixel noise pushed through
  // the camera (MeasureBoxCovariance), each box edge (foot column and row,
  // head row, width) with a standard deviation of pixel_noise_frac x the box
  // height. Why: with a low camera looking along a street (TUD-Stadtmitte,
  // 1.7 m high) a few pixels of foot-row jitter are metres along the line of
  // sight but centimetres across it, so a round noise (position_sigma_m x
  // w_D) misjudges both. The uses below need pixel_noise_frac > 0.
  double pixel_noise_frac = 0.0;
  // Association distances (eq. 5, 11, 12) measured in the shape of the
  // observation's ground covariance: the Mahalanobis distance rescaled by
  // det^(1/4), so the gate keeps its area (tau_P, w_D and the costs keep
  // their meaning) but is stretched along the line of sight and narrowed
  // across it. Two people one behind the other, whose foot points jitter
  // into each other in depth, stay apart; a target is not taken by a
  // neighbour walking beside it.
  bool anisotropic_gate = false;
  // The association filter's measurement noise is the camera noise instead
  // of position_sigma_m x w_D. Measured worse on both sequences (see
  // BENCHMARKS.md): the filter then trusts its velocity for long in depth.
  bool camera_noise_filter = false;
  // The written ground position (TrackPoint::ground_m) is the posterior of a
  // second Kalman filter per target that is fed the camera noise, so depth
  // jitter is smoothed and sideways motion is not; association keeps its own
  // filter (camera_noise_filter decides its noise).
  bool camera_noise_output = false;
  // Bounds on the time term (t_j - t_i') of eq. 12: the floor lets a target
  // lost for one frame be re-identified within a sensible radius; the ceiling
  // stops the search radius from growing without end.
  double reid_min_gap_s = 1.0;
  double reid_max_gap_s = 1e9;
  // Reach: an observation farther from a target's prediction than a
  // person can move at max_speed_mps since the target was last seen, plus
  // reach_slack_m of measurement noise (both in units of the observation's
  // w_D; pseudo-metres in 2D), is not that target's, in association and in
  // re-identification alike. tau_P (and the re-identification floor
  // reid_min_gap_s) are radii for any time step: a target seen a frame ago
  // could otherwise take a person 2 m away, entering as it is missed.
  double max_speed_mps = 8.0;
  double reach_slack_m = 0.5;
  // Exits: a target lost while its box reached an image edge it was moving
  // towards (within edge_exit_margin of its box height) may have walked out
  // of view. It is re-identified only by an observation at that same edge
  // (within edge_entry_margin of the observation's height: whoever comes
  // back into view comes in there), and its gap is not interpolated (the
  // person was out of the image). Needs the image size (image_width and
  // image_height, else the frame's); without it the rule is off. A margin
  // of 0 turns the rule off.
  double edge_exit_margin = 0.05;
  double edge_entry_margin = 0.25;
  // Non-maximum suppression of the input: a detection overlapping a
  // higher-scoring one by more than this IoU is a duplicate and is rejected
  // (public detectors give several boxes per person). 1 disables it.
  double nms_iou = 0.4;
  // What happens to a target whose observation is seriously occluded:
  // kLose (paper, section III-D): it leaves the active set, model frozen, and
  // comes back only by re-identification; kCoast: it stays active for
  // association by eq. 5 but is neither updated nor output this frame.
  enum class OcclusionPolicy { kLose, kCoast };
  OcclusionPolicy occlusion_policy = OcclusionPolicy::kLose;
  // A confirmed target that misses its observation stays active (predicted,
  // not output) for this long before it is lost. 0 = the paper: lost at once.
  double coast_s = 0.0;
  // 2D mode: association distances and measurement noise in units of each
  // box's own height (assumed_person_height_m per box height) instead of one
  // pixel scale for the whole image, so that near and far people get gates
  // of their own size.
  bool scale_gate_2d = false;
  // 2D mode: the property model judges a box's size against the height
  // people's boxes have at its foot row, learned from the stream's followed
  // targets (RowHeightModel: height grows linearly with the foot row on a
  // flat ground), instead of against one pixel scale for the whole image, so
  // that a wrongly scaled false box is rejected wherever it stands.
  bool row_size_2d = true;
  // Person height assumed by the 2D mode (no camera) to turn pixels into
  // pseudo-metres.
  double assumed_person_height_m = 1.7;
  // Limit on live targets (active + lost); RESOURCE_EXHAUSTED beyond it.
  int max_targets = 5000;
  // Seed of the stream's random generator (appearance updates).
  uint64_t seed = 1;
  // Attach each lost or deleted target's appearance model to its event
  // (TrackEvent::appearance_model). Costs a copy of the model per event; does
  // not change the tracking.
  bool export_galleries = false;

  // The options as tuned on PETS09-S2L1 and TUD-Stadtmitte together (see
  // BENCHMARKS.md): the defaults above (the paper's parameters) except
  // tau_P = 1.5 m, tau_s = 0.10, eq. 10 normalised by the stored samples
  // (AppearanceOptions::normalize_by_stored), and the camera noise model
  // (pixel_noise_frac = 0.05) shaping the gate and the written ground
  // position. What the tools use unless told --profile paper.
  static TrackerOptions Tuned();

  // INVALID_ARGUMENT naming the field when a value is out of range.
  absl::Status Validate() const;
  // n for this frame rate.
  int SamplesPerCell() const;
};

// One frame of a stream.
struct FrameInput {
  int64_t frame_index = 0;        // increasing (MOTChallenge: 1-based)
  double timestamp_s = 0;         // non-decreasing
  const cv::Mat* image = nullptr; // BGR 8-bit; null or empty: no appearance work this frame
  std::vector<Detection> detections;
  // Crops mode: appearance from each detection's template patch instead of
  // `image`: one per detection, in their order, as MakeCrops
  // (core/appearance/crops.h) makes them (appearance.template_width x
  // template_height, CV_8UC3), with the frame's size in `image_size` (the
  // visibility mask needs it). The same observations as from the frame the
  // patches were made of; visibility and occlusion still come from the
  // boxes. Empty: appearance from `image`, which, when given as well, then
  // serves camera motion only.
  std::vector<cv::Mat> crops;
  cv::Size image_size;
};

enum class DetectionStatus {
  kTracked,    // given the ID of a confirmed target
  kTentative,  // belongs to a new target not yet confirmed (track_id 0)
  kOccluded,   // seriously occluded: not used this frame (track_id 0)
  kRejected,   // false positive: low score, implausible size, above the horizon
};

struct DetectionOutcome {
  int64_t track_id = 0;  // > 0 when kTracked
  DetectionStatus status = DetectionStatus::kRejected;
};

struct TrackPoint {
  int64_t track_id = 0;
  int64_t frame_index = 0;
  double timestamp_s = 0;
  Box box;
  Eigen::Vector2d ground_m = Eigen::Vector2d::Zero();
  double confidence = 0;
  bool interpolated = false;
};

enum class TrackEventType { kConfirmed, kLost, kReidentified, kDeleted };

struct TrackEvent {
  TrackEventType type = TrackEventType::kConfirmed;
  int64_t track_id = 0;
  int64_t frame_index = 0;
  double timestamp_s = 0;
  // kLost and kDeleted, when TrackerOptions::export_galleries: the target's
  // appearance model as it was frozen (AppearanceModel::Serialize), for the
  // re-identification gallery. Empty otherwise or when it has none.
  std::string appearance_model;
};

struct StepResult {
  std::vector<DetectionOutcome> detections;  // one per input detection, same order
  std::vector<TrackPoint> points;            // new trajectory points (some in the past)
  std::vector<TrackEvent> events;
};

struct TrackerStats {
  int64_t frames = 0;
  // Detections received, and those rejected before association, by cause
  // (score below the limits, not measurable by the camera or of an
  // implausible size, duplicate of a better box).
  int64_t detections = 0;
  int64_t rejected_score = 0;
  int64_t rejected_geometry = 0;
  int64_t rejected_duplicate = 0;
  int64_t active_targets = 0;
  int64_t lost_targets = 0;
  int64_t tentative_targets = 0;
  int64_t confirmed_total = 0;
  int64_t reidentifications = 0;
  int64_t similarity_evaluations = 0;
  size_t appearance_bytes = 0;
};

// What became of the stream's camera.
enum class CameraState {
  kNone,      // created without one: 2D
  kChecking,  // in use, CameraCheck not yet decided
  kInUse,     // checked and in use: tracking on the ground plane
  kDropped,   // failed the check: 2D from then on (reason says why)
};

struct CameraStatus {
  CameraState state = CameraState::kNone;
  std::string reason;  // the check's figures, or why it was dropped; empty before
  int64_t dropped_at_frame = 0;  // kDropped: the frame of the decision
  // The frames show the camera moving (CameraMotionEstimator): 2D with the
  // image motion compensated, whatever the camera was.
  bool moving = false;
};

// "none", "checking", "in use", "dropped".
const char* CameraStateName(CameraState state);

// A warning for a stream that received plenty of detections (at least
// `min_detections`) and confirmed no track, with where the detections went
// (score limits, camera or size, duplicates, never confirmed); empty when
// the stream is not in that state. Such a run is a misconfiguration far more
// often than an empty scene, and must never pass as a quiet empty result.
std::string QuietStreamWarning(const TrackerStats& stats, int64_t min_detections = 50);

class Tracker {
 public:
  // `camera` may be null: the tracker then works in 2D (pseudo-metres from
  // the image plane). INVALID_ARGUMENT when the options are invalid.
  static absl::StatusOr<std::unique_ptr<Tracker>> Create(const TrackerOptions& options,
                                                         std::shared_ptr<const Camera> camera);
  virtual ~Tracker() = default;

  // Processes one frame. INVALID_ARGUMENT (naming the field and detection
  // index) for a frame index that does not increase, a timestamp that goes
  // backwards, a non-finite box or score, a box of non-positive size, an
  // image that is not 8-bit BGR, or crops that are not one template-sized
  // 8-bit BGR patch per detection with a positive image_size; the tracker
  // state is unchanged then.
  // RESOURCE_EXHAUSTED when max_targets would be exceeded.
  virtual absl::StatusOr<StepResult> Step(const FrameInput& frame) = 0;

  // Ends the stream: deletes every target (kDeleted events). No points.
  virtual StepResult Finish() = 0;

  virtual TrackerStats Stats() const = 0;
  // Whether the trajectory points' ground_m are metres on the ground plane
  // (kChecking, kInUse) or 2D pseudo-metres (kNone, kDropped; after a drop,
  // the points before it were metres).
  virtual CameraStatus camera_status() const = 0;
  // What the online self-calibration has done (state kOff for a tracker
  // created with a camera or with self_calibrate off): the adopted camera's
  // text and parameters with their SDs, or why it was refused.
  virtual SelfCalibrationStatus self_calibration() const = 0;
  virtual const TrackerOptions& options() const = 0;

  // The whole state (targets with their Kalman states and appearance models,
  // the property model, the ID counter, the random generator, the last frame
  // and time, the online self-calibration's poles and camera) in a versioned
  // binary form ("MOTS", version 4; versions 1 to 3 are still read). A
  // tracker restored from it with the same options and camera (null for a
  // self-calibrating stream: its camera is in the snapshot) continues as this
  // one would (exactly, but for the pole collector's background model, which
  // learns again: see online_calibration.h).
  virtual std::string Snapshot() const = 0;
  // The frame index of the last frame processed (0 before the first).
  virtual int64_t last_frame_index() const = 0;

  // Rebuilds a tracker from Snapshot(). INVALID_ARGUMENT when the bytes are
  // truncated, of another format or version, or were taken with options that
  // give a different appearance layout.
  static absl::StatusOr<std::unique_ptr<Tracker>> Restore(const TrackerOptions& options,
                                                          std::shared_ptr<const Camera> camera,
                                                          absl::string_view snapshot);
};

}  // namespace moana::core

#endif  // MOANA_CORE_TRACKER_TRACKER_H_
