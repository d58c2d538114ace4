// Self-calibration of a static camera from person boxes (the MOANA paper's
// refs [28], [29]): each person is a vertical pole from the foot point
// (bottom centre) to the head point (top centre) of roughly the same height.
//
// Method:
//   1. Horizon: for pairs of people, the line through their head points and
//      the line through their foot points meet on the horizon (equal
//      heights); the horizon line is a robust (Theil-Sen / median) fit to
//      those intersections, computed in homogeneous coordinates so that
//      near-parallel pairs are discarded instead of overflowing.
//   2. Vertical vanishing point: axis-aligned boxes make every pole line an
//      image column, so the vertical vanishing point is the point at infinity
//      of the columns (0, 1, 0); it fixes no focal length, which is why step
//      3 searches it.
//   3. Model: principal point at the image centre, square pixels, zero skew;
//      unknown focal length f, tilt (down from horizontal), roll and camera
//      height. For each f of a log-spaced grid, tilt follows from the horizon
//      row, roll from its slope, and the height from the median of the
//      heights measured with a unit camera height (heights scale linearly
//      with it). The best grid point is refined by Levenberg-Marquardt on the
//      head-row residuals (relative to box height) of the inliers, assuming
//      every person is `person_height_m` tall; outliers (false positives,
//      children, sitting people) are dropped by a MAD rule between rounds.
//
// World frame: arbitrary up to a rigid motion of the ground plane. Ours puts
// the camera at (0, 0, height) looking along +Y (X to the right, Z up), so
// distances and heights are meaningful but positions differ from any
// benchmark's world columns by a rotation and translation in the plane.
// Scale comes only from `person_height_m`: a wrong average height scales all
// distances by the same factor.
//
// Example:
//   std::vector<Box> boxes = ...;  // confident detections of many frames
//   MOANA_ASSIGN_OR_RETURN(std::unique_ptr<Camera> camera,
//                          SelfCalibrate(boxes, 768, 576, SelfCalibrationOptions{}));
#ifndef MOANA_CORE_GEOMETRY_SELF_CALIBRATION_H_
#define MOANA_CORE_GEOMETRY_SELF_CALIBRATION_H_

#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/geometry/camera.h"

namespace moana::core {

// One person seen as a vertical pole in one frame (pole_collector.h).
struct PoleSample {
  Eigen::Vector2d head = Eigen::Vector2d::Zero();  // image pixels: top end of the axis
  Eigen::Vector2d foot = Eigen::Vector2d::Zero();  // bottom end (on the ground)
  double score = 0;          // the detection's score, any scale
  int64_t frame_index = 0;
  int64_t track_id = 0;      // 0 when unknown
  // Head, foot and direction from a foreground blob's principal axis (the
  // lean is measured); false: the box's centre line (axis-aligned, no lean).
  bool from_foreground = false;
  Box box;                   // the detection box
  double height_px() const { return (head - foot).norm(); }
};

struct SelfCalibrationOptions {
  // Assumed average person height; sets the metric scale.
  double person_height_m = 1.7;
  // Fewer boxes than this is FAILED_PRECONDITION.
  int min_boxes = 20;
  // Focal length search range as a horizontal field of view.
  double min_fov_deg = 15;
  double max_fov_deg = 120;
  int focal_grid_steps = 48;
  // Known focal length in pixels (0: estimate it).
  double focal_px = 0;
  // Axis-aligned boxes constrain f only weakly (through the perspective
  // curvature of head rows against foot rows), and lens distortion or
  // detector bias can drag it towards the affine limit; a log-normal prior
  // centred on this horizontal field of view keeps it sane. Its weight: at
  // one sigma (in log f) it costs as much as the whole data term. 0 sigma
  // disables the prior.
  double focal_prior_fov_deg = 45;
  double focal_prior_sigma_log = 0.5;
  bool estimate_roll = true;
  // Pairs of boxes examined for the horizon (random sample when more).
  int max_pairs = 20000;
  // Inliers: |residual - median| < mad_factor * 1.4826 * MAD, but never
  // tighter than min_inlier_residual (relative head-row error).
  double mad_factor = 3.0;
  double min_inlier_residual = 0.02;
  uint64_t seed = 1;
  // A box's top lies this far (metres, on the ground, away from the camera)
  // beyond its bottom: the bottom is the near edge of the feet (about 0.1 m
  // before the body's centre for a walking person), the top the top of the
  // head's outline (about 0.05 m behind it, for a camera looking down), so
  // about half of a body's 0.3 m depth. Treating the box as a thin pole (0)
  // biases the head rows. BENCHMARKS.md section 9.1 measured 0, 0.15 and 0.3.
  double person_depth_m = 0.15;
  // Foreground poles with a measured lean needed for the vertical vanishing
  // point (below that, the focal length comes from the prior).
  int min_lean_poles = 30;
  // A lean line is an inlier of the vanishing point within this angle. The
  // lean of a real blob is noisy (about 3 deg per pole on PETS09-S2L1): a
  // tolerance under that noise lets the consensus prefer nearly parallel
  // lines, i.e. a vanishing point too far away (a focal length too long).
  double vp_inlier_deg = 4;
  // A vanishing point farther from the image centre than this many image
  // heights means lean lines parallel within their noise (a level camera):
  // the focal length is not observable from them.
  double max_vp_distance = 40;
  // Bootstrap resamples for the standard deviations (0: none).
  int bootstrap_runs = 24;
  // Refusals: the middle 80 % of the foot rows must span this share of the
  // image height (else: one depth only); the camera must be higher than
  // this many person heights; the tilt at most max_tilt_deg; an estimated
  // height or focal length whose standard deviation exceeds this share of
  // itself is undetermined.
  double min_depth_spread = 0.08;
  double min_height_over_person = 1.3;
  double max_tilt_deg = 75;
  double max_relative_sd = 0.2;
  absl::Status Validate() const;
};

// The vertical vanishing point, where the image lines of vertical poles
// meet: RANSAC over pairs of lean lines (inliers within inlier_deg of
// pointing at it), then a least-squares fit minimising the angles of the
// inliers. Homogeneous (z = 0: at infinity, the lines are parallel), with
// z >= 0.
struct VanishingPoint {
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
  int num_inliers = 0;
  double median_angle_rad = 0;  // of the inliers, to the fitted point
};
// FAILED_PRECONDITION with fewer than 8 poles of positive height, or when no
// pair of lines gives a point that at least 20 % of them point at.
absl::StatusOr<VanishingPoint> VerticalVanishingPoint(const std::vector<PoleSample>& poles,
                                                      uint64_t seed, double inlier_deg = 2.5);

// Focal length, tilt and roll in closed form from the vertical vanishing
// point `vp` (pixels), the horizon line (a, b, c: a u + b v + c = 0) and
// the principal point, for square pixels and zero skew: the principal point
// lies between them (on the vanishing point's side of the horizon), at f tan(tilt) from the horizon and f / tan(tilt) from
// the vanishing point, so f^2 is the product of the two distances.
// INVALID_ARGUMENT when the principal point is not between them.
struct VanishingPointCamera {
  double focal_px = 0;
  double tilt_rad = 0;
  double roll_rad = 0;
};
absl::StatusOr<VanishingPointCamera> CameraFromVanishingPoint(const Eigen::Vector2d& vp,
                                                              const Eigen::Vector3d& horizon,
                                                              const Eigen::Vector2d& principal_point);

struct SelfCalibrationResult {
  double focal_px = 0;
  // True when the focal length is decided by the field-of-view prior (no
  // usable lean: boxes only); the other parameters are then conditional on it.
  bool focal_from_prior = true;
  // One standard deviation of each parameter (bootstrap over the poles); NaN
  // when not computed.
  double focal_sd_px = std::numeric_limits<double>::quiet_NaN();
  double tilt_sd_rad = std::numeric_limits<double>::quiet_NaN();
  double roll_sd_rad = std::numeric_limits<double>::quiet_NaN();
  double camera_height_sd_m = std::numeric_limits<double>::quiet_NaN();
  int num_lean_poles = 0;  // foreground poles used for the vertical vanishing point
  double tilt_rad = 0;  // optical axis below the horizontal
  double roll_rad = 0;
  double camera_height_m = 0;
  double horizon_row_px = 0;  // horizon row at the image centre column
  int num_boxes = 0;          // usable boxes (positive size, inside a sane range)
  int num_inliers = 0;
  double median_abs_residual = 0;  // relative head-row error of the inliers
  Eigen::Matrix<double, 3, 4> projection;
  std::unique_ptr<Camera> camera;
};

// The projection of the self-calibration model (camera at (0, 0, height)
// looking along +Y, tilted down by `tilt_rad`, rolled by `roll_rad`).
Eigen::Matrix<double, 3, 4> SelfCalibrationProjection(double focal_px, double tilt_rad,
                                                      double roll_rad, double camera_height_m,
                                                      double cx, double cy);

// Calibrates from person boxes (the caller keeps confident detections only;
// many frames help). FAILED_PRECONDITION with too few boxes or when no
// horizon can be found (all people at the same depth); INVALID_ARGUMENT for
// bad options or image size.
absl::StatusOr<SelfCalibrationResult> SelfCalibrateDetailed(const std::vector<Box>& person_boxes,
                                                            int image_width, int image_height,
                                                            const SelfCalibrationOptions& options);

// The same from pole samples (pole_collector.h): the boxes of the confident
// half of the samples by score give the head rows (and a first horizon);
// every foreground axis (a measured lean) counts towards the vertical
// vanishing point, which fixes the roll; the tilt is tied to it
// (tan(tilt) = f / its distance from the principal point) and f and the
// camera height are fitted to the head rows.
absl::StatusOr<SelfCalibrationResult> SelfCalibrateFromPoles(const std::vector<PoleSample>& poles,
                                                             int image_width, int image_height,
                                                             const SelfCalibrationOptions& options);

// SelfCalibrateDetailed(...)->camera.
absl::StatusOr<std::unique_ptr<Camera>> SelfCalibrate(const std::vector<Box>& person_boxes,
                                                      int image_width, int image_height,
                                                      const SelfCalibrationOptions& options);

}  // namespace moana::core

#endif  // MOANA_CORE_GEOMETRY_SELF_CALIBRATION_H_
