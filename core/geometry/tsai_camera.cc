#include "core/geometry/tsai_camera.h"

#include <cctype>
#include <cmath>
#include <utility>

#include "Eigen/Dense"
#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "core/geometry/camera_internal.h"

namespace moana::core {
namespace {

using geometry_internal::FormatNumber;
using geometry_internal::ParseNumber;

// The text of the start tag `<name ...>` (attributes only); nullopt if absent.
std::optional<std::string> FindElement(const std::string& xml, const std::string& name) {
  size_t pos = 0;
  while ((pos = xml.find("<" + name, pos)) != std::string::npos) {
    const size_t after = pos + 1 + name.size();
    if (after < xml.size() &&
        (std::isspace(static_cast<unsigned char>(xml[after])) || xml[after] == '/' ||
         xml[after] == '>')) {
      const size_t end = xml.find('>', after);
      if (end == std::string::npos) return std::nullopt;
      return xml.substr(after, end - after);
    }
    pos = after;
  }
  return std::nullopt;
}

absl::StatusOr<double> Attribute(const std::string& element_text, const std::string& element,
                                 const std::string& attribute, const std::string& source) {
  size_t pos = 0;
  while ((pos = element_text.find(attribute, pos)) != std::string::npos) {
    const bool starts = pos == 0 || std::isspace(static_cast<unsigned char>(element_text[pos - 1]));
    size_t q = pos + attribute.size();
    while (q < element_text.size() && std::isspace(static_cast<unsigned char>(element_text[q]))) ++q;
    if (starts && q < element_text.size() && element_text[q] == '=') {
      ++q;
      while (q < element_text.size() && std::isspace(static_cast<unsigned char>(element_text[q])))
        ++q;
      if (q >= element_text.size() || (element_text[q] != '"' && element_text[q] != '\'')) break;
      const char quote = element_text[q];
      const size_t close = element_text.find(quote, q + 1);
      if (close == std::string::npos) break;
      const std::string value = element_text.substr(q + 1, close - q - 1);
      const auto v = ParseNumber(value);
      if (!v) {
        return absl::InvalidArgumentError(absl::StrCat(source, ": <", element, "> attribute ",
                                                       attribute, "=\"", value,
                                                       "\" is not a finite number"));
      }
      return *v;
    }
    pos += attribute.size();
  }
  return absl::InvalidArgumentError(
      absl::StrCat(source, ": <", element, "> lacks the attribute ", attribute));
}

class TsaiCamera : public Camera {
 public:
  TsaiCamera(const TsaiParameters& p, const Eigen::Matrix<double, 3, 4>& mot_to_tsai,
             std::string description)
      : p_(p), mot_to_tsai_(mot_to_tsai), description_(std::move(description)) {
    rotation_ = TsaiRotation(p.rx, p.ry, p.rz);
    translation_ = Eigen::Vector3d(p.tx, p.ty, p.tz);
    linear_inverse_ = mot_to_tsai_.leftCols<3>().inverse();
    const Eigen::Vector3d centre_tsai = -rotation_.transpose() * translation_;
    centre_m_ = TsaiToMot(centre_tsai);
  }

  std::optional<Eigen::Vector2d> Project(const Eigen::Vector3d& world_m) const override {
    const Eigen::Vector3d world_mm = mot_to_tsai_.leftCols<3>() * world_m + mot_to_tsai_.col(3);
    const Eigen::Vector3d c = rotation_ * world_mm + translation_;
    if (!(c.z() > 0)) return std::nullopt;
    const double xu = p_.focal * c.x() / c.z();
    const double yu = p_.focal * c.y() / c.z();
    // Undistorted -> distorted: solve ru = rd (1 + kappa1 rd^2) for rd.
    const double ru = std::hypot(xu, yu);
    double scale = 1.0;  // rd / ru
    if (ru > 0 && p_.kappa1 != 0) {
      double rd = ru;
      for (int i = 0; i < 50; ++i) {
        const double f = rd * (1 + p_.kappa1 * rd * rd) - ru;
        const double df = 1 + 3 * p_.kappa1 * rd * rd;
        if (!(df > 0)) return std::nullopt;  // beyond the model's valid radius
        const double step = f / df;
        rd -= step;
        if (std::abs(step) < 1e-14 * (1 + ru)) break;
      }
      if (!(rd > 0)) return std::nullopt;
      scale = rd / ru;
    }
    const double xd = xu * scale;
    const double yd = yu * scale;
    return Eigen::Vector2d(p_.sx * xd / p_.dpx + p_.cx, yd / p_.dpy + p_.cy);
  }

  std::optional<Eigen::Vector3d> BackProjectToPlane(const Eigen::Vector2d& pixel,
                                                    double plane_z_m) const override {
    const double xd = (pixel.x() - p_.cx) * p_.dpx / p_.sx;
    const double yd = (pixel.y() - p_.cy) * p_.dpy;
    const double k = 1 + p_.kappa1 * (xd * xd + yd * yd);
    const Eigen::Vector3d ray_cam(xd * k, yd * k, p_.focal);
    const Eigen::Vector3d ray_tsai = rotation_.transpose() * ray_cam;
    const Eigen::Vector3d ray_m = linear_inverse_ * ray_tsai;
    return geometry_internal::IntersectRayWithPlaneZ(centre_m_, ray_m, plane_z_m);
  }

  Eigen::Vector3d Center() const override { return centre_m_; }
  int image_width() const override { return p_.width; }
  int image_height() const override { return p_.height; }
  std::string Describe() const override { return description_; }

  std::string Serialize() const override {
    using geometry_internal::MoanaSection;
    std::string out = geometry_internal::MoanaHeader(p_.width, p_.height, "tsai");
    out += MoanaSection("geometry", {p_.ncx, p_.nfx, p_.dx, p_.dy, p_.dpx, p_.dpy});
    out += MoanaSection("intrinsic", {p_.focal, p_.kappa1, p_.cx, p_.cy, p_.sx});
    out += MoanaSection("extrinsic", {p_.tx, p_.ty, p_.tz, p_.rx, p_.ry, p_.rz});
    std::vector<double> m;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) m.push_back(mot_to_tsai_(r, c));
    out += MoanaSection("world_to_model", m, 3);
    return out;
  }

 private:
  Eigen::Vector3d TsaiToMot(const Eigen::Vector3d& tsai) const {
    return linear_inverse_ * (tsai - mot_to_tsai_.col(3));
  }

  TsaiParameters p_;
  Eigen::Matrix<double, 3, 4> mot_to_tsai_;
  std::string description_;
  Eigen::Matrix3d rotation_;
  Eigen::Vector3d translation_;
  Eigen::Matrix3d linear_inverse_;
  Eigen::Vector3d centre_m_;
};

}  // namespace

Eigen::Matrix3d TsaiRotation(double rx, double ry, double rz) {
  const double sa = std::sin(rx), ca = std::cos(rx);
  const double sb = std::sin(ry), cb = std::cos(ry);
  const double sg = std::sin(rz), cg = std::cos(rz);
  Eigen::Matrix3d r;
  r << cb * cg, cg * sa * sb - ca * sg, sa * sg + ca * cg * sb,  //
      cb * sg, sa * sb * sg + ca * cg, ca * sb * sg - cg * sa,   //
      -sb, cb * sa, ca * cb;
  return r;
}

absl::StatusOr<TsaiParameters> ParsePetsTsaiXml(const std::string& xml,
                                                const std::string& source_name) {
  if (!FindElement(xml, "Camera")) {
    return absl::InvalidArgumentError(absl::StrCat(source_name, ": no <Camera> element"));
  }
  TsaiParameters p;
  struct Field {
    const char* element;
    const char* attribute;
    double* target;
  };
  double width = 0, height = 0;
  const Field fields[] = {
      {"Geometry", "width", &width},     {"Geometry", "height", &height},
      {"Geometry", "ncx", &p.ncx},       {"Geometry", "nfx", &p.nfx},
      {"Geometry", "dx", &p.dx},         {"Geometry", "dy", &p.dy},
      {"Geometry", "dpx", &p.dpx},       {"Geometry", "dpy", &p.dpy},
      {"Intrinsic", "focal", &p.focal},  {"Intrinsic", "kappa1", &p.kappa1},
      {"Intrinsic", "cx", &p.cx},        {"Intrinsic", "cy", &p.cy},
      {"Intrinsic", "sx", &p.sx},        {"Extrinsic", "tx", &p.tx},
      {"Extrinsic", "ty", &p.ty},        {"Extrinsic", "tz", &p.tz},
      {"Extrinsic", "rx", &p.rx},        {"Extrinsic", "ry", &p.ry},
      {"Extrinsic", "rz", &p.rz},
  };
  for (const Field& f : fields) {
    const auto element = FindElement(xml, f.element);
    if (!element) {
      return absl::InvalidArgumentError(
          absl::StrCat(source_name, ": no <", f.element, "> element in <Camera>"));
    }
    MOANA_ASSIGN_OR_RETURN(*f.target, Attribute(*element, f.element, f.attribute, source_name));
  }
  if (width < 0 || height < 0 || width != std::floor(width) || height != std::floor(height) ||
      width > geometry_internal::kMaxImageSide || height > geometry_internal::kMaxImageSide) {
    return absl::InvalidArgumentError(
        absl::StrCat(source_name, ": <Geometry> width/height must be integers in [0, ",
                     geometry_internal::kMaxImageSide, "]"));
  }
  p.width = static_cast<int>(width);
  p.height = static_cast<int>(height);
  return p;
}

Eigen::Matrix<double, 3, 4> PetsMotToTsaiMm() {
  Eigen::Matrix<double, 3, 4> m = Eigen::Matrix<double, 3, 4>::Zero();
  m(0, 0) = m(1, 1) = m(2, 2) = 1000.0;
  return m;
}

absl::StatusOr<std::unique_ptr<Camera>> MakeTsaiCamera(
    const TsaiParameters& params, const Eigen::Matrix<double, 3, 4>& mot_to_tsai_mm,
    const std::string& description) {
  if (!(params.focal > 0) || !(params.dpx > 0) || !(params.dpy > 0) || !(params.sx > 0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        description, ": Tsai camera needs focal, dpx, dpy and sx > 0 (focal=",
        FormatNumber(params.focal), " dpx=", FormatNumber(params.dpx), " dpy=",
        FormatNumber(params.dpy), " sx=", FormatNumber(params.sx), ")"));
  }
  const double det = mot_to_tsai_mm.leftCols<3>().determinant();
  if (!std::isfinite(det) || std::abs(det) < 1e-12) {
    return absl::InvalidArgumentError(
        absl::StrCat(description, ": world_to_model map is singular"));
  }
  return std::unique_ptr<Camera>(new TsaiCamera(params, mot_to_tsai_mm, description));
}

}  // namespace moana::core
