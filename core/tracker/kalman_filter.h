// Constant-velocity Kalman filter on the ground plane (paper section III-A):
// state (X, Y, VX, VY, W, H) in metres and metres per second, measurement
// (X, Y, W, H). The time step comes from timestamps, so dropped frames and
// irregular rates are handled.
//
//   GroundKalmanFilter kf(options);
//   kf.Initialize(measurement, position_sigma_m);
//   kf.Predict(dt_s);
//   kf.Update(measurement, position_sigma_m);
#ifndef MOANA_CORE_TRACKER_KALMAN_FILTER_H_
#define MOANA_CORE_TRACKER_KALMAN_FILTER_H_

#include "Eigen/Core"
#include "absl/status/status.h"

namespace moana::core {

using KalmanState = Eigen::Matrix<double, 6, 1>;       // X, Y, VX, VY, W, H
using KalmanCovariance = Eigen::Matrix<double, 6, 6>;
using KalmanMeasurement = Eigen::Matrix<double, 4, 1>; // X, Y, W, H
using KalmanMeasurementNoise = Eigen::Matrix<double, 4, 4>;  // covariance of X, Y, W, H

struct KalmanOptions {
  // Standard deviation of the unmodelled acceleration (m/s^2).
  double acceleration_sigma = 1.5;
  // Random-walk rate of the box size (m per sqrt(s)).
  double size_sigma = 0.05;
  // Measurement noise of W and H (m). The position noise is given per
  // measurement, since it grows with depth.
  double width_sigma = 0.08;
  double height_sigma = 0.10;
  // Initial velocity uncertainty (m/s).
  double initial_velocity_sigma = 1.5;

  // INVALID_ARGUMENT naming the field when a value is not positive.
  absl::Status Validate() const;
};

class GroundKalmanFilter {
 public:
  GroundKalmanFilter() = default;
  explicit GroundKalmanFilter(const KalmanOptions& options) : options_(options) {}

  // Isotropic position noise position_sigma_m, W and H noise from the options.
  void Initialize(const KalmanMeasurement& z, double position_sigma_m);
  // A full measurement covariance (symmetric positive definite), e.g. pixel
  // noise pushed through the camera (MeasureBoxCovariance): anisotropic on
  // the ground and correlated with H.
  void Initialize(const KalmanMeasurement& z, const KalmanMeasurementNoise& r);
  // Advances the state by dt_s >= 0 seconds.
  void Predict(double dt_s);
  void Update(const KalmanMeasurement& z, double position_sigma_m);
  void Update(const KalmanMeasurement& z, const KalmanMeasurementNoise& r);

  // The measurement noise the isotropic overloads use.
  KalmanMeasurementNoise IsotropicNoise(double position_sigma_m) const;

  // The state after `dt_s` more seconds, without changing the filter.
  KalmanState PredictedState(double dt_s) const;

  const KalmanState& state() const { return x_; }
  const KalmanCovariance& covariance() const { return p_; }
  void set_state(const KalmanState& x, const KalmanCovariance& p) { x_ = x; p_ = p; }

 private:
  KalmanOptions options_;
  KalmanState x_ = KalmanState::Zero();
  KalmanCovariance p_ = KalmanCovariance::Identity();
};

}  // namespace moana::core

#endif  // MOANA_CORE_TRACKER_KALMAN_FILTER_H_
