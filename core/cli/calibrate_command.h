// `moana calibrate SEQ_DIR -o CAMERA.txt`: self-calibrates a sequence's
// camera offline, as a stream does online (core/tracker/online_calibration.h):
// people's poles from the frames (foreground blob axes; box centre lines
// with --no-frames) and the detections, with the ids of a motion-only 2D
// tracking pass so that one person gives poles at several depths, then
// SelfCalibrateFromPoles. Writes the camera in the "moana-camera v1" format
// (Camera::Serialize, readable by LoadCamera and --calib) and prints each
// parameter with its standard deviation. Exit 0 on success; 1 when the data
// cannot determine a camera (the reason is printed); 2 for bad arguments.
#ifndef MOANA_CORE_CLI_CALIBRATE_COMMAND_H_
#define MOANA_CORE_CLI_CALIBRATE_COMMAND_H_

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "core/geometry/self_calibration.h"
#include "core/mot/mot_io.h"

namespace moana::cli {

// Exit code of the command; argv excludes the program name and "calibrate".
int RunCalibrateCommand(int argc, const char* const* argv);

struct CalibrateRun {
  core::SelfCalibrationResult result;
  int64_t poles = 0;   // pole samples collected
  int frames = 0;      // frames read
};

// Collects poles over the first `seconds` (<= 0: all) of `seq` (frames read
// from img1/ when `use_frames` and present) and calibrates.
// FAILED_PRECONDITION (SelfCalibrateFromPoles' reason) when the data cannot
// determine a camera; NOT_FOUND / INVALID_ARGUMENT for a missing or
// undecodable frame.
absl::StatusOr<CalibrateRun> CalibrateSequence(const core::Sequence& seq, double seconds,
                                               bool use_frames, double person_height_m,
                                               bool progress);

}  // namespace moana::cli

#endif  // MOANA_CORE_CLI_CALIBRATE_COMMAND_H_
