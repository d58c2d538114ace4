// The Tsai (1987) camera model as used by the PETS 2009 calibration files
// (View_00N.xml): world (mm) -> camera by a rotation R(rx, ry, rz) and a
// translation T, perspective with the effective focal length f (mm), radial
// lens distortion with one coefficient kappa1 (1/mm^2), and the sensor to
// frame-buffer mapping (sx, dpx, dpy, cx, cy).
//
// The tracker works in the MOTChallenge world frame (metres); a Tsai camera
// carries the affine map from that frame to the calibration's own world frame
// (`mot_to_tsai_mm`). For PETS09-S2L1 the two frames differ only by the unit:
// see kPetsMotToTsaiMm below.
//
// Example:
//   MOANA_ASSIGN_OR_RETURN(TsaiParameters p, ParsePetsTsaiXml(xml, "View_001.xml"));
//   MOANA_ASSIGN_OR_RETURN(std::unique_ptr<Camera> cam,
//                          MakeTsaiCamera(p, PetsMotToTsaiMm(), "tsai View_001.xml"));
#ifndef MOANA_CORE_GEOMETRY_TSAI_CAMERA_H_
#define MOANA_CORE_GEOMETRY_TSAI_CAMERA_H_

#include <memory>
#include <string>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "core/geometry/camera.h"

namespace moana::core {

// The parameters of View_00N.xml, with its names and units.
struct TsaiParameters {
  // <Geometry>
  int width = 0;     // image width, pixels
  int height = 0;    // image height, pixels
  double ncx = 0;    // sensor elements in x
  double nfx = 0;    // pixels in a frame-buffer line
  double dx = 0;     // sensor element size in x, mm
  double dy = 0;     // sensor element size in y, mm
  double dpx = 0;    // effective pixel size in x, mm (dx * ncx / nfx)
  double dpy = 0;    // effective pixel size in y, mm
  // <Intrinsic>
  double focal = 0;   // effective focal length, mm
  double kappa1 = 0;  // radial distortion, 1/mm^2
  double cx = 0;      // principal point, pixels
  double cy = 0;
  double sx = 1;      // horizontal scale uncertainty factor
  // <Extrinsic>: camera = R * world_mm + T, R = Rz(rz) * Ry(ry) * Rx(rx).
  double tx = 0, ty = 0, tz = 0;  // mm
  double rx = 0, ry = 0, rz = 0;  // radians
};

// World -> camera rotation of Tsai's convention, R = Rz(rz) Ry(ry) Rx(rx).
Eigen::Matrix3d TsaiRotation(double rx, double ry, double rz);

// Parses a PETS 2009 calibration XML (<Camera><Geometry .../><Intrinsic .../>
// <Extrinsic .../></Camera>). INVALID_ARGUMENT naming `source_name`, the
// element and the attribute when one is missing or not a finite number.
absl::StatusOr<TsaiParameters> ParsePetsTsaiXml(const std::string& xml,
                                                const std::string& source_name);

// MOTChallenge world metres -> PETS 2009 world millimetres, as found from
// PETS09-S2L1 gt.txt (world columns against the foot pixels): a pure unit
// change, X_mm = 1000 X_m, Y_mm = 1000 Y_m, Z_mm = 1000 Z_m.
Eigen::Matrix<double, 3, 4> PetsMotToTsaiMm();

// A Tsai camera taking and returning world points in the frame that
// `mot_to_tsai_mm` maps (affine, invertible) to the calibration's frame.
// INVALID_ARGUMENT for non-positive focal/pixel sizes or a singular map.
absl::StatusOr<std::unique_ptr<Camera>> MakeTsaiCamera(
    const TsaiParameters& params, const Eigen::Matrix<double, 3, 4>& mot_to_tsai_mm,
    const std::string& description);

}  // namespace moana::core

#endif  // MOANA_CORE_GEOMETRY_TSAI_CAMERA_H_
