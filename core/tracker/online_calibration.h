// Online self-calibration of a stream opened without a camera (issue 10,
// "in the service"): while the tracker works in 2D, an OnlineCalibrator
// collects people as poles (PoleCollector) from the frames, the detections
// and their 2D track ids; after the warm-up it calibrates the camera
// (SelfCalibrateFromPoles) and hands it to the tracker, which checks it
// (CameraCheck) and switches to the ground plane keeping the identities.
//
// Schedule (seconds after the stream's first frame, `warmup_s` = W):
//   - the first attempt at W; an attempt the data cannot decide (too few
//     people, one depth only, ...) is refused with the reason and tried
//     again at 2W, 4W, 8W on the poles collected meanwhile;
//   - with `freeze` false, an adopted camera is refined the same way at 2W,
//     4W and 8W (each success replaces it); with `freeze` true it is kept.
//   After the last attempt (8W) nothing more is collected.
//
//   OnlineCalibrator cal({/*warmup_s=*/30, /*freeze=*/true, 1.7, 768, 576});
//   for (each frame) {
//     if (cal.Due(t)) camera = cal.Calibrate(frame_index, t);  // null: refused
//     ... track ...
//     cal.Add(frame_index, t, image, detections, track_ids);
//   }
//
// Determinism: a pure function of what is added, in order. The saved state
// (Save/Load) keeps the poles and the schedule; the pole collector's
// background model is not kept (it learns again from the next frames), so a
// stream with frames restored mid-warm-up may take slightly other poles
// than one that ran through. Thread-compatible.
#ifndef MOANA_CORE_TRACKER_ONLINE_CALIBRATION_H_
#define MOANA_CORE_TRACKER_ONLINE_CALIBRATION_H_

#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/common/types.h"
#include "core/geometry/camera.h"

namespace cv {
class Mat;
}

namespace moana::core {

class PoleCollector;

enum class SelfCalibrationState {
  kOff,         // the stream has a camera, or self-calibration is off
  kCollecting,  // warming up: poles are being collected, tracking in 2D
  kAdopted,     // a self-calibrated camera is the stream's camera
  kRefused,     // no camera: the data could not determine one, or it was
                // rejected (reason says why); tracking in 2D
};

// "off", "collecting", "adopted", "refused".
const char* SelfCalibrationStateName(SelfCalibrationState state);

// What the stream's self-calibration has done, for the camera status, the
// service's StreamInfo and the store.
struct SelfCalibrationStatus {
  static constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  SelfCalibrationState state = SelfCalibrationState::kOff;
  int attempts = 0;
  // The last attempt (0 before the first): the frame at which its camera
  // was adopted, or refused.
  int64_t frame_index = 0;
  double timestamp_s = 0;
  int64_t poles = 0;       // pole samples the last attempt used
  int lean_poles = 0;      // of them, foreground poles with a measured lean
  int inliers = 0;
  // The parameters of the last successful calibration, with one standard
  // deviation each (NaN when not computed).
  double focal_px = kNaN, focal_sd_px = kNaN;
  double tilt_deg = kNaN, tilt_sd_deg = kNaN;
  double roll_deg = kNaN, roll_sd_deg = kNaN;
  double camera_height_m = kNaN, camera_height_sd_m = kNaN;
  // The focal length came from the field-of-view prior (boxes only, no lean).
  bool focal_from_prior = true;
  std::string camera;  // kAdopted: the camera, Camera::Serialize() ("moana-camera v1")
  std::string reason;  // kRefused: why, in words; otherwise what was done
};

// A text form for the store and the web API: "moana-self-calibration v1",
// then one `key value` line per field, then "camera" and the camera text.
std::string SelfCalibrationText(const SelfCalibrationStatus& status);
// Parses SelfCalibrationText. INVALID_ARGUMENT naming the line when the text
// is not of that form.
absl::StatusOr<SelfCalibrationStatus> ParseSelfCalibrationText(absl::string_view text);

class OnlineCalibrator {
 public:
  struct Params {
    double warmup_s = 30;           // > 0
    bool freeze = true;
    double person_height_m = 1.7;   // the metric scale
    int image_width = 0;            // 0: taken from the first frame's image
    int image_height = 0;
  };
  explicit OnlineCalibrator(const Params& params);
  ~OnlineCalibrator();
  OnlineCalibrator(OnlineCalibrator&&) noexcept;
  OnlineCalibrator& operator=(OnlineCalibrator&&) noexcept;

  // True when an attempt is due at `timestamp_s` (the first frame's time is
  // the origin).
  bool Due(double timestamp_s) const;
  // Calibrates from the poles collected so far. Returns the camera on
  // success (status().state kAdopted); null when refused (kRefused, the
  // reason in status()). Either way the next attempt is scheduled.
  std::unique_ptr<Camera> Calibrate(int64_t frame_index, double timestamp_s);
  // Collects the poles of one tracked frame (`track_ids`: one per detection,
  // 0 for none). No-op once the schedule is over.
  void Add(int64_t frame_index, double timestamp_s, const cv::Mat* image,
           const std::vector<Detection>& detections, const std::vector<int64_t>& track_ids);
  // The adopted camera was rejected by the tracker (camera check, moving
  // camera): kRefused with `reason`. With `final`, or with freeze, no attempt
  // follows.
  void Reject(const std::string& reason, bool final);
  // Whether poles are still collected or an attempt is still to come.
  bool active() const { return next_attempt_ >= 0; }

  const SelfCalibrationStatus& status() const { return status_; }

  // The state (poles, schedule, status) in a versioned binary form.
  std::string Save() const;
  // INVALID_ARGUMENT for truncated or foreign bytes.
  absl::Status Load(absl::string_view saved);

 private:
  void EnsureCollector(const cv::Mat* image);

  Params params_;
  std::unique_ptr<PoleCollector> poles_;
  bool started_ = false;
  double first_t_ = 0;
  // Index into the schedule (multiples 1, 2, 4, 8 of warmup_s) of the next
  // attempt; -1 when none is to come.
  int next_attempt_ = 0;
  SelfCalibrationStatus status_;
};

}  // namespace moana::core

#endif  // MOANA_CORE_TRACKER_ONLINE_CALIBRATION_H_
