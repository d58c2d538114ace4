// A pinhole camera with Brown-Conrady lens distortion (radial k1, k2 and
// tangential p1, p2, OpenCV's convention in normalised coordinates), and the
// Oxford TownCentre `.ci` calibration file that describes one:
//
//   FocalLengthX: 2696.35888671875
//   FocalLengthY: 2696.35888671875
//   PrincipalPointX: 959.5
//   PrincipalPointY: 539.5
//   Skew: 0
//   TranslationX: -0.0598 ... TranslationZ: 12.39
//   RotationX: 0.697 RotationY: -0.430 RotationZ: 0.288 RotationW: 0.495
//   DistortionK1: -0.60 DistortionK2: 4.70 DistortionP1: -0.0005 DistortionP2: -0.0078
//
// one "Key value" pair per line (":" or "=" between them is accepted). The
// rotation is a unit quaternion (x, y, z, w) taking world to camera
// coordinates: camera = R(q) * world + T, world in metres, Z up.
//
// Example:
//   MOANA_ASSIGN_OR_RETURN(BrownCameraParameters p, ParseTownCentreCi(text, path));
//   MOANA_ASSIGN_OR_RETURN(auto camera, MakeBrownCamera(p, 1920, 1080, "towncentre " + path));
#ifndef MOANA_CORE_GEOMETRY_TOWNCENTRE_CAMERA_H_
#define MOANA_CORE_GEOMETRY_TOWNCENTRE_CAMERA_H_

#include <memory>
#include <string>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/geometry/camera.h"

namespace moana::core {

struct BrownCameraParameters {
  double fx = 0, fy = 0;  // focal lengths, pixels
  double cx = 0, cy = 0;  // principal point, pixels
  double skew = 0;        // K(0, 1)
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();  // world -> camera
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();   // camera = R world + t, metres
  double k1 = 0, k2 = 0, p1 = 0, p2 = 0;
};

// Parses a TownCentre `.ci` file. All 16 keys are required; INVALID_ARGUMENT
// naming `source_name`, the line and the key for a missing key, a
// non-numeric value, or a zero quaternion.
absl::StatusOr<BrownCameraParameters> ParseTownCentreCi(const std::string& text,
                                                        const std::string& source_name);

// INVALID_ARGUMENT for non-positive focal lengths or a non-rotation matrix.
absl::StatusOr<std::unique_ptr<Camera>> MakeBrownCamera(const BrownCameraParameters& params,
                                                        int image_width, int image_height,
                                                        const std::string& description);

}  // namespace moana::core

#endif  // MOANA_CORE_GEOMETRY_TOWNCENTRE_CAMERA_H_
