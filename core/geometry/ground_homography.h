// Ground-plane homographies: a robust fit of image foot points to world X, Y
// (RANSAC over normalised 4-point DLT, then least squares on the inliers) and
// its upgrade to a full pinhole camera (square pixels, zero skew, principal
// point at the image centre, focal length from the orthogonality and
// equal-norm constraints of K^-1 H, then refined by Levenberg-Marquardt on
// the image reprojection error). FitCameraFromGroundPoints (camera.h) is
// FitGroundCamera(...)->camera.
//
// Example:
//   MOANA_ASSIGN_OR_RETURN(GroundCameraFit fit,
//                          FitGroundCamera(feet_px, world_xy, 640, 480, {}));
//   MOANA_LOG(INFO) << "f=" << fit.focal_px << " median " << fit.median_residual_m << " m";
#ifndef MOANA_CORE_GEOMETRY_GROUND_HOMOGRAPHY_H_
#define MOANA_CORE_GEOMETRY_GROUND_HOMOGRAPHY_H_

#include <cstdint>
#include <memory>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/geometry/camera.h"

namespace moana::core {

struct GroundFitOptions {
  // A correspondence is an inlier when the homography maps its pixel within
  // this distance (metres) of its world point.
  double inlier_threshold_m = 0.3;
  int ransac_iterations = 1000;
  uint64_t seed = 1;  // same input and seed, same result
  absl::Status Validate() const;
};

struct GroundHomographyFit {
  Eigen::Matrix3d image_to_world;  // (X, Y, 1) ~ H (u, v, 1), scaled so H(2,2) = 1 when possible
  std::vector<bool> inliers;       // per correspondence
  int num_inliers = 0;
  double median_residual_m = 0;    // over the inliers, world metres
};

// The homography that maps the 4+ `src` points to `dst` (normalised DLT,
// algebraic least squares). INVALID_ARGUMENT for fewer than 4 points or a
// degenerate (collinear) configuration.
absl::StatusOr<Eigen::Matrix3d> HomographyDlt(const std::vector<Eigen::Vector2d>& src,
                                              const std::vector<Eigen::Vector2d>& dst);

// RANSAC + least squares. INVALID_ARGUMENT when fewer than 8 points, sizes
// differ, or fewer than 8 inliers survive.
absl::StatusOr<GroundHomographyFit> FitGroundHomography(
    const std::vector<Eigen::Vector2d>& image_px, const std::vector<Eigen::Vector2d>& world_xy_m,
    const GroundFitOptions& options);

struct GroundCameraFit {
  GroundHomographyFit homography;
  Eigen::Matrix<double, 3, 4> projection;  // world metres -> pixels
  double focal_px = 0;
  // Median image distance between the projected world points and the foot
  // pixels of the inliers, after refining f, R and t (Levenberg-Marquardt on
  // that error, starting from the closed-form upgrade).
  double median_reprojection_px = 0;
  double camera_height_m = 0;  // Center().z()
  // True when the world X, Y, Z-up frame is left-handed (the projection then
  // has det(M) < 0; the camera is still above the ground, Z up).
  bool left_handed_world = false;
  std::unique_ptr<Camera> camera;
};

// Upgrades a world -> image ground homography (H (X, Y, 1) ~ (u, v, 1)) to
// a projection matrix with principal point (cx, cy). INVALID_ARGUMENT when no
// positive focal length fits (e.g. a fronto-parallel or affine view).
absl::StatusOr<Eigen::Matrix<double, 3, 4>> ProjectionFromGroundHomography(
    const Eigen::Matrix3d& world_to_image, double cx, double cy,
    const std::vector<Eigen::Vector2d>& world_xy_in_front, double* focal_px = nullptr,
    bool* left_handed_world = nullptr);

absl::StatusOr<GroundCameraFit> FitGroundCamera(const std::vector<Eigen::Vector2d>& image_foot_px,
                                                const std::vector<Eigen::Vector2d>& world_xy_m,
                                                int image_width, int image_height,
                                                const GroundFitOptions& options);

}  // namespace moana::core

#endif  // MOANA_CORE_GEOMETRY_GROUND_HOMOGRAPHY_H_
