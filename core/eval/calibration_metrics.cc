#include "core/eval/calibration_metrics.h"

#include <algorithm>
#include <cmath>
#include <map>

#include "Eigen/Dense"
#include "absl/strings/str_cat.h"

namespace moana::core::eval {
namespace {

using Matrix34d = Eigen::Matrix<double, 3, 4>;

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  const size_t k = std::min(v.size() - 1, static_cast<size_t>(q * (v.size() - 1) + 0.5));
  std::nth_element(v.begin(), v.begin() + k, v.end());
  return v[k];
}

// Similarity transform that centres points and scales their mean distance
// from the centre to sqrt(dim) (Hartley normalisation).
template <int D>
Eigen::Matrix<double, D + 1, D + 1> Normaliser(const std::vector<Eigen::Matrix<double, D, 1>>& pts) {
  Eigen::Matrix<double, D, 1> mean = Eigen::Matrix<double, D, 1>::Zero();
  for (const auto& p : pts) mean += p;
  mean /= static_cast<double>(pts.size());
  double spread = 0;
  for (const auto& p : pts) spread += (p - mean).norm();
  spread /= static_cast<double>(pts.size());
  const double s = spread > 0 ? std::sqrt(static_cast<double>(D)) / spread : 1.0;
  Eigen::Matrix<double, D + 1, D + 1> t = Eigen::Matrix<double, D + 1, D + 1>::Identity();
  t.template topLeftCorner<D, D>() *= s;
  t.template topRightCorner<D, 1>() = -s * mean;
  return t;
}

}  // namespace

absl::StatusOr<PinholeParameters> ApproximatePinhole(const Camera& camera) {
  const int w = camera.image_width(), h = camera.image_height();
  if (w <= 0 || h <= 0) return absl::InvalidArgumentError("camera has no image size");
  std::vector<Eigen::Vector3d> world;
  std::vector<Eigen::Vector2d> pixel;
  constexpr int kGrid = 16;
  for (int i = 0; i < kGrid; ++i) {
    for (int j = 0; j < kGrid; ++j) {
      const Eigen::Vector2d px((i + 0.5) * w / kGrid, (j + 0.5) * h / kGrid);
      const std::optional<Eigen::Vector3d> g = camera.BackProjectToPlane(px, 0);
      if (!g || (*g - camera.Center()).norm() > 500) continue;
      for (double z : {0.0, 1.7}) {
        const Eigen::Vector3d x = *g + Eigen::Vector3d(0, 0, z);
        const std::optional<Eigen::Vector2d> p = camera.Project(x);
        if (!p) continue;
        world.push_back(x);
        pixel.push_back(*p);
      }
    }
  }
  if (world.size() < 12) {
    return absl::InvalidArgumentError(
        absl::StrCat("camera sees too little ground for a pinhole fit (", world.size(), " points)"));
  }
  const Eigen::Matrix4d tw = Normaliser<3>(world);
  const Eigen::Matrix3d tp = Normaliser<2>(pixel);
  Eigen::MatrixXd a(2 * world.size(), 12);
  for (size_t k = 0; k < world.size(); ++k) {
    const Eigen::Vector4d x = tw * world[k].homogeneous();
    const Eigen::Vector3d u = tp * pixel[k].homogeneous();
    a.row(2 * k) << x.transpose(), Eigen::RowVector4d::Zero(), -u.x() * x.transpose();
    a.row(2 * k + 1) << Eigen::RowVector4d::Zero(), x.transpose(), -u.y() * x.transpose();
  }
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(a, Eigen::ComputeFullV);
  const Eigen::VectorXd v = svd.matrixV().col(11);
  Matrix34d pn;
  pn << v.segment<4>(0).transpose(), v.segment<4>(4).transpose(), v.segment<4>(8).transpose();
  Matrix34d p = tp.inverse() * pn * tw;
  Eigen::Matrix3d m = p.leftCols<3>();
  if (m.determinant() < 0) {
    p = -p;
    m = -m;
  }
  if (!(std::abs(m.determinant()) > 0) || !p.allFinite()) {
    return absl::InvalidArgumentError("degenerate pinhole fit");
  }
  // RQ decomposition m = k * r through the QR of the row-flipped transpose.
  Eigen::Matrix3d flip = Eigen::Matrix3d::Zero();
  flip(0, 2) = flip(1, 1) = flip(2, 0) = 1;
  const Eigen::HouseholderQR<Eigen::Matrix3d> qr((flip * m).transpose());
  const Eigen::Matrix3d q = qr.householderQ();
  const Eigen::Matrix3d upper = qr.matrixQR().triangularView<Eigen::Upper>();
  Eigen::Matrix3d k = flip * upper.transpose() * flip;
  Eigen::Matrix3d r = flip * q.transpose();
  for (int i = 0; i < 3; ++i) {
    if (k(i, i) < 0) {
      k.col(i) = -k.col(i);
      r.row(i) = -r.row(i);
    }
  }
  k /= k(2, 2);
  double rms = 0;
  for (size_t i = 0; i < world.size(); ++i) {
    const Eigen::Vector3d x = p * world[i].homogeneous();
    rms += (x.head<2>() / x.z() - pixel[i]).squaredNorm();
  }
  PinholeParameters out;
  out.focal_px = 0.5 * (k(0, 0) + k(1, 1));
  out.principal_point = Eigen::Vector2d(k(0, 2), k(1, 2));
  out.tilt_rad = std::asin(std::clamp(-r(2, 2), -1.0, 1.0));
  // The rotation about the optical axis: the image x axis rises by
  // sin(roll) cos(tilt) out of the horizontal plane.
  out.roll_rad = std::asin(std::clamp(r(0, 2) / std::cos(out.tilt_rad), -1.0, 1.0));
  out.camera_height_m = camera.Center().z();
  out.rms_fit_px = std::sqrt(rms / static_cast<double>(world.size()));
  return out;
}

void FitRigid2d(const std::vector<Eigen::Vector2d>& from, const std::vector<Eigen::Vector2d>& to,
                Eigen::Matrix2d* r, Eigen::Vector2d* t) {
  Eigen::Vector2d mf = Eigen::Vector2d::Zero(), mt = Eigen::Vector2d::Zero();
  for (size_t i = 0; i < from.size(); ++i) mf += from[i], mt += to[i];
  mf /= static_cast<double>(from.size());
  mt /= static_cast<double>(to.size());
  // The best rotation angle has a closed form in 2D.
  double sxx = 0, sxy = 0;
  for (size_t i = 0; i < from.size(); ++i) {
    const Eigen::Vector2d a = from[i] - mf, b = to[i] - mt;
    sxx += a.x() * b.x() + a.y() * b.y();
    sxy += a.x() * b.y() - a.y() * b.x();
  }
  const double angle = std::atan2(sxy, sxx);
  *r << std::cos(angle), -std::sin(angle), std::sin(angle), std::cos(angle);
  *t = mt - *r * mf;
}

absl::StatusOr<GroundComparison> CompareOnGround(const Camera& estimated, const Camera& truth,
                                                 const std::vector<MotRow>& ground_truth) {
  std::vector<Eigen::Vector2d> est, tru;
  std::map<int, std::vector<size_t>> by_frame;
  GroundComparison out;
  const int w = truth.image_width(), h = truth.image_height();
  for (const MotRow& row : ground_truth) {
    if (row.conf == 0) continue;
    const Eigen::Vector2d foot(row.box.foot_x(), row.box.foot_y());
    if (foot.x() < 0 || foot.y() < 0 || (w > 0 && foot.x() > w) || (h > 0 && foot.y() > h)) continue;
    const std::optional<Eigen::Vector3d> t = truth.BackProjectToPlane(foot, 0);
    if (!t) continue;
    const std::optional<Eigen::Vector3d> e = estimated.BackProjectToPlane(foot, 0);
    if (!e) {
      ++out.num_lost;
      continue;
    }
    by_frame[row.frame].push_back(est.size());
    est.push_back(e->head<2>());
    tru.push_back(t->head<2>());
  }
  if (est.size() < 3) {
    return absl::InvalidArgumentError(
        absl::StrCat("only ", est.size(), " ground-truth points are placed by both cameras"));
  }
  Eigen::Matrix2d r;
  Eigen::Vector2d t;
  FitRigid2d(est, tru, &r, &t);
  std::vector<double> residual;
  int beyond = 0;
  for (size_t i = 0; i < est.size(); ++i) {
    residual.push_back((r * est[i] + t - tru[i]).norm());
    beyond += residual.back() > 1.0;
  }
  std::vector<double> abs_err, rel_err;
  for (const auto& [frame, idx] : by_frame) {
    for (size_t a = 0; a < idx.size(); ++a) {
      for (size_t b = a + 1; b < idx.size(); ++b) {
        const double dt = (tru[idx[a]] - tru[idx[b]]).norm();
        const double de = (est[idx[a]] - est[idx[b]]).norm();
        if (!(dt > 0.05)) continue;
        abs_err.push_back(std::abs(de - dt));
        rel_err.push_back(std::abs(de - dt) / dt);
      }
    }
  }
  out.rotation = r;
  out.translation = t;
  out.num_points = static_cast<int>(est.size());
  out.aligned_median_m = Quantile(residual, 0.5);
  out.aligned_p90_m = Quantile(residual, 0.9);
  out.share_beyond_1m = static_cast<double>(beyond) / static_cast<double>(est.size());
  out.num_pairs = static_cast<int>(abs_err.size());
  out.distance_median_abs_m = Quantile(abs_err, 0.5);
  out.distance_median_rel = Quantile(rel_err, 0.5);
  return out;
}

}  // namespace moana::core::eval
