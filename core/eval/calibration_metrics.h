// How good an estimated camera is against a known one, in the terms the
// self-calibration literature uses (focal length, tilt, roll, camera height)
// and in the terms a tracker cares about (where people end up on the ground).
//
//   - PinholeParameters: any Camera (Tsai with distortion, a homography
//     upgrade, a self-calibrated projection) is approximated by the pinhole
//     that best reproduces it (a DLT fit to its projections of a grid of
//     ground and head-height points in view), then decomposed into focal
//     length, tilt (optical axis below the horizontal), roll (image x axis
//     against the horizontal) and camera height above the ground.
//   - CompareOnGround: ground-truth foot points through both cameras; the
//     estimated ground positions are aligned to the true ones by the best
//     rigid motion of the plane (rotation + translation, no scale: a
//     self-calibrated world frame is the camera's own), and the residuals
//     reported; plus the error of same-frame distances between people, which
//     needs no alignment at all.
//
// Example:
//   MOANA_ASSIGN_OR_RETURN(PinholeParameters truth, ApproximatePinhole(*tsai));
//   MOANA_ASSIGN_OR_RETURN(GroundComparison g, CompareOnGround(*estimated, *tsai, gt_rows));
//   std::printf("median %.2f m, p90 %.2f m\n", g.aligned_median_m, g.aligned_p90_m);
//
// Thread-safe: pure functions.
#ifndef MOANA_CORE_EVAL_CALIBRATION_METRICS_H_
#define MOANA_CORE_EVAL_CALIBRATION_METRICS_H_

#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/geometry/camera.h"
#include "core/mot/mot_io.h"

namespace moana::core::eval {

struct PinholeParameters {
  double focal_px = 0;   // mean of the horizontal and vertical focal lengths
  double tilt_rad = 0;   // optical axis below the horizontal (> 0 looking down)
  double roll_rad = 0;   // rotation about the optical axis (image x axis against the horizontal)
  double camera_height_m = 0;
  Eigen::Vector2d principal_point = Eigen::Vector2d::Zero();
  double rms_fit_px = 0;  // how far the camera is from a pinhole (distortion)
};

// INVALID_ARGUMENT when the camera sees too little of the ground (fewer than
// 12 grid points) or the fit is degenerate.
absl::StatusOr<PinholeParameters> ApproximatePinhole(const Camera& camera);

struct GroundComparison {
  int num_points = 0;        // gt foot points both cameras put on the ground
  int num_lost = 0;          // points the true camera places and the estimate cannot
  double aligned_median_m = 0;
  double aligned_p90_m = 0;
  double share_beyond_1m = 0;  // fraction of points farther than 1 m after alignment
  int num_pairs = 0;           // same-frame pairs of people
  double distance_median_abs_m = 0;  // |d_est - d_true| over same-frame pairs
  double distance_median_rel = 0;    // |d_est - d_true| / d_true, median
  // The alignment: truth ~= rotation * estimated + translation (ground X, Y).
  Eigen::Matrix2d rotation = Eigen::Matrix2d::Identity();
  Eigen::Vector2d translation = Eigen::Vector2d::Zero();
};

// Ground-truth rows (conf != 0, foot point inside the truth camera's image)
// through both cameras. INVALID_ARGUMENT when fewer than 3 points are placed
// by both.
absl::StatusOr<GroundComparison> CompareOnGround(const Camera& estimated, const Camera& truth,
                                                 const std::vector<MotRow>& ground_truth);

// The rigid motion (rotation r, translation t) minimising
// sum |r * from_i + t - to_i|^2 (Kabsch; no reflection, no scale).
void FitRigid2d(const std::vector<Eigen::Vector2d>& from, const std::vector<Eigen::Vector2d>& to,
                Eigen::Matrix2d* r, Eigen::Vector2d* t);

}  // namespace moana::core::eval

#endif  // MOANA_CORE_EVAL_CALIBRATION_METRICS_H_
