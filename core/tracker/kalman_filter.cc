#include "core/tracker/kalman_filter.h"

#include "Eigen/Cholesky"
#include "absl/strings/str_cat.h"

namespace moana::core {
namespace {

using Matrix46 = Eigen::Matrix<double, 4, 6>;
using Matrix4 = Eigen::Matrix<double, 4, 4>;

Matrix46 MeasurementMatrix() {
  Matrix46 h = Matrix46::Zero();
  h(0, 0) = 1;
  h(1, 1) = 1;
  h(2, 4) = 1;
  h(3, 5) = 1;
  return h;
}

}  // namespace

absl::Status KalmanOptions::Validate() const {
  const std::pair<const char*, double> fields[] = {
      {"acceleration_sigma", acceleration_sigma}, {"size_sigma", size_sigma},
      {"width_sigma", width_sigma}, {"height_sigma", height_sigma},
      {"initial_velocity_sigma", initial_velocity_sigma}};
  for (const auto& [name, value] : fields) {
    if (!(value > 0)) {
      return absl::InvalidArgumentError(absl::StrCat("kalman.", name, " must be > 0, got ", value));
    }
  }
  return absl::OkStatus();
}

KalmanMeasurementNoise GroundKalmanFilter::IsotropicNoise(double position_sigma_m) const {
  KalmanMeasurementNoise r = KalmanMeasurementNoise::Zero();
  r(0, 0) = r(1, 1) = position_sigma_m * position_sigma_m;
  r(2, 2) = options_.width_sigma * options_.width_sigma;
  r(3, 3) = options_.height_sigma * options_.height_sigma;
  return r;
}

void GroundKalmanFilter::Initialize(const KalmanMeasurement& z, double position_sigma_m) {
  Initialize(z, IsotropicNoise(position_sigma_m));
}

void GroundKalmanFilter::Initialize(const KalmanMeasurement& z, const KalmanMeasurementNoise& r) {
  x_ << z(0), z(1), 0, 0, z(2), z(3);
  p_ = KalmanCovariance::Zero();
  const double pv = options_.initial_velocity_sigma * options_.initial_velocity_sigma;
  // The measured components start with the measurement's own covariance
  // (state order X, Y, VX, VY, W, H; measurement order X, Y, W, H).
  const int index[4] = {0, 1, 4, 5};
  for (int a = 0; a < 4; ++a) {
    for (int b = 0; b < 4; ++b) p_(index[a], index[b]) = r(a, b);
  }
  p_(2, 2) = p_(3, 3) = pv;
}

void GroundKalmanFilter::Predict(double dt_s) {
  if (dt_s <= 0) return;
  KalmanCovariance f = KalmanCovariance::Identity();
  f(0, 2) = dt_s;
  f(1, 3) = dt_s;
  // Discrete white-noise acceleration model per axis.
  const double q = options_.acceleration_sigma * options_.acceleration_sigma;
  const double dt2 = dt_s * dt_s, dt3 = dt2 * dt_s, dt4 = dt3 * dt_s;
  KalmanCovariance qm = KalmanCovariance::Zero();
  for (int axis = 0; axis < 2; ++axis) {
    qm(axis, axis) = q * dt4 / 4;
    qm(axis, axis + 2) = qm(axis + 2, axis) = q * dt3 / 2;
    qm(axis + 2, axis + 2) = q * dt2;
  }
  const double s = options_.size_sigma * options_.size_sigma * dt_s;
  qm(4, 4) = qm(5, 5) = s;
  x_ = f * x_;
  p_ = f * p_ * f.transpose() + qm;
}

KalmanState GroundKalmanFilter::PredictedState(double dt_s) const {
  KalmanState x = x_;
  if (dt_s > 0) {
    x(0) += dt_s * x(2);
    x(1) += dt_s * x(3);
  }
  return x;
}

void GroundKalmanFilter::Update(const KalmanMeasurement& z, double position_sigma_m) {
  Update(z, IsotropicNoise(position_sigma_m));
}

void GroundKalmanFilter::Update(const KalmanMeasurement& z, const KalmanMeasurementNoise& r) {
  const Matrix46 h = MeasurementMatrix();
  const Matrix4 s = h * p_ * h.transpose() + r;
  const Eigen::Matrix<double, 6, 4> k = p_ * h.transpose() * s.ldlt().solve(Matrix4::Identity());
  x_ += k * (z - h * x_);
  // Joseph form keeps the covariance symmetric positive semi-definite.
  const KalmanCovariance ikh = KalmanCovariance::Identity() - k * h;
  p_ = ikh * p_ * ikh.transpose() + k * r * k.transpose();
}

}  // namespace moana::core
