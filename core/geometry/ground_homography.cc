#include "core/geometry/ground_homography.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "Eigen/Dense"
#include "Eigen/Geometry"
#include "absl/strings/str_cat.h"
#include "core/common/median.h"
#include "core/common/random.h"
#include "core/common/status_macros.h"

namespace moana::core {
namespace {

using common::Median;

using Matrix34d = Eigen::Matrix<double, 3, 4>;

// Similarity taking the points to centroid 0 and mean distance sqrt(2).
Eigen::Matrix3d Normaliser(const std::vector<Eigen::Vector2d>& pts) {
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const auto& p : pts) mean += p;
  mean /= static_cast<double>(pts.size());
  double dist = 0;
  for (const auto& p : pts) dist += (p - mean).norm();
  dist /= static_cast<double>(pts.size());
  const double s = dist > 0 ? std::sqrt(2.0) / dist : 1.0;
  Eigen::Matrix3d t;
  t << s, 0, -s * mean.x(), 0, s, -s * mean.y(), 0, 0, 1;
  return t;
}

std::optional<Eigen::Vector2d> Apply(const Eigen::Matrix3d& h, const Eigen::Vector2d& p) {
  const Eigen::Vector3d q = h * Eigen::Vector3d(p.x(), p.y(), 1);
  if (std::abs(q.z()) < 1e-12 * q.norm()) return std::nullopt;
  return Eigen::Vector2d(q.x() / q.z(), q.y() / q.z());
}

double Residual(const Eigen::Matrix3d& h, const Eigen::Vector2d& src, const Eigen::Vector2d& dst) {
  const auto p = Apply(h, src);
  return p ? (*p - dst).norm() : std::numeric_limits<double>::infinity();
}

// Rodrigues: rotation of angle |w| about w.
Eigen::Matrix3d ExpRotation(const Eigen::Vector3d& w) {
  const double a = w.norm();
  if (a < 1e-15) return Eigen::Matrix3d::Identity();
  return Eigen::AngleAxisd(a, w / a).toRotationMatrix();
}

// Refines P = K(f) [R | t] (principal point fixed) by Levenberg-Marquardt on
// the image reprojection error of the ground points. `flip_z` keeps a
// left-handed world's third column negated.
Matrix34d RefineGroundProjection(const Matrix34d& p0, double f0, double cx, double cy,
                                 const std::vector<Eigen::Vector2d>& px,
                                 const std::vector<Eigen::Vector2d>& world, bool flip_z,
                                 double* focal_out) {
  Eigen::Matrix3d k0;
  k0 << f0, 0, cx, 0, f0, cy, 0, 0, 1;
  const Matrix34d rt0 = k0.inverse() * p0;
  Eigen::Matrix3d r0 = rt0.leftCols<3>();
  if (flip_z) r0.col(2) = -r0.col(2);
  const Eigen::Vector3d t0 = rt0.col(3);
  auto build = [&](const Eigen::Matrix<double, 7, 1>& x) {
    Eigen::Matrix3d r = ExpRotation(x.segment<3>(1)) * r0;
    if (flip_z) r.col(2) = -r.col(2);
    const double f = std::exp(x(0));
    Eigen::Matrix3d k;
    k << f, 0, cx, 0, f, cy, 0, 0, 1;
    Matrix34d rt;
    rt.leftCols<3>() = r;
    rt.col(3) = t0 + x.segment<3>(4);
    return Matrix34d(k * rt);
  };
  auto residuals = [&](const Eigen::Matrix<double, 7, 1>& x) {
    const Matrix34d p = build(x);
    Eigen::VectorXd r(2 * px.size());
    for (size_t i = 0; i < px.size(); ++i) {
      const Eigen::Vector3d q = p * Eigen::Vector4d(world[i].x(), world[i].y(), 0, 1);
      if (!(q.z() > 0)) {
        r.segment<2>(2 * i) << 1e3, 1e3;
        continue;
      }
      r(2 * i) = q.x() / q.z() - px[i].x();
      r(2 * i + 1) = q.y() / q.z() - px[i].y();
    }
    return r;
  };
  Eigen::Matrix<double, 7, 1> x = Eigen::Matrix<double, 7, 1>::Zero();
  x(0) = std::log(f0);
  Eigen::VectorXd res = residuals(x);
  double cost = res.squaredNorm();
  double lambda = 1e-3;
  for (int it = 0; it < 200; ++it) {
    Eigen::MatrixXd j(res.size(), 7);
    for (int k = 0; k < 7; ++k) {
      Eigen::Matrix<double, 7, 1> xp = x;
      const double eps = k >= 4 ? 1e-6 * (1 + t0.norm()) : 1e-7;
      xp(k) += eps;
      j.col(k) = (residuals(xp) - res) / eps;
    }
    const Eigen::Matrix<double, 7, 7> jtj = j.transpose() * j;
    const Eigen::Matrix<double, 7, 1> g = j.transpose() * res;
    bool improved = false;
    for (int tries = 0; tries < 12 && !improved; ++tries) {
      Eigen::Matrix<double, 7, 7> a = jtj;
      a.diagonal() += lambda * jtj.diagonal().cwiseMax(1e-12);
      const Eigen::Matrix<double, 7, 1> xn = x + a.ldlt().solve(-g);
      const Eigen::VectorXd rn = residuals(xn);
      const double cn = rn.squaredNorm();
      if (std::isfinite(cn) && cn < cost) {
        const bool tiny = cost - cn < 1e-12 * (1 + cost);
        x = xn, res = rn, cost = cn;
        lambda = std::max(lambda / 3, 1e-12);
        improved = true;
        if (tiny) it = 1000;
      } else {
        lambda *= 4;
      }
    }
    if (!improved) break;
  }
  if (focal_out) *focal_out = std::exp(x(0));
  return build(x);
}

}  // namespace

absl::Status GroundFitOptions::Validate() const {
  if (!(inlier_threshold_m > 0)) {
    return absl::InvalidArgumentError(absl::StrCat("inlier_threshold_m must be > 0, got ",
                                                   inlier_threshold_m));
  }
  if (ransac_iterations < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("ransac_iterations must be >= 1, got ", ransac_iterations));
  }
  return absl::OkStatus();
}

absl::StatusOr<Eigen::Matrix3d> HomographyDlt(const std::vector<Eigen::Vector2d>& src,
                                              const std::vector<Eigen::Vector2d>& dst) {
  if (src.size() != dst.size() || src.size() < 4) {
    return absl::InvalidArgumentError(absl::StrCat("homography needs >= 4 correspondences, got ",
                                                   src.size(), " and ", dst.size()));
  }
  const Eigen::Matrix3d ts = Normaliser(src);
  const Eigen::Matrix3d td = Normaliser(dst);
  Eigen::MatrixXd a(2 * src.size(), 9);
  for (size_t i = 0; i < src.size(); ++i) {
    const Eigen::Vector3d s = ts * Eigen::Vector3d(src[i].x(), src[i].y(), 1);
    const Eigen::Vector3d d = td * Eigen::Vector3d(dst[i].x(), dst[i].y(), 1);
    a.row(2 * i) << 0, 0, 0, -d.z() * s.transpose(), d.y() * s.transpose();
    a.row(2 * i + 1) << d.z() * s.transpose(), 0, 0, 0, -d.x() * s.transpose();
  }
  Eigen::JacobiSVD<Eigen::MatrixXd> svd(a, Eigen::ComputeFullV);
  const Eigen::VectorXd sv = svd.singularValues();
  // Degenerate when the null space is more than one-dimensional.
  if (sv.size() >= 8 && !(sv(7) > 1e-9 * sv(0))) {
    return absl::InvalidArgumentError("degenerate point configuration for a homography");
  }
  const Eigen::VectorXd h = svd.matrixV().col(8);
  Eigen::Matrix3d hn;
  hn << h(0), h(1), h(2), h(3), h(4), h(5), h(6), h(7), h(8);
  Eigen::Matrix3d out = td.inverse() * hn * ts;
  if (std::abs(out.determinant()) < 1e-15 * std::pow(out.norm(), 3)) {
    return absl::InvalidArgumentError("singular homography");
  }
  if (std::abs(out(2, 2)) > 1e-12 * out.norm()) out /= out(2, 2);
  return out;
}

absl::StatusOr<GroundHomographyFit> FitGroundHomography(
    const std::vector<Eigen::Vector2d>& image_px, const std::vector<Eigen::Vector2d>& world_xy_m,
    const GroundFitOptions& options) {
  MOANA_RETURN_IF_ERROR(options.Validate());
  const size_t n = image_px.size();
  if (n != world_xy_m.size()) {
    return absl::InvalidArgumentError(absl::StrCat("ground fit: ", n, " image points but ",
                                                   world_xy_m.size(), " world points"));
  }
  if (n < 8) {
    return absl::InvalidArgumentError(
        absl::StrCat("ground fit needs >= 8 correspondences, got ", n));
  }
  common::Rng rng(options.seed);
  Eigen::Matrix3d best;
  int best_count = -1;
  double best_cost = 0;
  for (int it = 0; it < options.ransac_iterations; ++it) {
    size_t idx[4];
    for (int k = 0; k < 4; ++k) {
      bool again = true;
      while (again) {
        idx[k] = rng.Next() % n;
        again = false;
        for (int j = 0; j < k; ++j) again = again || idx[j] == idx[k];
      }
    }
    std::vector<Eigen::Vector2d> s, d;
    for (size_t k : idx) {
      s.push_back(image_px[k]);
      d.push_back(world_xy_m[k]);
    }
    auto h = HomographyDlt(s, d);
    if (!h.ok()) continue;
    int count = 0;
    double cost = 0;
    for (size_t i = 0; i < n; ++i) {
      const double r = Residual(*h, image_px[i], world_xy_m[i]);
      if (r < options.inlier_threshold_m) {
        ++count;
        cost += r;
      }
    }
    if (count > best_count || (count == best_count && cost < best_cost)) {
      best_count = count;
      best_cost = cost;
      best = *h;
    }
  }
  if (best_count < 8) {
    return absl::InvalidArgumentError(absl::StrCat(
        "ground fit: only ", std::max(best_count, 0), " of ", n, " correspondences agree within ",
        options.inlier_threshold_m, " m"));
  }
  GroundHomographyFit fit;
  fit.image_to_world = best;
  for (int round = 0; round < 3; ++round) {
    std::vector<Eigen::Vector2d> s, d;
    fit.inliers.assign(n, false);
    for (size_t i = 0; i < n; ++i) {
      if (Residual(fit.image_to_world, image_px[i], world_xy_m[i]) < options.inlier_threshold_m) {
        fit.inliers[i] = true;
        s.push_back(image_px[i]);
        d.push_back(world_xy_m[i]);
      }
    }
    if (s.size() < 8) break;
    MOANA_ASSIGN_OR_RETURN(fit.image_to_world, HomographyDlt(s, d));
  }
  std::vector<double> res;
  fit.inliers.assign(n, false);
  for (size_t i = 0; i < n; ++i) {
    const double r = Residual(fit.image_to_world, image_px[i], world_xy_m[i]);
    if (r < options.inlier_threshold_m) {
      fit.inliers[i] = true;
      res.push_back(r);
    }
  }
  fit.num_inliers = static_cast<int>(res.size());
  if (fit.num_inliers < 8) {
    return absl::InvalidArgumentError(
        absl::StrCat("ground fit: only ", fit.num_inliers, " inliers after refinement"));
  }
  fit.median_residual_m = Median(res);
  return fit;
}

absl::StatusOr<Matrix34d> ProjectionFromGroundHomography(
    const Eigen::Matrix3d& world_to_image, double cx, double cy,
    const std::vector<Eigen::Vector2d>& world_xy_in_front, double* focal_px,
    bool* left_handed_world) {
  Eigen::Matrix3d shift;
  shift << 1, 0, -cx, 0, 1, -cy, 0, 0, 1;
  Eigen::Matrix3d h = shift * world_to_image;
  h /= h.norm();
  // With K = diag(f, f, 1): columns c_j = (h0j / f, h1j / f, h2j) must be
  // orthogonal and of equal norm; both are linear in w = 1 / f^2.
  const double a1 = h(0, 0) * h(0, 1) + h(1, 0) * h(1, 1);
  const double b1 = h(2, 0) * h(2, 1);
  const double a2 = h(0, 0) * h(0, 0) + h(1, 0) * h(1, 0) - h(0, 1) * h(0, 1) - h(1, 1) * h(1, 1);
  const double b2 = h(2, 0) * h(2, 0) - h(2, 1) * h(2, 1);
  const double den = a1 * a1 + a2 * a2;
  const double w = den > 0 ? -(a1 * b1 + a2 * b2) / den : 0;
  if (!(w > 0) || !std::isfinite(w)) {
    return absl::InvalidArgumentError(
        "ground homography admits no positive focal length (fronto-parallel or degenerate view)");
  }
  const double f = 1 / std::sqrt(w);
  Eigen::Matrix3d kinv = Eigen::Matrix3d::Identity();
  kinv(0, 0) = kinv(1, 1) = 1 / f;
  Eigen::Matrix3d c = kinv * h;
  double lambda = 2 / (c.col(0).norm() + c.col(1).norm());
  // Sign: the ground points lie in front of the camera.
  int positive = 0;
  for (const auto& p : world_xy_in_front) {
    if ((c.row(2) * Eigen::Vector3d(p.x(), p.y(), 1))(0) > 0) ++positive;
  }
  if (2 * positive < static_cast<int>(world_xy_in_front.size())) lambda = -lambda;
  Eigen::Matrix3d r;
  r.col(0) = lambda * c.col(0);
  r.col(1) = lambda * c.col(1);
  r.col(2) = r.col(0).cross(r.col(1));
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(r, Eigen::ComputeFullU | Eigen::ComputeFullV);
  r = svd.matrixU() * svd.matrixV().transpose();
  const Eigen::Vector3d t = lambda * c.col(2);
  // Z up: the camera is above the ground. A left-handed world X, Y flips Z.
  bool left = false;
  if ((-r.transpose() * t).z() < 0) {
    r.col(2) = -r.col(2);
    left = true;
  }
  Eigen::Matrix3d k = Eigen::Matrix3d::Identity();
  k(0, 0) = k(1, 1) = f;
  k(0, 2) = cx;
  k(1, 2) = cy;
  Matrix34d rt;
  rt.leftCols<3>() = r;
  rt.col(3) = t;
  if (focal_px) *focal_px = f;
  if (left_handed_world) *left_handed_world = left;
  return Matrix34d(k * rt);
}

absl::StatusOr<GroundCameraFit> FitGroundCamera(const std::vector<Eigen::Vector2d>& image_foot_px,
                                                const std::vector<Eigen::Vector2d>& world_xy_m,
                                                int image_width, int image_height,
                                                const GroundFitOptions& options) {
  if (image_width <= 0 || image_height <= 0) {
    return absl::InvalidArgumentError(absl::StrCat("ground fit needs the image size, got ",
                                                   image_width, "x", image_height));
  }
  GroundCameraFit out;
  MOANA_ASSIGN_OR_RETURN(out.homography,
                         FitGroundHomography(image_foot_px, world_xy_m, options));
  std::vector<Eigen::Vector2d> in_front;
  for (size_t i = 0; i < world_xy_m.size(); ++i) {
    if (out.homography.inliers[i]) in_front.push_back(world_xy_m[i]);
  }
  MOANA_ASSIGN_OR_RETURN(
      out.projection,
      ProjectionFromGroundHomography(out.homography.image_to_world.inverse(), 0.5 * image_width,
                                     0.5 * image_height, in_front, &out.focal_px,
                                     &out.left_handed_world));
  {
    std::vector<Eigen::Vector2d> px, w;
    for (size_t i = 0; i < world_xy_m.size(); ++i) {
      if (!out.homography.inliers[i]) continue;
      px.push_back(image_foot_px[i]);
      w.push_back(world_xy_m[i]);
    }
    out.projection = RefineGroundProjection(out.projection, out.focal_px, 0.5 * image_width,
                                            0.5 * image_height, px, w, out.left_handed_world,
                                            &out.focal_px);
    std::vector<double> res;
    for (size_t i = 0; i < px.size(); ++i) {
      const Eigen::Vector3d q = out.projection * Eigen::Vector4d(w[i].x(), w[i].y(), 0, 1);
      res.push_back((q.head<2>() / q.z() - px[i]).norm());
    }
    out.median_reprojection_px = Median(res);
  }
  MOANA_ASSIGN_OR_RETURN(out.camera, MakeProjectionCamera(out.projection, image_width, image_height));
  out.camera_height_m = out.camera->Center().z();
  return out;
}

absl::StatusOr<std::unique_ptr<Camera>> FitCameraFromGroundPoints(
    const std::vector<Eigen::Vector2d>& image_foot_px,
    const std::vector<Eigen::Vector2d>& world_xy_m, int image_width, int image_height) {
  MOANA_ASSIGN_OR_RETURN(GroundCameraFit fit, FitGroundCamera(image_foot_px, world_xy_m, image_width,
                                                              image_height, GroundFitOptions{}));
  return std::move(fit.camera);
}

}  // namespace moana::core
