// Deterministic synthetic MOTChallenge sequences: pedestrians walking on a
// ground plane, seen by a calibrated static camera, with ground truth, a
// simulated detector and the calibration. Used by the golden tests, the
// benchmarks and the README's default run (`moana synth`).
//
// A sequence folder OUT gets:
//   OUT/seqinfo.ini          [Sequence] name, imDir=img1, frameRate, seqLength,
//                            imWidth, imHeight, imExt=.jpg
//   OUT/img1/000001.jpg ...  rendered frames (JPEG, fixed quality)
//   OUT/gt/gt.txt            frame,id,left,top,w,h,1,worldX,worldY,-1
//   OUT/det/det.txt          frame,-1,left,top,w,h,score,worldX,worldY,-1
//   OUT/calib/camera.txt     "moana-camera v1": 3x4 projection, world metres
//                            (Z up, ground Z = 0) -> pixels. Only for a static
//                            camera: when it pans or shakes (pan_deg_per_s,
//                            pan_sweep_deg or shake_px non-zero) no single
//                            calibration exists, and neither calib/ nor the
//                            file is written; det.txt then writes -1 for the
//                            world columns too (one homography fitted to them
//                            would hold for no frame). gt keeps them.
// World coordinates are those of the person's foot point on the ground. A gt
// box is symmetric about the projected foot point: its bottom centre is
// exactly Project(worldX, worldY, 0); its top is the head top and its width
// covers arms and legs. Ground truth is written while any part of the box is
// inside the image. Rows are sorted by frame, then id (gt) / emission (det).
//
// Determinism: the same options (seed included) give byte-identical files.
// Options added later (score models, grid jitter, per-person bias, camera
// motion) draw from their own random streams, or none, so a sequence made
// with them at their defaults is the one made before they existed.
//
// Example:
//   MOANA_ASSIGN_OR_RETURN(SynthOptions options, SynthPreset("ci"));
//   options.seed = 7;
//   MOANA_RETURN_IF_ERROR(GenerateSequence(options, "/tmp/ci-seq"));
#ifndef MOANA_CORE_SYNTH_SYNTH_H_
#define MOANA_CORE_SYNTH_SYNTH_H_

#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/common/types.h"

namespace moana::core {

// How the simulated detector scores a box. Each maps the same hidden quality
// (visibility plus noise for a true positive, a uniform draw for a false
// positive) onto the scale of a family of real detectors, so the tracker's
// score thresholds can be checked against scales nobody tuned them for.
enum class ScoreModel {
  kAcf,          // ACF/DPM-like confidences, about 1..100 (MOT16's public detections)
  kProbability,  // calibrated [0, 1], as Faster R-CNN or YOLO release them
  kMargin,       // raw SVM/DPM margins, negatives allowed (about -1..3)
};
// "acf", "probability", "margin"; INVALID_ARGUMENT listing them otherwise.
absl::StatusOr<ScoreModel> ParseScoreModel(absl::string_view name);
const char* ScoreModelName(ScoreModel model);

// How a detection's box departs from the truth.
enum class JitterStyle {
  kGaussian,  // independent Gaussian noise on centre, foot, height and width
  kGrid,      // the same noise, then snapped to a sliding-window detector's grid
};
// "gaussian", "grid"; INVALID_ARGUMENT listing them otherwise.
absl::StatusOr<JitterStyle> ParseJitterStyle(absl::string_view name);
const char* JitterStyleName(JitterStyle style);

struct SynthOptions {
  std::string name = "SYNTH";  // seqinfo.ini name
  int width = 640;             // image size, pixels, in [64, 8192]
  int height = 480;
  double fps = 10;   // frames per second, in (0, 240]
  int frames = 100;  // sequence length, in [1, 1000000]
  int people = 6;    // people in the scene region at a time, in [0, 1000]
  uint64_t seed = 1;

  // Camera: height above the ground, angle of the optical axis below the
  // horizontal, horizontal field of view; the scene region reaches at most
  // region_far_m along the ground.
  double camera_height_m = 6.0;   // (0.5, 100]
  double camera_tilt_deg = 30;    // [5, 85]
  double camera_hfov_deg = 60;    // [10, 150]
  double region_far_m = 25;       // > 2

  // Static occluders: pillars (square, pillar_width_m wide, 3 m tall) and
  // low crates, placed in the middle of the region.
  int pillars = 1;                // [0, 50]
  double pillar_width_m = 0.5;    // (0, 10]
  int crates = 0;                 // [0, 50]

  // Motion.
  double speed_min_mps = 1.0;     // 0 < min <= max <= 5
  double speed_max_mps = 1.6;
  double group_fraction = 0.25;   // chance a spawn is a group of 2-3, [0, 1]
  double lateral_fraction = 0.3;  // chance a spawn walks across (X), [0, 1]
  bool similar_clothes = false;   // everybody wears near-identical clothes
  // Rate (per second) at which a person walking alone who is hidden (under
  // half visible in the last frame) turns back, 120-240 degrees, at once and
  // out of sight: a constant-velocity prediction then points the wrong way
  // when the person reappears. Once per hidden spell. [0, 100]; 0 is off.
  double turn_when_hidden = 0;

  // Image effects.
  double illumination_drift = 0.12;  // amplitude of the global gain drift, [0, 0.5]
  double noise_sigma = 3.0;          // sensor noise, grey levels, [0, 50]
  bool motion_blur = false;          // slight blur of every frame
  int jpeg_quality = 90;             // [1, 100]

  // Simulated detector.
  double detector_recall = 0.94;          // detection chance when fully visible, [0, 1]
  double false_positives_per_frame = 0.3; // mean count, [0, 50]
  double box_jitter = 0.05;               // sigma of box noise as a fraction of h, [0, 0.5]
  // Score scale; see ScoreModel. True-positive scores rise with visibility
  // (and fall for boxes under ~50 px in the new models) and overlap the
  // false positives' range, as a real detector's do.
  ScoreModel score_model = ScoreModel::kAcf;
  // Release threshold: detections scoring below it are not written (SORT's
  // Faster R-CNN detections were released at 0.5). -infinity keeps all;
  // otherwise it must be on the model's scale: [0, 100] for kAcf, [0, 1] for
  // kProbability, [-5, 5] for kMargin.
  double score_floor = -std::numeric_limits<double>::infinity();
  JitterStyle jitter_style = JitterStyle::kGaussian;
  // kGrid: a sliding-window detector (ACF) scans an image pyramid with a
  // fixed stride, so box heights and widths come in steps of a constant ratio
  // and positions in steps that grow with the box. grid_scale_step is that
  // ratio, (1, 2]; grid_stride_px the position step of a 100 px tall box,
  // [0.5, 32] (4 px for ACF's 100 px INRIA model at its own scale).
  double grid_scale_step = 1.09;
  double grid_stride_px = 6;
  // A person's detections share a bias that lasts the whole sequence: sigma,
  // as a fraction of the box height, of a fixed offset of the centre and foot
  // and of a fixed relative change of height and width. [0, 0.3]; 0 is off.
  // (Real detectors fit some people consistently loose or tight.)
  double box_bias = 0;

  // Camera motion about the camera's own centre (it stays at (0, 0, h)):
  // yaw(t) = pan_deg_per_s * t + pan_sweep_deg * sin(2 pi t / pan_sweep_period_s),
  // positive to the right (the scene moves left in the image). People walk in
  // the region seen over the whole yaw range (capped at +-45 degrees), the
  // background and occluders are rendered through the moving camera, gt and
  // det boxes follow it and gt world X, Y stay valid. A moving camera
  // writes no calib/ and no det.txt world columns (see the file list above);
  // SynthSummary still has them.
  double pan_deg_per_s = 0;        // [-90, 90]
  double pan_sweep_deg = 0;        // amplitude, [0, 90]
  double pan_sweep_period_s = 10;  // [0.5, 3600]
  // Hand-held shake: each frame's yaw and pitch depart from the pan by a
  // random angle whose image displacement has this standard deviation
  // (pixels at the image centre), correlated from frame to frame. [0, 50];
  // 0 is off.
  double shake_px = 0;

  // Output.
  bool write_images = true;   // false writes everything but img1/ (faster tests)
  bool overwrite = false;     // allow a non-empty OUT (replaces our files there)
  bool show_progress = false; // one-line progress on stderr

  // True when pan or shake make the camera move (and no calib/ is written).
  bool CameraMoves() const { return pan_deg_per_s != 0 || pan_sweep_deg != 0 || shake_px != 0; }

  // INVALID_ARGUMENT naming the first bad field and its value.
  absl::Status Validate() const;
};

// The names of the presets, in a fixed order: pets, tud, crowd, similar,
// occlusion, crossing, ci, then the detector and camera variants pets-prob,
// tud-margin, grid, pan, shake, lowfps, highfps, small, large.
std::vector<std::string> SynthPresetNames();
// A one-line description of a preset (empty for an unknown name).
std::string SynthPresetDescription(absl::string_view name);
// The options of a named preset; INVALID_ARGUMENT naming the preset and
// listing the valid names when unknown.
absl::StatusOr<SynthOptions> SynthPreset(absl::string_view name);

// One ground-truth row as simulated, with what the files leave out.
struct SynthTruth {
  int frame = 0;  // 1-based
  int id = 0;
  Box box;
  double world_x = 0, world_y = 0;
  double visibility = 1;  // unoccluded, in-image fraction of the box, [0, 1]
  bool front_visible = false;  // the shirt front faces the camera
};

struct SynthDetection {
  int frame = 0;
  Box box;
  double score = 0;
  int truth_id = -1;  // the gt id it came from; -1 for a false positive
  double world_x = -1, world_y = -1;
};

struct SynthSummary {
  int frames = 0;
  int people = 0;  // distinct ids written to gt
  std::vector<SynthTruth> truth;
  std::vector<SynthDetection> detections;
  double render_seconds = 0;  // wall time spent rendering and encoding frames
};

// Renders the sequence into `out_dir` (created with its parents). Errors:
// INVALID_ARGUMENT from Validate(); FAILED_PRECONDITION naming the folder when
// it is not empty and !overwrite; INTERNAL / PERMISSION_DENIED naming the path
// that could not be created or written. `summary` may be null.
absl::Status GenerateSequence(const SynthOptions& options, const std::string& out_dir);
absl::Status GenerateSequence(const SynthOptions& options, const std::string& out_dir,
                              SynthSummary* summary);

// The simulation alone (no files, no images): ground truth and detections.
// Exactly the rows GenerateSequence writes for the same options.
absl::StatusOr<SynthSummary> SimulateSequence(const SynthOptions& options);

}  // namespace moana::core

#endif  // MOANA_CORE_SYNTH_SYNTH_H_
