// Camera models: how a static camera maps the world (metres; the ground is
// the plane Z = 0, Z points up) to image pixels and back. The tracker uses
// them to put each detection's foot point on the ground plane and to measure
// a person's 3D height, width and depth.
//
// Sources of a camera:
//   - a file (LoadCamera): the PETS 2009 Tsai XML (View_001.xml, units mm,
//     radial distortion kappa1), the Oxford TownCentre `.ci` format, or our
//     own text format "moana-camera v1" (a 3x4 projection matrix; see
//     camera_format.md beside this file);
//   - a ground homography fitted robustly to the world columns of a det.txt
//     (FitCameraFromGroundPoints), which is how TUD-Stadtmitte's calibration
//     reaches us, upgraded to a full projection by assuming square pixels and
//     the principal point at the image centre;
//   - self-calibration from head/foot points of people (self_calibration.h).
//
// World coordinates are those of the MOTChallenge world columns (metres), so
// the tracker's ground-plane output can be scored against gt.txt directly.
//
// The models and fits behind these functions have their own headers:
// tsai_camera.h (PETS 2009 XML), towncentre_camera.h (.ci, Brown
// distortion), ground_homography.h (FitGroundCamera with fit statistics),
// self_calibration.h. The file format is documented in camera_format.md.
//
// Thread-safety: all methods are const and thread-compatible.
#ifndef MOANA_CORE_GEOMETRY_CAMERA_H_
#define MOANA_CORE_GEOMETRY_CAMERA_H_

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"

namespace moana::core {

class Camera {
 public:
  virtual ~Camera() = default;

  // World point (metres) to image pixel; nullopt when the point is behind the
  // camera.
  virtual std::optional<Eigen::Vector2d> Project(const Eigen::Vector3d& world_m) const = 0;

  // The point of the horizontal plane Z = plane_z_m seen at image pixel
  // `pixel`; nullopt when the ray does not meet the plane in front of the
  // camera (above the horizon).
  virtual std::optional<Eigen::Vector3d> BackProjectToPlane(const Eigen::Vector2d& pixel,
                                                            double plane_z_m = 0.0) const = 0;

  // Camera centre in world metres.
  virtual Eigen::Vector3d Center() const = 0;

  // Image size the camera was calibrated for (0 when unknown).
  virtual int image_width() const = 0;
  virtual int image_height() const = 0;

  // A short human-readable description ("tsai View_001.xml", ...).
  virtual std::string Describe() const = 0;

  // Serialises to the "moana-camera v1" text format (a distortion-free model
  // is written exactly; the Tsai model is written with its own parameters).
  virtual std::string Serialize() const = 0;
};

// What the tracker needs of one detection box in 3D.
struct BoxGeometry {
  Eigen::Vector2d foot_m;  // foot point (bottom centre) on the ground plane
  double depth_m = 0;      // distance from the camera centre to the foot point
  double height_m = 0;     // person height from the head point (top centre)
  double width_m = 0;      // box width at the foot point's depth
};

// Measures a box: back-projects its foot point to Z = 0, finds the height
// whose vertical pole above the foot projects to the head point's row, and
// the width from the box width at that depth. INVALID_ARGUMENT when the foot
// point lies above the horizon or the box is degenerate.
absl::StatusOr<BoxGeometry> MeasureBox(const Camera& camera, const Box& box);

// Pixel noise of a detection box: standard deviations (pixels) of its foot
// point's column and row, its head (top) row and its width, independent.
struct BoxPixelNoise {
  double foot_x_px = 0;
  double foot_y_px = 0;
  double head_y_px = 0;
  double width_px = 0;
};

// Covariance (m^2) of MeasureBox's (foot X, foot Y, width, height) for the
// given pixel noise: the noise pushed through the camera. Why: a few pixels of
// foot-row jitter are centimetres across the line of sight but can be metres
// along it for a low camera, and the height measured from the head row moves
// with the foot (a foot placed too far makes the person too tall), so the
// errors are anisotropic and correlated. First order, by central differences
// with a step of one standard deviation (the mapping is strongly nonlinear
// near the horizon; this is the spread of the +-1 sigma boxes, not a tangent
// at a point); one-sided where one side's box cannot be measured.
// INVALID_ARGUMENT when MeasureBox fails for the box itself, or for both
// sides of a perturbation; negative or non-finite noise.
absl::StatusOr<Eigen::Matrix4d> MeasureBoxCovariance(const Camera& camera, const Box& box,
                                                     const BoxPixelNoise& noise);
// The same for a box whose MeasureBox(camera, box) the caller already has.
absl::StatusOr<Eigen::Matrix4d> MeasureBoxCovariance(const Camera& camera, const Box& box,
                                                     const BoxPixelNoise& noise,
                                                     const BoxGeometry& measured);

// Loads a camera file, recognising its format from its content. Errors name
// the file (and the element or line): NOT_FOUND, INVALID_ARGUMENT for a
// malformed or unknown format or a singular/degenerate camera.
absl::StatusOr<std::unique_ptr<Camera>> LoadCamera(const std::string& path);

// Parses the "moana-camera v1" text (as written by Serialize()).
absl::StatusOr<std::unique_ptr<Camera>> ParseCamera(const std::string& text,
                                                    const std::string& source_name);

// A pinhole camera from a 3x4 projection matrix (world metres -> pixels).
// The scale and sign of P are free: the sign is fixed so that the camera
// looks down (P(2,2) < 0, a point below the camera centre is in front);
// cameras whose optical axis points above the horizontal are not supported.
// INVALID_ARGUMENT for a non-finite or singular (rank < 3 left block) P.
absl::StatusOr<std::unique_ptr<Camera>> MakeProjectionCamera(
    const Eigen::Matrix<double, 3, 4>& projection, int image_width, int image_height);

// Fits a ground homography (image foot point -> world X, Y) to
// correspondences with RANSAC + least squares, then upgrades it to a full
// projection matrix (square pixels, zero skew, principal point at the image
// centre; the focal length from the homography's orthogonality constraints).
// INVALID_ARGUMENT when fewer than 8 points or the fit is degenerate.
absl::StatusOr<std::unique_ptr<Camera>> FitCameraFromGroundPoints(
    const std::vector<Eigen::Vector2d>& image_foot_px,
    const std::vector<Eigen::Vector2d>& world_xy_m, int image_width, int image_height);

}  // namespace moana::core

#endif  // MOANA_CORE_GEOMETRY_CAMERA_H_
