// Test cameras that are wrong on purpose, and the boxes a camera sees.
#ifndef MOANA_TESTS_TESTING_CAMERAS_H_
#define MOANA_TESTS_TESTING_CAMERAS_H_

#include <memory>
#include <sstream>
#include <string>

#include "absl/status/statusor.h"
#include "core/geometry/camera.h"

namespace moana::testing {

// `camera` (a projection camera, as moana synth writes them) with its world
// units `scale` times larger: every person measures 1/scale as tall.
// INVALID_ARGUMENT for a camera of another model.
inline absl::StatusOr<std::unique_ptr<core::Camera>> ScaledWorldCamera(const core::Camera& camera,
                                                                       double scale) {
  const std::string text = camera.Serialize();
  const auto at = text.find("projection\n");
  if (at == std::string::npos) return absl::InvalidArgumentError("not a projection camera");
  std::istringstream rows(text.substr(at + 11));
  Eigen::Matrix<double, 3, 4> p;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) {
      if (!(rows >> p(r, c))) return absl::InvalidArgumentError("short projection matrix");
    }
  }
  p.leftCols<3>() *= scale;
  return core::MakeProjectionCamera(p, camera.image_width(), camera.image_height());
}

// The box of a 1.7 m x 0.5 m person standing at ground point (x, y) as
// `camera` sees it (the camera must see the point).
inline core::Box PersonBox(const core::Camera& camera, double x, double y) {
  const Eigen::Vector2d foot = *camera.Project({x, y, 0});
  const Eigen::Vector2d head = *camera.Project({x, y, 1.7});
  const Eigen::Vector2d side = *camera.Project({x + 0.25, y, 0});
  const double h = foot.y() - head.y();
  const double w = 2 * (side.x() - foot.x());
  return {foot.x() - w / 2, foot.y() - h, w, h};
}

}  // namespace moana::testing

#endif  // MOANA_TESTS_TESTING_CAMERAS_H_
