#include "core/geometry/towncentre_camera.h"

#include <cmath>
#include <map>
#include <sstream>
#include <utility>

#include "Eigen/Dense"
#include "Eigen/Geometry"
#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "core/geometry/camera_internal.h"

namespace moana::core {
namespace {

using geometry_internal::FormatNumber;

class BrownCamera : public Camera {
 public:
  BrownCamera(const BrownCameraParameters& p, int w, int h, std::string description)
      : p_(p), width_(w), height_(h), description_(std::move(description)) {
    centre_ = -p_.rotation.transpose() * p_.translation;
  }

  std::optional<Eigen::Vector2d> Project(const Eigen::Vector3d& world_m) const override {
    const Eigen::Vector3d c = p_.rotation * world_m + p_.translation;
    if (!(c.z() > 0)) return std::nullopt;
    const Eigen::Vector2d d = Distort(Eigen::Vector2d(c.x() / c.z(), c.y() / c.z()));
    return Eigen::Vector2d(p_.fx * d.x() + p_.skew * d.y() + p_.cx, p_.fy * d.y() + p_.cy);
  }

  std::optional<Eigen::Vector3d> BackProjectToPlane(const Eigen::Vector2d& pixel,
                                                    double plane_z_m) const override {
    const double yd = (pixel.y() - p_.cy) / p_.fy;
    const double xd = (pixel.x() - p_.cx - p_.skew * yd) / p_.fx;
    const Eigen::Vector2d target(xd, yd);
    // Undistort by Gauss-Newton on Distort(u) = target (numeric Jacobian).
    Eigen::Vector2d u = target;
    for (int i = 0; i < 30; ++i) {
      const Eigen::Vector2d r = Distort(u) - target;
      if (r.norm() < 1e-14) break;
      Eigen::Matrix2d j;
      const double eps = 1e-7;
      for (int k = 0; k < 2; ++k) {
        Eigen::Vector2d up = u;
        up[k] += eps;
        j.col(k) = (Distort(up) - Distort(u)) / eps;
      }
      if (std::abs(j.determinant()) < 1e-12) return std::nullopt;
      u -= j.inverse() * r;
    }
    if ((Distort(u) - target).norm() > 1e-9) return std::nullopt;
    const Eigen::Vector3d ray = p_.rotation.transpose() * Eigen::Vector3d(u.x(), u.y(), 1.0);
    return geometry_internal::IntersectRayWithPlaneZ(centre_, ray, plane_z_m);
  }

  Eigen::Vector3d Center() const override { return centre_; }
  int image_width() const override { return width_; }
  int image_height() const override { return height_; }
  std::string Describe() const override { return description_; }

  std::string Serialize() const override {
    using geometry_internal::MoanaSection;
    std::string out = geometry_internal::MoanaHeader(width_, height_, "brown");
    out += MoanaSection("intrinsics", {p_.fx, p_.fy, p_.cx, p_.cy, p_.skew});
    std::vector<double> r;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) r.push_back(p_.rotation(i, j));
    out += MoanaSection("rotation", r, 3);
    out += MoanaSection("translation", {p_.translation.x(), p_.translation.y(), p_.translation.z()});
    out += MoanaSection("distortion", {p_.k1, p_.k2, p_.p1, p_.p2});
    return out;
  }

 private:
  Eigen::Vector2d Distort(const Eigen::Vector2d& n) const {
    const double x = n.x(), y = n.y();
    const double r2 = x * x + y * y;
    const double radial = 1 + p_.k1 * r2 + p_.k2 * r2 * r2;
    return Eigen::Vector2d(x * radial + 2 * p_.p1 * x * y + p_.p2 * (r2 + 2 * x * x),
                           y * radial + p_.p1 * (r2 + 2 * y * y) + 2 * p_.p2 * x * y);
  }

  BrownCameraParameters p_;
  int width_, height_;
  std::string description_;
  Eigen::Vector3d centre_;
};

}  // namespace

absl::StatusOr<BrownCameraParameters> ParseTownCentreCi(const std::string& text,
                                                        const std::string& source_name) {
  static const char* const kKeys[] = {
      "FocalLengthX", "FocalLengthY", "PrincipalPointX", "PrincipalPointY", "Skew",
      "TranslationX", "TranslationY", "TranslationZ",    "RotationX",       "RotationY",
      "RotationZ",    "RotationW",    "DistortionK1",    "DistortionK2",    "DistortionP1",
      "DistortionP2"};
  std::map<std::string, double> values;
  std::istringstream in(text);
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    for (char& c : line) {
      if (c == ':' || c == '=' || c == '\r' || c == '\t') c = ' ';
    }
    std::istringstream words(line);
    std::string key, value, extra;
    if (!(words >> key)) continue;
    if (key[0] == '#') continue;
    if (!(words >> value)) {
      return absl::InvalidArgumentError(
          absl::StrCat(source_name, ":", line_no, ": key ", key, " has no value"));
    }
    const auto v = geometry_internal::ParseNumber(value);
    if (!v) {
      return absl::InvalidArgumentError(absl::StrCat(source_name, ":", line_no, ": ", key, " value '",
                                                     value, "' is not a finite number"));
    }
    values[key] = *v;
  }
  for (const char* key : kKeys) {
    if (!values.count(key)) {
      return absl::InvalidArgumentError(absl::StrCat(source_name, ": missing key ", key));
    }
  }
  BrownCameraParameters p;
  p.fx = values["FocalLengthX"];
  p.fy = values["FocalLengthY"];
  p.cx = values["PrincipalPointX"];
  p.cy = values["PrincipalPointY"];
  p.skew = values["Skew"];
  p.translation = {values["TranslationX"], values["TranslationY"], values["TranslationZ"]};
  Eigen::Quaterniond q(values["RotationW"], values["RotationX"], values["RotationY"],
                       values["RotationZ"]);
  if (q.norm() < 1e-9) {
    return absl::InvalidArgumentError(
        absl::StrCat(source_name, ": RotationX/Y/Z/W is a zero quaternion"));
  }
  p.rotation = q.normalized().toRotationMatrix();
  p.k1 = values["DistortionK1"];
  p.k2 = values["DistortionK2"];
  p.p1 = values["DistortionP1"];
  p.p2 = values["DistortionP2"];
  return p;
}

absl::StatusOr<std::unique_ptr<Camera>> MakeBrownCamera(const BrownCameraParameters& params,
                                                        int image_width, int image_height,
                                                        const std::string& description) {
  if (!(params.fx > 0) || !(params.fy > 0)) {
    return absl::InvalidArgumentError(absl::StrCat(description, ": focal lengths must be > 0 (fx=",
                                                   FormatNumber(params.fx),
                                                   " fy=", FormatNumber(params.fy), ")"));
  }
  const Eigen::Matrix3d& r = params.rotation;
  if (!((r * r.transpose() - Eigen::Matrix3d::Identity()).norm() < 1e-6) ||
      !(std::abs(r.determinant() - 1) < 1e-6)) {
    return absl::InvalidArgumentError(absl::StrCat(description, ": rotation is not a rotation"));
  }
  return std::unique_ptr<Camera>(new BrownCamera(params, image_width, image_height, description));
}

}  // namespace moana::core
