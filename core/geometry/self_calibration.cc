#include "core/geometry/self_calibration.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <utility>

#include "Eigen/Dense"
#include "absl/strings/str_cat.h"
#include "core/common/median.h"
#include "core/common/random.h"
#include "core/common/status_macros.h"

namespace moana::core {
namespace {

using common::Median;

using Matrix34d = Eigen::Matrix<double, 3, 4>;
constexpr double kPi = 3.14159265358979323846;
constexpr double kInvalidResidual = 1.0;

struct Pole {
  Eigen::Vector2d head;
  Eigen::Vector2d foot;
  double height_px;
  bool lean = false;  // head.x is measured (a foreground axis), not the foot's column
};

// The ground point (z = 0) seen at pixel `px` by the camera with inverse
// left block `minv` and centre `c`; nullopt at or above the horizon.
std::optional<Eigen::Vector3d> OnGround(const Eigen::Matrix3d& minv, const Eigen::Vector3d& c,
                                        const Eigen::Vector2d& px) {
  const Eigen::Vector3d d = minv * Eigen::Vector3d(px.x(), px.y(), 1);
  if (!(d.z() < 0)) return std::nullopt;
  return c + (-c.z() / d.z()) * d;
}

// Where a model camera puts the head point of a pole standing on the foot
// point: a person is a body `depth_m` deep, the image's lowest point is its
// near edge on the ground and its highest the far edge at the top, so the
// head lies `depth_m` beyond the foot (away from the camera) and
// `person_height_m` up. nullopt above the horizon or behind the camera.
std::optional<Eigen::Vector2d> PredictedHead(const Matrix34d& p, const Eigen::Matrix3d& minv,
                                             const Eigen::Vector3d& c, const Eigen::Vector2d& foot,
                                             double person_height_m, double depth_m) {
  const std::optional<Eigen::Vector3d> g = OnGround(minv, c, foot);
  if (!g) return std::nullopt;
  Eigen::Vector3d away(g->x() - c.x(), g->y() - c.y(), 0);
  const double norm = away.norm();
  if (norm > 1e-9) away /= norm;
  const Eigen::Vector3d x =
      p.leftCols<3>() * (*g + depth_m * away + Eigen::Vector3d(0, 0, person_height_m)) + p.col(3);
  if (!(x.z() > 0)) return std::nullopt;
  return Eigen::Vector2d(x.x() / x.z(), x.y() / x.z());
}

// Head residuals (predicted - observed) / pole height: the row of every
// pole, and the column of poles with a measured lean (`rx`, 0 for the
// others); kInvalidResidual where the foot is above the horizon.
void HeadResiduals(const Matrix34d& p, const std::vector<Pole>& poles, double person_height_m,
                   double depth_m, std::vector<double>* rx, std::vector<double>* ry) {
  rx->assign(poles.size(), 0.0);
  ry->assign(poles.size(), kInvalidResidual);
  const Eigen::Matrix3d minv = p.leftCols<3>().inverse();
  const Eigen::Vector3d c = -minv * p.col(3);
  for (size_t i = 0; i < poles.size(); ++i) {
    const std::optional<Eigen::Vector2d> h =
        PredictedHead(p, minv, c, poles[i].foot, person_height_m, depth_m);
    if (!h) {
      if (poles[i].lean) (*rx)[i] = kInvalidResidual;
      continue;
    }
    (*ry)[i] = (h->y() - poles[i].head.y()) / poles[i].height_px;
    if (poles[i].lean) (*rx)[i] = (h->x() - poles[i].head.x()) / poles[i].height_px;
  }
}

std::vector<double> HeadRowResiduals(const Matrix34d& p, const std::vector<Pole>& poles,
                                     double person_height_m, double depth_m) {
  std::vector<double> rx, ry;
  HeadResiduals(p, poles, person_height_m, depth_m, &rx, &ry);
  return ry;
}

// Person heights measured with the model camera (NaN where impossible),
// ignoring the body's depth (a starting value only).
std::vector<double> MeasuredHeights(const Matrix34d& p, const std::vector<Pole>& poles) {
  std::vector<double> h(poles.size(), std::numeric_limits<double>::quiet_NaN());
  const Eigen::Matrix3d minv = p.leftCols<3>().inverse();
  const Eigen::Vector3d c = -minv * p.col(3);
  for (size_t i = 0; i < poles.size(); ++i) {
    const std::optional<Eigen::Vector3d> g = OnGround(minv, c, poles[i].foot);
    if (!g) continue;
    const Eigen::Vector3d base = p.leftCols<3>() * *g + p.col(3);
    const double a = base.y(), cc = base.z(), b = p(1, 2), dd = p(2, 2);
    const double v = poles[i].head.y();
    const double den = v * dd - b;
    if (std::abs(den) < 1e-12) continue;
    const double height = (a - v * cc) / den;
    if (height > 0) h[i] = height;
  }
  return h;
}

struct Params {
  double log_f, tilt, roll, log_h;
};

Matrix34d ProjectionOf(const Params& x, double cx, double cy) {
  return SelfCalibrationProjection(std::exp(x.log_f), x.tilt, x.roll, std::exp(x.log_h), cx, cy);
}

// Horizon line (a, b, c) with a u + b v + c = 0 of a projection.
Eigen::Vector3d HorizonOf(const Matrix34d& p) {
  return Eigen::Vector3d(p.col(0)).cross(Eigen::Vector3d(p.col(1)));
}

}  // namespace

absl::Status SelfCalibrationOptions::Validate() const {
  if (!(person_height_m > 0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("person_height_m must be > 0, got ", person_height_m));
  }
  if (min_boxes < 4) return absl::InvalidArgumentError("min_boxes must be >= 4");
  if (!(min_fov_deg > 0) || !(max_fov_deg < 179) || !(min_fov_deg < max_fov_deg)) {
    return absl::InvalidArgumentError("need 0 < min_fov_deg < max_fov_deg < 179");
  }
  if (!(focal_px >= 0)) return absl::InvalidArgumentError("focal_px must be >= 0");
  if (!(focal_prior_fov_deg > 0 && focal_prior_fov_deg < 179) || !(focal_prior_sigma_log >= 0)) {
    return absl::InvalidArgumentError(
        "need 0 < focal_prior_fov_deg < 179 and focal_prior_sigma_log >= 0");
  }
  if (focal_grid_steps < 2) return absl::InvalidArgumentError("focal_grid_steps must be >= 2");
  if (max_pairs < 10) return absl::InvalidArgumentError("max_pairs must be >= 10");
  if (!(mad_factor > 0) || !(min_inlier_residual > 0)) {
    return absl::InvalidArgumentError("mad_factor and min_inlier_residual must be > 0");
  }
  if (!(person_depth_m >= 0 && person_depth_m < person_height_m)) {
    return absl::InvalidArgumentError("person_depth_m must be in [0, person_height_m)");
  }
  if (min_lean_poles < 8) return absl::InvalidArgumentError("min_lean_poles must be >= 8");
  if (!(max_vp_distance > 1)) return absl::InvalidArgumentError("max_vp_distance must be > 1");
  if (!(vp_inlier_deg > 0 && vp_inlier_deg < 45)) {
    return absl::InvalidArgumentError(
        absl::StrCat("vp_inlier_deg must be in (0, 45), got ", vp_inlier_deg));
  }
  if (bootstrap_runs < 0) return absl::InvalidArgumentError("bootstrap_runs must be >= 0");
  if (!(min_depth_spread >= 0 && min_depth_spread < 1)) {
    return absl::InvalidArgumentError("min_depth_spread must be in [0, 1)");
  }
  if (!(min_height_over_person >= 0) || !(max_tilt_deg > 0 && max_tilt_deg <= 90) ||
      !(max_relative_sd > 0)) {
    return absl::InvalidArgumentError(
        "need min_height_over_person >= 0, 0 < max_tilt_deg <= 90, max_relative_sd > 0");
  }
  return absl::OkStatus();
}

Matrix34d SelfCalibrationProjection(double focal_px, double tilt_rad, double roll_rad,
                                    double camera_height_m, double cx, double cy) {
  // Level camera looking along +Y: camera x = world X, camera y = -world Z,
  // camera z = world Y.
  Eigen::Matrix3d r0;
  r0 << 1, 0, 0, 0, 0, -1, 0, 1, 0;
  const double ct = std::cos(tilt_rad), st = std::sin(tilt_rad);
  Eigen::Matrix3d rx;  // tilts the optical axis down for tilt > 0
  rx << 1, 0, 0, 0, ct, -st, 0, st, ct;
  const double cr = std::cos(roll_rad), sr = std::sin(roll_rad);
  Eigen::Matrix3d rz;
  rz << cr, -sr, 0, sr, cr, 0, 0, 0, 1;
  const Eigen::Matrix3d r = rz * rx * r0;
  Eigen::Matrix3d k;
  k << focal_px, 0, cx, 0, focal_px, cy, 0, 0, 1;
  Matrix34d rt;
  rt.leftCols<3>() = r;
  rt.col(3) = -r * Eigen::Vector3d(0, 0, camera_height_m);
  return k * rt;
}

absl::StatusOr<VanishingPoint> VerticalVanishingPoint(const std::vector<PoleSample>& poles,
                                                      uint64_t seed, double inlier_deg) {
  std::vector<Eigen::Vector3d> lines;
  std::vector<Eigen::Vector2d> mids, dirs;
  for (const PoleSample& p : poles) {
    if (!(p.height_px() > 0) || !p.head.allFinite() || !p.foot.allFinite()) continue;
    Eigen::Vector3d l = p.head.homogeneous().cross(p.foot.homogeneous());
    l /= l.head<2>().norm();
    lines.push_back(l);
    mids.push_back(0.5 * (p.head + p.foot));
    dirs.push_back((p.foot - p.head).normalized());
  }
  if (lines.size() < 8) {
    return absl::FailedPreconditionError(
        absl::StrCat("vanishing point: need >= 8 poles, got ", lines.size()));
  }
  const double tol = inlier_deg * kPi / 180;
  // Angle between pole i and the direction from its middle to v.
  auto angle = [&](const Eigen::Vector3d& v, size_t i) {
    const Eigen::Vector2d e = v.head<2>() - mids[i] * v.z();
    const double norm = e.norm();
    if (!(norm > 0)) return kPi / 2;
    return std::acos(std::min(1.0, std::abs(dirs[i].dot(e)) / norm));
  };
  common::Rng rng(seed);
  Eigen::Vector3d best = Eigen::Vector3d::Zero();
  int best_count = 0;
  const size_t n = lines.size();
  for (int it = 0; it < 1000; ++it) {
    const size_t i = rng.Next() % n, j = rng.Next() % n;
    if (i == j) continue;
    Eigen::Vector3d v = lines[i].cross(lines[j]);
    if (!(v.norm() > 1e-12)) continue;
    v.normalize();
    int count = 0;
    for (size_t k = 0; k < n; ++k) count += angle(v, k) < tol;
    if (count > best_count) best_count = count, best = v;
  }
  if (static_cast<size_t>(best_count) < std::max<size_t>(4, n / 5)) {
    return absl::FailedPreconditionError(absl::StrCat(
        "vanishing point: the lean lines do not meet (best point has ", best_count, " of ", n,
        " poles)"));
  }
  // Iteratively reweighted least squares: (l . v) / |e| is the angle's sine
  // for a unit line, so weights 1 / |e|^2 turn the algebraic distance into it.
  Eigen::Vector3d v = best;
  std::vector<size_t> inliers;
  for (int it = 0; it < 8; ++it) {
    inliers.clear();
    Eigen::Matrix3d m = Eigen::Matrix3d::Zero();
    for (size_t k = 0; k < n; ++k) {
      if (angle(v, k) >= tol) continue;
      inliers.push_back(k);
      const double e2 = (v.head<2>() - mids[k] * v.z()).squaredNorm();
      m += lines[k] * lines[k].transpose() / std::max(e2, 1e-12);
    }
    if (inliers.size() < 4) break;
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(m);
    Eigen::Vector3d next = eig.eigenvectors().col(0).normalized();
    if (next.dot(v) < 0) next = -next;
    v = next;
  }
  if (v.z() < 0) v = -v;
  VanishingPoint out;
  out.point = v;
  std::vector<double> angles;
  for (size_t k = 0; k < n; ++k) {
    const double a = angle(v, k);
    if (a < tol) angles.push_back(a);
  }
  out.num_inliers = static_cast<int>(angles.size());
  out.median_angle_rad = Median(angles);
  return out;
}

absl::StatusOr<VanishingPointCamera> CameraFromVanishingPoint(const Eigen::Vector2d& vp,
                                                              const Eigen::Vector3d& horizon,
                                                              const Eigen::Vector2d& principal_point) {
  const double norm = horizon.head<2>().norm();
  if (!(norm > 0) || !vp.allFinite() || !horizon.allFinite()) {
    return absl::InvalidArgumentError("vanishing point camera: degenerate input");
  }
  const double side_p = horizon.dot(principal_point.homogeneous()) / norm;
  const double side_v = horizon.dot(vp.homogeneous()) / norm;
  if (!(side_p * side_v > 0) || !(std::abs(side_p) < std::abs(side_v))) {
    return absl::InvalidArgumentError(
        "vanishing point camera: the principal point is not between the horizon and the "
        "vanishing point");
  }
  const Eigen::Vector2d d = vp - principal_point;
  const double dv = d.norm(), dh = std::abs(side_p);
  VanishingPointCamera out;
  out.focal_px = std::sqrt(dv * dh);
  out.tilt_rad = std::atan(out.focal_px / dv);
  out.roll_rad = std::atan2(-d.x(), d.y());
  return out;
}

namespace {

struct Horizon {
  double row_at_centre = 0;  // v0: the horizon's row at the centre column
  double slope = 0;          // rows per column
  int num_points = 0;
};

// Step 1: the horizon from pairs of poles at different depths (equal
// heights: the line through their heads and the line through their feet meet
// on the horizon), a median fit to those intersections.
absl::StatusOr<Horizon> FitHorizon(const std::vector<Pole>& poles, int image_width,
                                   int image_height, const SelfCalibrationOptions& options,
                                   common::Rng& rng) {
  const double cx = 0.5 * image_width, cy = 0.5 * image_height;
  const size_t n = poles.size();
  std::vector<Eigen::Vector2d> horizon_pts;
  const size_t all_pairs = n * (n - 1) / 2;
  const bool sample = all_pairs > static_cast<size_t>(options.max_pairs);
  const size_t num_pairs = sample ? options.max_pairs : all_pairs;
  size_t pi = 0, pj = 1;
  for (size_t k = 0; k < num_pairs; ++k) {
    size_t i, j;
    if (sample) {
      i = rng.Next() % n;
      j = rng.Next() % n;
      if (i == j) continue;
    } else {
      i = pi, j = pj;
      if (++pj == n) pj = ++pi + 1;
    }
    const Pole& a = poles[i];
    const Pole& b = poles[j];
    // Need distinct depths: the foot rows must differ clearly.
    if (std::abs(a.foot.y() - b.foot.y()) < 0.02 * image_height) continue;
    const Eigen::Vector3d heads = Eigen::Vector3d(a.head.x(), a.head.y(), 1)
                                      .cross(Eigen::Vector3d(b.head.x(), b.head.y(), 1));
    const Eigen::Vector3d feet = Eigen::Vector3d(a.foot.x(), a.foot.y(), 1)
                                     .cross(Eigen::Vector3d(b.foot.x(), b.foot.y(), 1));
    const Eigen::Vector3d x = heads.cross(feet);
    // Homogeneous: keep only points that are finite and within a generous
    // range of the image (near-parallel pairs give w ~ 0).
    if (std::abs(x.z()) < 1e-12 * x.head<2>().norm()) continue;
    const Eigen::Vector2d p = x.head<2>() / x.z();
    if (std::abs(p.x() - cx) > 5.0 * image_width || std::abs(p.y() - cy) > 5.0 * image_height) continue;
    // The horizon lies above every foot point.
    if (p.y() >= std::max(a.foot.y(), b.foot.y())) continue;
    horizon_pts.push_back(p);
  }
  if (horizon_pts.size() < 10) {
    return absl::FailedPreconditionError(absl::StrCat(
        "self-calibration: only ", horizon_pts.size(),
        " usable pole pairs for the horizon (people must stand at different depths)"));
  }
  Horizon out;
  out.num_points = static_cast<int>(horizon_pts.size());
  if (options.estimate_roll) {
    std::vector<double> slopes;
    for (int k = 0; k < 20000; ++k) {
      const auto& a = horizon_pts[rng.Next() % horizon_pts.size()];
      const auto& b = horizon_pts[rng.Next() % horizon_pts.size()];
      if (std::abs(a.x() - b.x()) < 0.25 * image_width) continue;
      slopes.push_back((a.y() - b.y()) / (a.x() - b.x()));
    }
    if (slopes.size() > 50) out.slope = Median(slopes);
  }
  std::vector<double> offsets;
  for (const auto& p : horizon_pts) offsets.push_back(p.y() - out.slope * (p.x() - cx));
  out.row_at_centre = Median(offsets);
  return out;
}

// Step 3 without a vanishing point: a grid over f (the prior decides; see
// SelfCalibrationOptions::focal_prior_fov_deg); tilt and roll follow from the
// horizon, the height from the median measured height.
std::optional<Params> GridStart(const std::vector<Pole>& poles, const Horizon& horizon,
                                int image_width, int image_height,
                                const SelfCalibrationOptions& options) {
  const double cx = 0.5 * image_width, cy = 0.5 * image_height;
  const double slope = horizon.slope;
  const double dist = (cy - horizon.row_at_centre) / std::sqrt(1 + slope * slope);
  double f_min = 0.5 * image_width / std::tan(0.5 * options.max_fov_deg * kPi / 180);
  double f_max = 0.5 * image_width / std::tan(0.5 * options.min_fov_deg * kPi / 180);
  if (options.focal_px > 0) f_min = f_max = options.focal_px;
  std::optional<Params> best;
  double best_cost = std::numeric_limits<double>::infinity();
  for (int s = 0; s < options.focal_grid_steps; ++s) {
    const double f = f_min * std::pow(f_max / f_min, s / (options.focal_grid_steps - 1.0));
    if (options.focal_px > 0 && s > 0) break;
    for (int roll_sign = -1; roll_sign <= 1; roll_sign += 2) {
      Params x{std::log(f), std::atan(dist / f), roll_sign * std::atan(slope), 0.0};
      const Matrix34d unit = ProjectionOf(x, cx, cy);
      // Roll sign: keep the one whose horizon slope matches.
      const Eigen::Vector3d h = HorizonOf(unit);
      if (std::abs(h.y()) < 1e-12) continue;
      const double model_slope = -h.x() / h.y();
      if (slope != 0 && model_slope * slope < 0) continue;
      if (slope == 0 && roll_sign > 0) continue;
      std::vector<double> heights;
      for (double v : MeasuredHeights(unit, poles)) {
        if (std::isfinite(v)) heights.push_back(v);
      }
      if (heights.size() < poles.size() / 2) continue;
      x.log_h = std::log(options.person_height_m / Median(heights));
      std::vector<double> r = HeadRowResiduals(ProjectionOf(x, cx, cy), poles,
                                               options.person_height_m, options.person_depth_m);
      for (double& v : r) v = std::abs(v);
      const double cost = Median(r);
      if (cost < best_cost) {
        best_cost = cost;
        best = x;
      }
    }
  }
  return best;
}

// Step 4: iteratively reweighted Levenberg-Marquardt on the head residuals
// (rows of all poles, columns of leaning ones), Cauchy weights with a MAD
// scale per kind, gross outliers (beyond mad_factor) dropped. With
// `use_prior` the log-normal focal prior joins the residuals. `rounds`
// re-selections of the inliers.
//
// With `vp_distance_px` > 0 the camera is tied to a vertical vanishing point
// that far from the principal point (the roll is the start's, fixed): the
// tilt is atan(f / vp_distance_px), and f and the height are fitted. The
// head rows then fix the horizon (f tan(tilt)) with the body's depth
// modelled, and f^2 = horizon distance x vanishing point distance follows.
struct Refined {
  Params x;
  std::vector<bool> inlier_row;
  int num_inliers = 0;
  double median_abs_residual = 0;
};

Refined Refine(const std::vector<Pole>& poles, const Params& start, int image_width,
               int image_height, const SelfCalibrationOptions& options, bool use_prior,
               int rounds, double vp_distance_px = 0) {
  const double cx = 0.5 * image_width, cy = 0.5 * image_height;
  const size_t n = poles.size();
  const double f_min = 0.5 * image_width / std::tan(0.5 * options.max_fov_deg * kPi / 180);
  const double f_max = 0.5 * image_width / std::tan(0.5 * options.min_fov_deg * kPi / 180);
  const bool tied = vp_distance_px > 0;
  std::vector<int> active;
  if (!(options.focal_px > 0) || tied) active.push_back(0);
  if (!tied) active.push_back(1);
  active.push_back(2);
  if (options.estimate_roll && !tied) active.push_back(3);
  const int num_params = static_cast<int>(active.size());
  auto as_array = [](const Params& x) { return Eigen::Vector4d(x.log_f, x.tilt, x.log_h, x.roll); };
  auto to_vec = [&](const Params& x) {
    const Eigen::Vector4d a = as_array(x);
    Eigen::VectorXd v(num_params);
    for (int k = 0; k < num_params; ++k) v(k) = a(active[k]);
    return v;
  };
  auto from_vec = [&](const Eigen::VectorXd& v) {
    Eigen::Vector4d a = as_array(start);
    for (int k = 0; k < num_params; ++k) a(active[k]) = v(k);
    if (tied) a(1) = std::atan(std::exp(a(0)) / vp_distance_px);
    return Params{a(0), a(1), a(3), a(2)};
  };
  std::vector<bool> in_row(n, true), in_col(n, false);
  std::vector<double> w_row(n, 1.0), w_col(n, 0.0);
  const double f_prior =
      0.5 * image_width / std::tan(0.5 * options.focal_prior_fov_deg * kPi / 180);
  const double prior_sigma = use_prior ? options.focal_prior_sigma_log : 0.0;
  double data_scale = 1.0;
  std::vector<double> rx, ry, out;
  auto residual_vec = [&](const Params& x) {
    HeadResiduals(ProjectionOf(x, cx, cy), poles, options.person_height_m, options.person_depth_m,
                  &rx, &ry);
    out.clear();
    for (size_t i = 0; i < n; ++i) {
      if (in_row[i]) out.push_back(std::sqrt(w_row[i]) * ry[i]);
      if (in_col[i]) out.push_back(std::sqrt(w_col[i]) * rx[i]);
    }
    // Keep f inside the searched range: a soft wall, zero inside.
    const double lf = std::exp(x.log_f);
    const double wall = lf > f_max ? std::log(lf / f_max) : lf < f_min ? std::log(f_min / lf) : 0.0;
    out.push_back(10.0 * std::sqrt(static_cast<double>(out.size())) * wall);
    // Prior on log f (see SelfCalibrationOptions): worth the whole data
    // term's residual energy at one sigma.
    if (prior_sigma > 0 && !(options.focal_px > 0) && !tied) {
      out.push_back(std::sqrt(static_cast<double>(out.size())) * data_scale *
                    (x.log_f - std::log(f_prior)) / prior_sigma);
    }
    return Eigen::Map<const Eigen::VectorXd>(out.data(), out.size()).eval();
  };
  // Robust scale and inliers of one kind of residual.
  auto reweight = [&](const std::vector<double>& r, const std::vector<bool>& eligible,
                      std::vector<bool>* in, std::vector<double>* w) {
    std::vector<double> vals;
    for (size_t i = 0; i < n; ++i)
      if (eligible[i] && r[i] != kInvalidResidual) vals.push_back(r[i]);
    if (vals.empty()) {
      in->assign(n, false);
      return 1e-9;
    }
    const double med = Median(vals);
    std::vector<double> dev;
    for (double v : vals) dev.push_back(std::abs(v - med));
    const double mad = 1.4826 * Median(dev);
    const double scale = std::max(mad, 0.25 * options.min_inlier_residual);
    const double tol = std::max(options.mad_factor * scale, options.min_inlier_residual);
    for (size_t i = 0; i < n; ++i) {
      (*in)[i] = eligible[i] && r[i] != kInvalidResidual && std::abs(r[i] - med) < tol;
      const double z = r[i] / scale;
      (*w)[i] = 1.0 / (1.0 + z * z);
    }
    return std::max(mad, 1e-9);
  };
  std::vector<bool> all(n, true), leaning(n, false);
  for (size_t i = 0; i < n; ++i) leaning[i] = poles[i].lean;
  Params x = start;
  for (int round = 0; round < rounds; ++round) {
    HeadResiduals(ProjectionOf(x, cx, cy), poles, options.person_height_m, options.person_depth_m,
                  &rx, &ry);
    const std::vector<double> rx0 = rx, ry0 = ry;
    data_scale = reweight(ry0, all, &in_row, &w_row);
    reweight(rx0, leaning, &in_col, &w_col);
    int count = 0;
    for (size_t i = 0; i < n; ++i) count += in_row[i];
    if (count < num_params + 2) break;
    Eigen::VectorXd v = to_vec(x);
    Eigen::VectorXd res = residual_vec(x);
    double cost = res.squaredNorm();
    double lambda = 1e-3;
    for (int it = 0; it < 100; ++it) {
      Eigen::MatrixXd j(res.size(), num_params);
      for (int k = 0; k < num_params; ++k) {
        Eigen::VectorXd vp = v;
        const double eps = 1e-6;
        vp(k) += eps;
        j.col(k) = (residual_vec(from_vec(vp)) - res) / eps;
      }
      const Eigen::MatrixXd jtj = j.transpose() * j;
      const Eigen::VectorXd g = j.transpose() * res;
      bool improved = false;
      for (int tries = 0; tries < 10 && !improved; ++tries) {
        Eigen::MatrixXd a = jtj;
        a.diagonal() += lambda * jtj.diagonal().cwiseMax(1e-12);
        const Eigen::VectorXd step = a.ldlt().solve(-g);
        const Eigen::VectorXd vn = v + step;
        const Eigen::VectorXd rn = residual_vec(from_vec(vn));
        const double cn = rn.squaredNorm();
        if (std::isfinite(cn) && cn < cost) {
          const double gain = cost - cn;
          v = vn, res = rn, cost = cn;
          lambda = std::max(lambda / 3, 1e-9);
          improved = true;
          if (gain < 1e-14 * (1 + cost)) it = 1000;
        } else {
          lambda *= 4;
        }
      }
      if (!improved) break;
    }
    x = from_vec(v);
  }
  Refined r;
  r.x = x;
  r.inlier_row = in_row;
  const std::vector<double> final_r =
      HeadRowResiduals(ProjectionOf(x, cx, cy), poles, options.person_height_m, options.person_depth_m);
  std::vector<double> a;
  for (size_t i = 0; i < n; ++i)
    if (in_row[i]) a.push_back(std::abs(final_r[i]));
  r.num_inliers = static_cast<int>(a.size());
  r.median_abs_residual = Median(a);
  return r;
}

double SampleSd(const std::vector<double>& v) {
  if (v.size() < 2) return std::numeric_limits<double>::quiet_NaN();
  double m = 0;
  for (double x : v) m += x;
  m /= static_cast<double>(v.size());
  double s = 0;
  for (double x : v) s += (x - m) * (x - m);
  return std::sqrt(s / static_cast<double>(v.size() - 1));
}

// Steps 2-3 with leaning poles: the vertical vanishing point, then the focal
// length in closed form with `horizon`. nullopt when the lean does not
// determine it (too few poles, lines that do not meet, a vanishing point
// above the centre or so far that the lines are parallel within their noise).
struct LeanFocal {
  double focal_px = 0;  // closed form with the pole-pair horizon (a start)
  double roll_rad = 0;
  int num_inliers = 0;
  double vp_distance_px = 0;  // from the principal point
};
std::optional<LeanFocal> FocalFromLean(const std::vector<PoleSample>& leaning, const Horizon& horizon,
                                       int image_width, int image_height,
                                       const SelfCalibrationOptions& options, uint64_t seed) {
  if (static_cast<int>(leaning.size()) < options.min_lean_poles) return std::nullopt;
  const double cx = 0.5 * image_width, cy = 0.5 * image_height;
  const absl::StatusOr<VanishingPoint> v =
      VerticalVanishingPoint(leaning, seed, options.vp_inlier_deg);
  if (!v.ok() || !(v->point.z() > 0) || v->num_inliers < options.min_lean_poles) return std::nullopt;
  const Eigen::Vector2d p = v->point.head<2>() / v->point.z();
  if (!(p.y() > cy) || (p - Eigen::Vector2d(cx, cy)).norm() > options.max_vp_distance * image_height) {
    return std::nullopt;
  }
  const Eigen::Vector3d line(-horizon.slope, 1, -(horizon.row_at_centre - horizon.slope * cx));
  const absl::StatusOr<VanishingPointCamera> cam =
      CameraFromVanishingPoint(p, line, Eigen::Vector2d(cx, cy));
  if (!cam.ok()) return std::nullopt;
  return LeanFocal{cam->focal_px, cam->roll_rad, v->num_inliers,
                   (p - Eigen::Vector2d(cx, cy)).norm()};
}

// `poles`: every pole as its box's centre line (for the horizon and the head
// rows: a detector's box edges are less biased than a blob's ends);
// `leaning`: the foreground axes (for the vanishing point and so the focal
// length).
absl::StatusOr<SelfCalibrationResult> Calibrate(const std::vector<Pole>& poles,
                                                const std::vector<PoleSample>& leaning,
                                                int image_width, int image_height,
                                                const SelfCalibrationOptions& options) {
  MOANA_RETURN_IF_ERROR(options.Validate());
  if (image_width <= 0 || image_height <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("self-calibration needs the image size, got ", image_width, "x", image_height));
  }
  const double cx = 0.5 * image_width;
  if (static_cast<int>(poles.size()) < options.min_boxes) {
    return absl::FailedPreconditionError(absl::StrCat("self-calibration needs >= ", options.min_boxes,
                                                      " usable person boxes, got ", poles.size()));
  }
  // One depth only: the foot rows must spread over part of the image.
  {
    std::vector<double> rows;
    for (const Pole& p : poles) rows.push_back(p.foot.y());
    std::sort(rows.begin(), rows.end());
    const double spread = rows[rows.size() * 9 / 10] - rows[rows.size() / 10];
    if (spread < options.min_depth_spread * image_height) {
      return absl::FailedPreconditionError(absl::StrCat(
          "self-calibration: people stand at one depth only (the middle 80 % of foot rows span ",
          static_cast<int>(spread), " px, need ", options.min_depth_spread * 100,
          " % of the image height)"));
    }
  }
  common::Rng rng(options.seed);
  // 1. The horizon.
  MOANA_ASSIGN_OR_RETURN(const Horizon horizon,
                         FitHorizon(poles, image_width, image_height, options, rng));
  // 2-3. The focal length from the lean where it can be had, then the
  // starting camera: tilt and roll from the horizon, height from the
  // median measured height.
  SelfCalibrationOptions fit_options = options;
  std::optional<LeanFocal> lean;
  if (!(options.focal_px > 0)) {
    lean = FocalFromLean(leaning, horizon, image_width, image_height, options, options.seed);
    // The roll from the lean is kept from here on: the vanishing point's
    // direction fixes it far better than the slope of a horizon fitted to
    // pole pairs. The closed-form f (pole-pair horizon) is only the start:
    // that horizon ignores the body's depth and, with people of different
    // heights, is biased (on the generated `pets` sequence it lies 145 px
    // too high and f came out 18 % long). The refinement below ties the
    // tilt to the vanishing point and fits f to the head rows instead
    // (BENCHMARKS.md section 9.1).
    if (lean) {
      fit_options.focal_px = lean->focal_px;
      fit_options.estimate_roll = false;
    }
  }
  std::optional<Params> start = GridStart(poles, horizon, image_width, image_height, fit_options);
  if (!start) return absl::FailedPreconditionError("self-calibration: no camera explains the boxes");
  if (lean) start->roll = lean->roll_rad;
  // 4. Refinement: with the lean, first at the closed-form f (a start near
  // the head rows), then f with the tilt tied to the vanishing point.
  const bool use_prior = !(fit_options.focal_px > 0);
  Refined fit = Refine(poles, *start, image_width, image_height, fit_options, use_prior, 8);
  if (lean) {
    fit = Refine(poles, fit.x, image_width, image_height, fit_options, false, 8,
                 lean->vp_distance_px);
  }
  const Params x = fit.x;

  SelfCalibrationResult out;
  out.focal_px = std::exp(x.log_f);
  out.tilt_rad = x.tilt;
  out.roll_rad = x.roll;
  out.camera_height_m = std::exp(x.log_h);
  out.focal_from_prior = use_prior;
  out.num_lean_poles = lean ? lean->num_inliers : 0;
  out.num_boxes = static_cast<int>(poles.size());
  out.projection = ProjectionOf(x, cx, 0.5 * image_height);
  const Eigen::Vector3d h = HorizonOf(out.projection);
  out.horizon_row_px = std::abs(h.y()) > 1e-12 ? -(h.x() * cx + h.z()) / h.y() : horizon.row_at_centre;
  out.num_inliers = fit.num_inliers;
  out.median_abs_residual = fit.median_abs_residual;
  if (!(out.tilt_rad > -kPi / 2 && out.tilt_rad < kPi / 2) || !(out.camera_height_m > 0) ||
      !out.projection.allFinite()) {
    return absl::FailedPreconditionError("self-calibration diverged");
  }

  // 5. Uncertainty: every step again on bootstrap resamples of the poles
  // (horizon, vanishing point and focal length, refinement from the fit).
  if (options.bootstrap_runs >= 2) {
    std::vector<double> fs, tilts, rolls, heights;
    for (int b = 0; b < options.bootstrap_runs; ++b) {
      std::vector<Pole> resampled(poles.size());
      for (Pole& p : resampled) p = poles[rng.Next() % poles.size()];
      std::vector<PoleSample> lean_b(leaning.size());
      for (PoleSample& p : lean_b) p = leaning[rng.Next() % leaning.size()];
      SelfCalibrationOptions o = fit_options;
      Params from = x;
      double fb_distance = 0;
      if (lean) {
        const absl::StatusOr<Horizon> hb = FitHorizon(resampled, image_width, image_height, options, rng);
        std::optional<LeanFocal> fb;
        if (hb.ok()) fb = FocalFromLean(lean_b, *hb, image_width, image_height, options, rng.Next());
        if (!fb) continue;
        fb_distance = fb->vp_distance_px;
        o.focal_px = fb->focal_px;
        from.log_f = std::log(fb->focal_px);
        from.roll = fb->roll_rad;
      }
      const Refined rb = Refine(resampled, from, image_width, image_height, o, use_prior, 2,
                                lean ? fb_distance : 0.0);
      fs.push_back(std::exp(rb.x.log_f));
      tilts.push_back(rb.x.tilt);
      rolls.push_back(rb.x.roll);
      heights.push_back(std::exp(rb.x.log_h));
    }
    out.focal_sd_px = SampleSd(fs);
    out.tilt_sd_rad = SampleSd(tilts);
    out.roll_sd_rad = SampleSd(rolls);
    out.camera_height_sd_m = SampleSd(heights);
  }

  // 6. Refusals: what the data cannot determine.
  if (out.camera_height_m < options.min_height_over_person * options.person_height_m) {
    return absl::FailedPreconditionError(absl::StrCat(
        "self-calibration: the camera is near head height (", out.camera_height_m,
        " m for people of ", options.person_height_m, " m): the ground is not observable"));
  }
  if (out.tilt_rad > options.max_tilt_deg * kPi / 180) {
    return absl::FailedPreconditionError(absl::StrCat(
        "self-calibration: the camera looks nearly straight down (tilt ", out.tilt_rad * 180 / kPi,
        " deg): people are not seen as poles"));
  }
  if (std::isfinite(out.camera_height_sd_m) &&
      out.camera_height_sd_m > options.max_relative_sd * out.camera_height_m) {
    return absl::FailedPreconditionError(absl::StrCat(
        "self-calibration: the camera height is undetermined (", out.camera_height_m, " +- ",
        out.camera_height_sd_m, " m)"));
  }
  if (!out.focal_from_prior && std::isfinite(out.focal_sd_px) &&
      out.focal_sd_px > options.max_relative_sd * out.focal_px) {
    return absl::FailedPreconditionError(absl::StrCat(
        "self-calibration: the focal length is undetermined (", out.focal_px, " +- ",
        out.focal_sd_px, " px)"));
  }
  MOANA_ASSIGN_OR_RETURN(out.camera, MakeProjectionCamera(out.projection, image_width, image_height));
  return out;
}

}  // namespace

absl::StatusOr<SelfCalibrationResult> SelfCalibrateDetailed(const std::vector<Box>& person_boxes,
                                                            int image_width, int image_height,
                                                            const SelfCalibrationOptions& options) {
  std::vector<Pole> poles;
  for (const Box& b : person_boxes) {
    if (!(b.width > 0) || !(b.height > 2) || !std::isfinite(b.left) || !std::isfinite(b.top)) continue;
    poles.push_back({Eigen::Vector2d(b.head_x(), b.head_y()), Eigen::Vector2d(b.foot_x(), b.foot_y()),
                     b.height, false});
  }
  return Calibrate(poles, {}, image_width, image_height, options);
}

absl::StatusOr<SelfCalibrationResult> SelfCalibrateFromPoles(const std::vector<PoleSample>& samples,
                                                             int image_width, int image_height,
                                                             const SelfCalibrationOptions& options) {
  // The confident half by the samples' own scores (no score scale assumed).
  std::vector<double> scores;
  for (const PoleSample& s : samples) {
    if (std::isfinite(s.score)) scores.push_back(s.score);
  }
  const double median = scores.empty() ? 0 : Median(scores);
  std::vector<Pole> poles;
  std::vector<PoleSample> leaning;
  for (const PoleSample& s : samples) {
    const Box& b = s.box;
    if (!(b.width > 0) || !(b.height > 2) || !std::isfinite(b.left) || !std::isfinite(b.top)) {
      continue;
    }
    // Every foreground axis counts for the lean (the blob's own checks are
    // its quality filter); only confident boxes for the rows.
    if (s.from_foreground && s.height_px() > 2 && s.head.allFinite() && s.foot.allFinite()) {
      leaning.push_back(s);
    }
    if (!(s.score >= median)) continue;
    poles.push_back({Eigen::Vector2d(b.head_x(), b.head_y()), Eigen::Vector2d(b.foot_x(), b.foot_y()),
                     b.height, false});
  }
  return Calibrate(poles, leaning, image_width, image_height, options);
}

absl::StatusOr<std::unique_ptr<Camera>> SelfCalibrate(const std::vector<Box>& person_boxes,
                                                      int image_width, int image_height,
                                                      const SelfCalibrationOptions& options) {
  MOANA_ASSIGN_OR_RETURN(SelfCalibrationResult r,
                         SelfCalibrateDetailed(person_boxes, image_width, image_height, options));
  return std::move(r.camera);
}

}  // namespace moana::core
