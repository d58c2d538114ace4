// `moana track SEQ_DIR -o RESULT.txt [--calib FILE] [options]`: runs the
// tracker offline over a MOTChallenge sequence folder and writes the result
// file (with ground-plane coordinates when the tracker has a camera).
#ifndef MOANA_CORE_CLI_TRACK_COMMAND_H_
#define MOANA_CORE_CLI_TRACK_COMMAND_H_

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/common/args.h"
#include "core/geometry/camera.h"
#include "core/mot/mot_io.h"
#include "core/tracker/tracker.h"

namespace moana::cli {

// Exit code of the command; argv excludes the program name and "track".
int RunTrackCommand(int argc, const char* const* argv);

// Applies the tracker flags (--profile, --mode, --tau-p, ...) to `options`.
// --profile replaces `options` first; without it the flags modify what the
// caller passed (our tools start from TrackerOptions::Tuned()).
absl::Status ApplyTrackerFlags(common::Args& args, core::TrackerOptions& options);
std::string TrackerFlagsHelp();

// Chooses the camera of a sequence: --calib FILE, else SEQ/calib/<one file>,
// else a ground homography fitted to det.txt's world columns, else
// self-calibration from confident detections, else none (2D). `calib_flag`
// may also be "det", "self" or "none" to force one, or "online" for none
// (the caller turns TrackerOptions::self_calibrate on).
// `how` says which.
absl::StatusOr<std::shared_ptr<const core::Camera>> ChooseCamera(const core::Sequence& seq,
                                                                 const std::string& calib_flag,
                                                                 std::string* how);

// LoadSequence(dir), with the detections of `det_file` (--det) instead of
// det/det.txt when it is not empty. Errors name the file.
absl::StatusOr<core::Sequence> LoadSequenceWithDetections(const std::string& dir,
                                                          const std::string& det_file);

// Reads frame `frame` (1-based) of `seq` from img1/ into `image` (BGR),
// decoded at 1 / `reduce_factor` of its size (1, 2, 4 or 8: libjpeg's DCT
// scaling, see core/appearance/crops.h). NOT_FOUND for a missing frame,
// INVALID_ARGUMENT for one that cannot be decoded, naming the file.
absl::Status ReadFrame(const core::Sequence& seq, int frame, cv::Mat* image,
                       int reduce_factor = 1);

struct OfflineRun {
  std::vector<core::MotRow> rows;  // sorted by frame, then track id
  double track_seconds = 0;        // tracker only
  double decode_seconds = 0;       // image reading and decoding (and making crops)
  int frames_reduced = 0;          // frames decoded at reduced scale (FrameMode)
  int frames = 0;
  core::TrackerStats stats;        // at the end of the sequence, before Finish
  int64_t peak_targets = 0;        // most live targets (active + lost + tentative)
  size_t peak_appearance_bytes = 0;
  core::CameraStatus camera;       // what became of the camera (checked, dropped, ...)
  core::SelfCalibrationStatus self_calibration;  // the online self-calibration's
};

// Gives the decoded frame `f` (1-based) at 1/reduce_factor of its size
// (1, 2, 4 or 8: cv::IMREAD_REDUCED_COLOR_<f>), or null for none
// (motion-only), or an error (missing or undecodable image).
using FrameSource = std::function<absl::StatusOr<const cv::Mat*>(int frame, int reduce_factor)>;

// How the frames reach the tracker: the service's modes, offline.
struct FrameMode {
  // Crops mode: the tracker gets each detection's template patch
  // (core::MakeCrops) and the frame's size, never the frame: what
  // `moana-client replay --crops` sends and the server tracks.
  bool crops = false;
  // Reduced-scale decoding, as `moana-server --reduced-decode`: each frame is
  // decoded at 1/f of its size, f = core::ReducedDecodeFactor(its detections,
  // reduced_decode_min_ratio, reduced_decode_max_factor), and tracked as
  // crops made from that (so never with camera motion). 1: off.
  int reduced_decode_max_factor = 1;
  double reduced_decode_min_ratio = 1.0;
};

// Tracks a whole loaded sequence with frames from `frames` (may be empty:
// motion-only). Options without an image size (0 x 0) get the sequence's
// imWidth x imHeight, as a replay's OpenStream declares it. Crops and reduced decoding need frames and the sequence's
// imWidth x imHeight (INVALID_ARGUMENT otherwise).
absl::StatusOr<OfflineRun> TrackFrames(const core::Sequence& seq,
                                       const core::TrackerOptions& options,
                                       std::shared_ptr<const core::Camera> camera,
                                       const FrameSource& frames, bool progress,
                                       const FrameMode& mode = FrameMode());

// Converts trajectory points to MOTChallenge rows sorted by frame, then id
// (ground coordinates only when `with_ground`).
std::vector<core::MotRow> PointsToRows(std::vector<core::TrackPoint> points, bool with_ground);

// Tracks a whole loaded sequence. With `use_images` false no image is read.
absl::StatusOr<OfflineRun> TrackSequence(const core::Sequence& seq,
                                         const core::TrackerOptions& options,
                                         std::shared_ptr<const core::Camera> camera,
                                         bool use_images, bool progress,
                                         const FrameMode& mode = FrameMode());

}  // namespace moana::cli

#endif  // MOANA_CORE_CLI_TRACK_COMMAND_H_
