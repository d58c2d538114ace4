#include "core/geometry/self_calibration.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <utility>

#include "Eigen/Dense"
#include "absl/strings/str_cat.h"
#include "core/common/random.h"
#include "core/common/status_macros.h"

namespace moana::core {
namespace {

using Matrix34d = Eigen::Matrix<double, 3, 4>;
constexpr double kPi = 3.14159265358979323846;
constexpr double kInvalidResidual = 1.0;

double Median(std::vector<double> v) {
  if (v.empty()) return 0;
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + mid, v.end());
  return v[mid];
}

struct Pole {
  Eigen::Vector2d head;
  Eigen::Vector2d foot;
  double height_px;
};

// The ground point (z = 0) seen at pixel `px` by the camera with inverse
// left block `minv` and centre `c`; nullopt at or above the horizon.
std::optional<Eigen::Vector3d> OnGround(const Eigen::Matrix3d& minv, const Eigen::Vector3d& c,
                                        const Eigen::Vector2d& px) {
  const Eigen::Vector3d d = minv * Eigen::Vector3d(px.x(), px.y(), 1);
  if (!(d.z() < 0)) return std::nullopt;
  return c + (-c.z() / d.z()) * d;
}

// Head-row residuals (predicted - observed) / box height, for a model
// camera; kInvalidResidual where the foot is above the horizon.
std::vector<double> HeadResiduals(const Matrix34d& p, const std::vector<Pole>& poles,
                                  double person_height_m) {
  std::vector<double> r(poles.size(), kInvalidResidual);
  const Eigen::Matrix3d minv = p.leftCols<3>().inverse();
  const Eigen::Vector3d c = -minv * p.col(3);
  for (size_t i = 0; i < poles.size(); ++i) {
    const std::optional<Eigen::Vector3d> g = OnGround(minv, c, poles[i].foot);
    if (!g) continue;
    const Eigen::Vector3d x = p.leftCols<3>() * (*g + Eigen::Vector3d(0, 0, person_height_m)) + p.col(3);
    if (!(x.z() > 0)) continue;
    r[i] = (x.y() / x.z() - poles[i].head.y()) / poles[i].height_px;
  }
  return r;
}

// Person heights measured with the model camera (NaN where impossible).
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

namespace {

absl::StatusOr<SelfCalibrationResult> Calibrate(const std::vector<Pole>& poles, int image_width,
                                                int image_height,
                                                const SelfCalibrationOptions& options) {
  MOANA_RETURN_IF_ERROR(options.Validate());
  if (image_width <= 0 || image_height <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("self-calibration needs the image size, got ", image_width, "x", image_height));
  }
  const double cx = 0.5 * image_width, cy = 0.5 * image_height;
  if (static_cast<int>(poles.size()) < options.min_boxes) {
    return absl::FailedPreconditionError(absl::StrCat("self-calibration needs >= ", options.min_boxes,
                                                      " usable person boxes, got ", poles.size()));
  }

  // 1. Horizon points from pairs of poles.
  common::Rng rng(options.seed);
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
  double slope = 0;
  if (options.estimate_roll) {
    std::vector<double> slopes;
    for (int k = 0; k < 20000; ++k) {
      const auto& a = horizon_pts[rng.Next() % horizon_pts.size()];
      const auto& b = horizon_pts[rng.Next() % horizon_pts.size()];
      if (std::abs(a.x() - b.x()) < 0.25 * image_width) continue;
      slopes.push_back((a.y() - b.y()) / (a.x() - b.x()));
    }
    if (slopes.size() > 50) slope = Median(slopes);
  }
  std::vector<double> offsets;
  for (const auto& p : horizon_pts) offsets.push_back(p.y() - slope * (p.x() - cx));
  const double v0 = Median(offsets);

  // 2-3. Grid over f: tilt and roll from the horizon, height from the
  // median measured height.
  const double dist = (cy - v0) / std::sqrt(1 + slope * slope);  // > 0: horizon above centre
  double f_min = 0.5 * image_width / std::tan(0.5 * options.max_fov_deg * kPi / 180);
  double f_max = 0.5 * image_width / std::tan(0.5 * options.min_fov_deg * kPi / 180);
  if (options.focal_px > 0) f_min = f_max = options.focal_px;
  Params best{0, 0, 0, 0};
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
      std::vector<double> r = HeadResiduals(ProjectionOf(x, cx, cy), poles, options.person_height_m);
      for (double& v : r) v = std::abs(v);
      const double cost = Median(r);
      if (cost < best_cost) {
        best_cost = cost;
        best = x;
      }
    }
  }
  if (!std::isfinite(best_cost)) {
    return absl::FailedPreconditionError("self-calibration: no camera explains the boxes");
  }

  // 4. Levenberg-Marquardt on the inliers, re-selecting inliers per round.
  // Free parameters: log f (unless given), tilt, log height, roll (optional).
  std::vector<int> active;
  if (!(options.focal_px > 0)) active.push_back(0);
  active.push_back(1);
  active.push_back(2);
  if (options.estimate_roll) active.push_back(3);
  const int num_params = static_cast<int>(active.size());
  auto as_array = [](const Params& x) { return Eigen::Vector4d(x.log_f, x.tilt, x.log_h, x.roll); };
  Params base = best;
  auto to_vec = [&](const Params& x) {
    const Eigen::Vector4d a = as_array(x);
    Eigen::VectorXd v(num_params);
    for (int k = 0; k < num_params; ++k) v(k) = a(active[k]);
    return v;
  };
  auto from_vec = [&](const Eigen::VectorXd& v) {
    Eigen::Vector4d a = as_array(base);
    for (int k = 0; k < num_params; ++k) a(active[k]) = v(k);
    return Params{a(0), a(1), a(3), a(2)};
  };
  std::vector<bool> inlier(n, true);
  std::vector<double> weight(n, 1.0);
  const double f_prior =
      0.5 * image_width / std::tan(0.5 * options.focal_prior_fov_deg * kPi / 180);
  const double prior_sigma = options.focal_prior_sigma_log;
  double data_scale = 1.0;
  auto residual_vec = [&](const Params& x) {
    const std::vector<double> r = HeadResiduals(ProjectionOf(x, cx, cy), poles, options.person_height_m);
    std::vector<double> out;
    for (size_t i = 0; i < n; ++i)
      if (inlier[i]) out.push_back(std::sqrt(weight[i]) * r[i]);
    // Keep f inside the searched range: a soft wall, zero inside.
    const double lf = std::exp(x.log_f);
    const double wall = lf > f_max ? std::log(lf / f_max) : lf < f_min ? std::log(f_min / lf) : 0.0;
    out.push_back(10.0 * std::sqrt(static_cast<double>(out.size())) * wall);
    // Prior on log f (see SelfCalibrationOptions): worth the whole data
    // term's residual energy at one sigma.
    if (prior_sigma > 0 && !(options.focal_px > 0)) {
      out.push_back(std::sqrt(static_cast<double>(out.size())) * data_scale *
                    (x.log_f - std::log(f_prior)) / prior_sigma);
    }
    return Eigen::Map<const Eigen::VectorXd>(out.data(), out.size()).eval();
  };
  // Iteratively reweighted Levenberg-Marquardt (Cauchy weights with a MAD
  // scale); gross outliers (beyond mad_factor) get weight zero.
  Params x = best;
  for (int round = 0; round < 8; ++round) {
    const std::vector<double> r = HeadResiduals(ProjectionOf(x, cx, cy), poles, options.person_height_m);
    const double med = Median(r);
    std::vector<double> dev;
    for (double v : r) dev.push_back(std::abs(v - med));
    const double scale = std::max(1.4826 * Median(dev), 0.25 * options.min_inlier_residual);
    const double tol = std::max(options.mad_factor * scale, options.min_inlier_residual);
    data_scale = std::max(1.4826 * Median(dev), 1e-9);
    int count = 0;
    for (size_t i = 0; i < n; ++i) {
      inlier[i] = std::abs(r[i] - med) < tol && r[i] != kInvalidResidual;
      const double z = r[i] / scale;
      weight[i] = 1.0 / (1.0 + z * z);
      count += inlier[i];
    }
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

  SelfCalibrationResult out;
  out.focal_px = std::exp(x.log_f);
  out.tilt_rad = x.tilt;
  out.roll_rad = x.roll;
  out.camera_height_m = std::exp(x.log_h);
  out.num_boxes = static_cast<int>(n);
  out.projection = ProjectionOf(x, cx, cy);
  const Eigen::Vector3d h = HorizonOf(out.projection);
  out.horizon_row_px = std::abs(h.y()) > 1e-12 ? -(h.x() * cx + h.z()) / h.y() : v0;
  {
    const std::vector<double> r = HeadResiduals(out.projection, poles, options.person_height_m);
    std::vector<double> a;
    for (size_t i = 0; i < n; ++i)
      if (inlier[i]) a.push_back(std::abs(r[i]));
    out.num_inliers = static_cast<int>(a.size());
    out.median_abs_residual = Median(a);
  }
  if (!(out.tilt_rad > -kPi / 2 && out.tilt_rad < kPi / 2) || !(out.camera_height_m > 0)) {
    return absl::FailedPreconditionError("self-calibration diverged");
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
                     b.height});
  }
  return Calibrate(poles, image_width, image_height, options);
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
  for (const PoleSample& s : samples) {
    const double h = s.height_px();
    if (!(s.score >= median) || !(h > 2) || !s.head.allFinite() || !s.foot.allFinite()) continue;
    poles.push_back({s.head, s.foot, h});
  }
  return Calibrate(poles, image_width, image_height, options);
}

absl::StatusOr<std::unique_ptr<Camera>> SelfCalibrate(const std::vector<Box>& person_boxes,
                                                      int image_width, int image_height,
                                                      const SelfCalibrationOptions& options) {
  MOANA_ASSIGN_OR_RETURN(SelfCalibrationResult r,
                         SelfCalibrateDetailed(person_boxes, image_width, image_height, options));
  return std::move(r.camera);
}

}  // namespace moana::core
