#include "core/geometry/camera.h"

#include <array>
#include <cmath>
#include <sstream>
#include <utility>

#include "Eigen/Dense"
#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "core/common/file_io.h"
#include "core/common/status_macros.h"
#include "core/geometry/camera_internal.h"
#include "core/geometry/towncentre_camera.h"
#include "core/geometry/tsai_camera.h"

namespace moana::core {
namespace {

using geometry_internal::FormatNumber;
using Matrix34d = Eigen::Matrix<double, 3, 4>;

class ProjectionCamera : public Camera {
 public:
  ProjectionCamera(const Matrix34d& p, int w, int h) : p_(p), width_(w), height_(h) {
    const Eigen::Matrix3d m = p_.leftCols<3>();
    centre_ = -m.inverse() * p_.col(3);
  }

  std::optional<Eigen::Vector2d> Project(const Eigen::Vector3d& world_m) const override {
    const Eigen::Vector3d x = p_.leftCols<3>() * world_m + p_.col(3);
    if (!(x.z() > 0)) return std::nullopt;
    return Eigen::Vector2d(x.x() / x.z(), x.y() / x.z());
  }

  std::optional<Eigen::Vector3d> BackProjectToPlane(const Eigen::Vector2d& pixel,
                                                    double plane_z_m) const override {
    // Ray direction d with M d ~ (u, v, 1) and positive depth (third row > 0).
    const Eigen::Vector3d d = p_.leftCols<3>().inverse() * Eigen::Vector3d(pixel.x(), pixel.y(), 1);
    return geometry_internal::IntersectRayWithPlaneZ(centre_, d, plane_z_m);
  }

  Eigen::Vector3d Center() const override { return centre_; }
  int image_width() const override { return width_; }
  int image_height() const override { return height_; }
  std::string Describe() const override { return "projection matrix"; }

  std::string Serialize() const override {
    std::vector<double> v;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) v.push_back(p_(r, c));
    return geometry_internal::MoanaHeader(width_, height_, "projection") +
           geometry_internal::MoanaSection("", v, 3).substr(1);
  }

 private:
  Matrix34d p_;
  int width_, height_;
  Eigen::Vector3d centre_;
};

// common::ReadFile, with the camera-file wording of its "cannot open".
absl::StatusOr<std::string> ReadCameraFile(const std::string& path) {
  absl::StatusOr<std::string> text = common::ReadFile(path);
  if (absl::IsNotFound(text.status()))
    return absl::NotFoundError(absl::StrCat(path, ": cannot open camera file"));
  return text;
}

Matrix34d ToMatrix34(const std::vector<double>& v) {
  Matrix34d m;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) m(r, c) = v[r * 4 + c];
  return m;
}

// Adds the source name to a status message when it lacks it.
absl::Status Named(const absl::Status& s, const std::string& source) {
  if (s.ok() || std::string(s.message()).find(source) != std::string::npos) return s;
  return absl::Status(s.code(), absl::StrCat(source, ": ", s.message()));
}

}  // namespace

absl::StatusOr<std::unique_ptr<Camera>> MakeProjectionCamera(const Matrix34d& projection,
                                                             int image_width, int image_height) {
  if (!projection.allFinite()) {
    return absl::InvalidArgumentError("projection matrix has a non-finite entry");
  }
  const Eigen::Matrix3d m = projection.leftCols<3>();
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(m);
  const Eigen::Vector3d s = svd.singularValues();
  if (!(s(2) > 1e-12 * s(0))) {
    return absl::InvalidArgumentError(
        "projection matrix is singular: its left 3x3 block has rank < 3");
  }
  // Sign convention: the camera looks down (a point straight below the
  // camera centre is in front), i.e. P(2,2) < 0; a camera whose axis is
  // exactly horizontal falls back to det(M) > 0 (right-handed world).
  Matrix34d stored = projection;
  if (stored(2, 2) > 0 || (stored(2, 2) == 0 && m.determinant() < 0)) stored = -stored;
  if (image_width < 0 || image_height < 0) {
    return absl::InvalidArgumentError(absl::StrCat("image size ", image_width, "x", image_height,
                                                   " is negative"));
  }
  return std::unique_ptr<Camera>(new ProjectionCamera(stored, image_width, image_height));
}

absl::StatusOr<std::unique_ptr<Camera>> ParseCamera(const std::string& text,
                                                    const std::string& source_name) {
  using geometry_internal::SectionValues;
  MOANA_ASSIGN_OR_RETURN(geometry_internal::MoanaCameraText t,
                         geometry_internal::ParseMoanaCameraText(text, source_name));
  auto unknown_keys = [&](std::initializer_list<const char*> known) -> absl::Status {
    for (const auto& [key, section] : t.sections) {
      bool ok = false;
      for (const char* k : known) ok = ok || key == k;
      if (!ok) {
        return absl::InvalidArgumentError(absl::StrCat(source_name, ":", section.line,
                                                       ": unknown key ", geometry_internal::Quoted(key), " for a ",
                                                       t.model, " camera"));
      }
    }
    return absl::OkStatus();
  };
  if (t.model == "projection") {
    MOANA_RETURN_IF_ERROR(unknown_keys({"projection"}));
    MOANA_ASSIGN_OR_RETURN(auto v, SectionValues(t, "projection", 12, source_name));
    auto cam = MakeProjectionCamera(ToMatrix34(v), t.width, t.height);
    if (!cam.ok()) return Named(cam.status(), source_name);
    return cam;
  }
  if (t.model == "tsai") {
    MOANA_RETURN_IF_ERROR(unknown_keys({"geometry", "intrinsic", "extrinsic", "world_to_model"}));
    MOANA_ASSIGN_OR_RETURN(auto g, SectionValues(t, "geometry", 6, source_name));
    MOANA_ASSIGN_OR_RETURN(auto in, SectionValues(t, "intrinsic", 5, source_name));
    MOANA_ASSIGN_OR_RETURN(auto ex, SectionValues(t, "extrinsic", 6, source_name));
    MOANA_ASSIGN_OR_RETURN(auto w, SectionValues(t, "world_to_model", 12, source_name));
    TsaiParameters p;
    p.width = t.width;
    p.height = t.height;
    p.ncx = g[0], p.nfx = g[1], p.dx = g[2], p.dy = g[3], p.dpx = g[4], p.dpy = g[5];
    p.focal = in[0], p.kappa1 = in[1], p.cx = in[2], p.cy = in[3], p.sx = in[4];
    p.tx = ex[0], p.ty = ex[1], p.tz = ex[2], p.rx = ex[3], p.ry = ex[4], p.rz = ex[5];
    auto cam = MakeTsaiCamera(p, ToMatrix34(w), "tsai " + source_name);
    if (!cam.ok()) return Named(cam.status(), source_name);
    return cam;
  }
  if (t.model == "brown") {
    MOANA_RETURN_IF_ERROR(unknown_keys({"intrinsics", "rotation", "translation", "distortion"}));
    MOANA_ASSIGN_OR_RETURN(auto in, SectionValues(t, "intrinsics", 5, source_name));
    MOANA_ASSIGN_OR_RETURN(auto r, SectionValues(t, "rotation", 9, source_name));
    MOANA_ASSIGN_OR_RETURN(auto tr, SectionValues(t, "translation", 3, source_name));
    MOANA_ASSIGN_OR_RETURN(auto d, SectionValues(t, "distortion", 4, source_name));
    BrownCameraParameters p;
    p.fx = in[0], p.fy = in[1], p.cx = in[2], p.cy = in[3], p.skew = in[4];
    for (int i = 0; i < 9; ++i) p.rotation(i / 3, i % 3) = r[i];
    p.translation = {tr[0], tr[1], tr[2]};
    p.k1 = d[0], p.k2 = d[1], p.p1 = d[2], p.p2 = d[3];
    auto cam = MakeBrownCamera(p, t.width, t.height, "brown " + source_name);
    if (!cam.ok()) return Named(cam.status(), source_name);
    return cam;
  }
  return absl::InvalidArgumentError(absl::StrCat(source_name, ":", t.model_line,
                                                 ": unknown camera model ", geometry_internal::Quoted(t.model),
                                                 " (expected projection, tsai or brown)"));
}

absl::StatusOr<std::unique_ptr<Camera>> LoadCamera(const std::string& path) {
  MOANA_ASSIGN_OR_RETURN(std::string text, ReadCameraFile(path));
  const std::string base = path.substr(path.find_last_of('/') == std::string::npos
                                           ? 0
                                           : path.find_last_of('/') + 1);
  if (text.find("<Camera") != std::string::npos && text.find("Geometry") != std::string::npos) {
    MOANA_ASSIGN_OR_RETURN(TsaiParameters p, ParsePetsTsaiXml(text, path));
    // PETS 2009 files carry world millimetres; the MOT world is metres.
    return MakeTsaiCamera(p, PetsMotToTsaiMm(), "tsai " + base);
  }
  if (text.find("FocalLengthX") != std::string::npos &&
      text.find("RotationW") != std::string::npos) {
    MOANA_ASSIGN_OR_RETURN(BrownCameraParameters p, ParseTownCentreCi(text, path));
    // The .ci file carries no image size.
    return MakeBrownCamera(p, 0, 0, "towncentre " + base);
  }
  {
    std::istringstream in(text);
    std::string first;
    while (std::getline(in, first)) {
      const size_t b = first.find_first_not_of(" \t\r");
      if (b == std::string::npos || first[b] == '#') continue;
      if (first.compare(b, 12, "moana-camera") == 0) return ParseCamera(text, path);
      break;
    }
  }
  return absl::InvalidArgumentError(absl::StrCat(
      path, ": unknown camera format (expected a PETS 2009 <Camera> XML, a TownCentre .ci "
            "file, or 'moana-camera v1')"));
}

absl::StatusOr<BoxGeometry> MeasureBox(const Camera& camera, const Box& box) {
  if (!(box.width > 0) || !(box.height > 0) || !std::isfinite(box.left) ||
      !std::isfinite(box.top)) {
    return absl::InvalidArgumentError(absl::StrCat("degenerate box (w=", FormatNumber(box.width),
                                                   ", h=", FormatNumber(box.height), ")"));
  }
  const Eigen::Vector2d foot_px(box.foot_x(), box.foot_y());
  const auto foot = camera.BackProjectToPlane(foot_px, 0.0);
  if (!foot) {
    return absl::InvalidArgumentError(absl::StrCat("foot point (", FormatNumber(foot_px.x()), ", ",
                                                   FormatNumber(foot_px.y()),
                                                   ") lies above the horizon"));
  }
  BoxGeometry g;
  g.foot_m = foot->head<2>();
  const Eigen::Vector3d centre = camera.Center();
  g.depth_m = (centre - *foot).norm();

  // Height: the row of the pole top as a function of H is smooth and
  // monotone over the visible range; Newton with a numeric derivative,
  // guarded by bisection on a bracket.
  auto row_at = [&](double h) -> std::optional<double> {
    const auto p = camera.Project(*foot + Eigen::Vector3d(0, 0, h));
    if (!p) return std::nullopt;
    return p->y();
  };
  const double target = box.top;
  double lo = 0, hi = 0.5;
  auto r_hi = row_at(hi);
  // Grow the bracket until the pole top is at or above the head row.
  while (r_hi && *r_hi > target && hi < 1e3) {
    lo = hi;
    hi *= 2;
    r_hi = row_at(hi);
  }
  if (!r_hi) {
    // Pole passes above the camera's view; shrink back to a projectable top.
    double a = lo, b = hi;
    for (int i = 0; i < 60; ++i) {
      const double m = 0.5 * (a + b);
      if (row_at(m)) a = m; else b = m;
    }
    hi = a;
    r_hi = row_at(hi);
  }
  if (!r_hi || *r_hi > target) {
    return absl::InvalidArgumentError(
        absl::StrCat("box top row ", FormatNumber(target),
                     " is not reached by any vertical pole above the foot point"));
  }
  // Root of f(h) = row_at(h) - target on [lo, hi], f(lo) > 0 >= f(hi): the
  // Illinois form of regula falsi, superlinear on this smooth monotone
  // function (5-8 projections instead of bisection's ~25; this runs several
  // times per detection with the camera noise model), with a bisection step
  // wherever a row cannot be projected.
  const auto r_lo = row_at(lo);
  if (r_lo && *r_lo > target) {
    double f_lo = *r_lo - target, f_hi = *r_hi - target;
    int kept = 0;  // which end the last step kept: -1 lo moved, +1 hi moved
    for (int i = 0; i < 100 && hi - lo > 1e-9; ++i) {
      double m = f_lo != f_hi ? (lo * f_hi - hi * f_lo) / (f_hi - f_lo) : 0.5 * (lo + hi);
      if (!(m > lo && m < hi)) m = 0.5 * (lo + hi);
      const auto r = row_at(m);
      if (!r) {
        hi = m;
        kept = 0;
        continue;
      }
      const double f = *r - target;
      if (std::abs(f) < 1e-9) {
        lo = hi = m;
        break;
      }
      if (f > 0) {
        lo = m;
        f_lo = f;
        if (kept == -1) f_hi *= 0.5;
        kept = -1;
      } else {
        hi = m;
        f_hi = f;
        if (kept == 1) f_lo *= 0.5;
        kept = 1;
      }
    }
  } else {
    for (int i = 0; i < 100 && hi - lo > 1e-6; ++i) {
      const double m = 0.5 * (lo + hi);
      const auto r = row_at(m);
      if (r && *r > target) lo = m; else hi = m;
    }
  }
  g.height_m = 0.5 * (lo + hi);

  // Width: metres per pixel across the line of sight at the foot point.
  Eigen::Vector2d sight = g.foot_m - centre.head<2>();
  if (sight.norm() < 1e-9) sight = Eigen::Vector2d(0, 1);
  const Eigen::Vector2d lateral = Eigen::Vector2d(-sight.y(), sight.x()).normalized();
  const double half = 0.25;  // metres
  const auto a = camera.Project(*foot + half * Eigen::Vector3d(lateral.x(), lateral.y(), 0));
  const auto b = camera.Project(*foot - half * Eigen::Vector3d(lateral.x(), lateral.y(), 0));
  if (!a || !b || (*a - *b).norm() < 1e-12) {
    return absl::InvalidArgumentError("cannot measure the box width at the foot point");
  }
  g.width_m = box.width * (2 * half) / (*a - *b).norm();
  return g;
}

namespace {

// The noise components with their names, in the covariance's column order.
std::array<std::pair<const char*, double>, 4> NoiseSigmas(const BoxPixelNoise& noise) {
  return {{{"foot_x_px", noise.foot_x_px},
           {"foot_y_px", noise.foot_y_px},
           {"head_y_px", noise.head_y_px},
           {"width_px", noise.width_px}}};
}

absl::Status CheckPixelNoise(const BoxPixelNoise& noise) {
  for (const auto& [name, v] : NoiseSigmas(noise)) {
    if (!(v >= 0) || !std::isfinite(v)) {
      return absl::InvalidArgumentError(
          absl::StrCat("box pixel noise ", name, " must be >= 0, got ", FormatNumber(v)));
    }
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<Eigen::Matrix4d> MeasureBoxCovariance(const Camera& camera, const Box& box,
                                                     const BoxPixelNoise& noise) {
  MOANA_RETURN_IF_ERROR(CheckPixelNoise(noise));
  MOANA_ASSIGN_OR_RETURN(const BoxGeometry g0, MeasureBox(camera, box));
  return MeasureBoxCovariance(camera, box, noise, g0);
}

absl::StatusOr<Eigen::Matrix4d> MeasureBoxCovariance(const Camera& camera, const Box& box,
                                                     const BoxPixelNoise& noise,
                                                     const BoxGeometry& g0) {
  MOANA_RETURN_IF_ERROR(CheckPixelNoise(noise));
  const auto sigmas = NoiseSigmas(noise);
  auto as_vector = [](const BoxGeometry& g) {
    return Eigen::Vector4d(g.foot_m.x(), g.foot_m.y(), g.width_m, g.height_m);
  };
  const Eigen::Vector4d m0 = as_vector(g0);
  // The box moved by d pixels along noise component k.
  auto moved = [&box](int k, double d) {
    Box b = box;
    switch (k) {
      case 0: b.left += d; break;                       // foot (and head) column
      case 1: b.height += d; break;                     // foot row, head fixed
      case 2: b.top += d; b.height -= d; break;         // head row, foot fixed
      default: b.left -= 0.5 * d; b.width += d; break;  // width about the centre
    }
    return b;
  };
  Eigen::Matrix4d cov = Eigen::Matrix4d::Zero();
  for (int k = 0; k < 4; ++k) {
    const double s = sigmas[k].second;
    if (s == 0) continue;
    if (k == 3) {
      // The width about a fixed centre moves neither the foot nor the head,
      // and the metric width is linear in it: no need to measure again.
      cov(2, 2) += (g0.width_m / box.width * s) * (g0.width_m / box.width * s);
      continue;
    }
    const absl::StatusOr<BoxGeometry> plus = MeasureBox(camera, moved(k, s));
    const absl::StatusOr<BoxGeometry> minus = MeasureBox(camera, moved(k, -s));
    Eigen::Vector4d column;
    if (plus.ok() && minus.ok()) {
      column = 0.5 * (as_vector(*plus) - as_vector(*minus));
    } else if (plus.ok()) {
      column = as_vector(*plus) - m0;
    } else if (minus.ok()) {
      column = m0 - as_vector(*minus);
    } else {
      return absl::InvalidArgumentError(absl::StrCat(
          "box cannot be measured one ", sigmas[k].first, " sigma either side: ",
          plus.status().message()));
    }
    cov += column * column.transpose();
  }
  return cov;
}

}  // namespace moana::core
