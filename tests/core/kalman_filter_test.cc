#include "core/tracker/kalman_filter.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/common/random.h"
#include "core/tracker/property_model.h"

namespace moana::core {
namespace {

KalmanMeasurement Meas(double x, double y, double w = 0.5, double h = 1.7) {
  KalmanMeasurement z;
  z << x, y, w, h;
  return z;
}

TEST(KalmanFilterTest, LearnsConstantVelocityFromPositions) {
  GroundKalmanFilter kf;
  kf.Initialize(Meas(0, 0), 0.1);
  const double dt = 0.1;
  for (int k = 1; k <= 50; ++k) {
    kf.Predict(dt);
    kf.Update(Meas(1.2 * k * dt, -0.5 * k * dt), 0.1);
  }
  EXPECT_NEAR(kf.state()(2), 1.2, 0.05);
  EXPECT_NEAR(kf.state()(3), -0.5, 0.05);
  const KalmanState ahead = kf.PredictedState(2.0);
  EXPECT_NEAR(ahead(0), 1.2 * 5.0 + 2.4, 0.15);
}

TEST(KalmanFilterTest, TimeStepComesFromTheCaller) {
  // Two filters see the same walk, one at 10 Hz, one with every other frame
  // dropped (dt = 0.2): both end at the same velocity.
  GroundKalmanFilter a, b;
  a.Initialize(Meas(0, 0), 0.05);
  b.Initialize(Meas(0, 0), 0.05);
  for (int k = 1; k <= 40; ++k) {
    a.Predict(0.1);
    a.Update(Meas(k * 0.1, 0), 0.05);
    if (k % 2 == 0) {
      b.Predict(0.2);
      b.Update(Meas(k * 0.1, 0), 0.05);
    }
  }
  EXPECT_NEAR(a.state()(2), 1.0, 0.03);
  EXPECT_NEAR(b.state()(2), 1.0, 0.03);
}

TEST(KalmanFilterTest, UncertaintyGrowsWithoutMeasurementsAndShrinksWithThem) {
  GroundKalmanFilter kf;
  kf.Initialize(Meas(3, 4), 0.2);
  const double p0 = kf.covariance()(0, 0);
  kf.Predict(1.0);
  const double p1 = kf.covariance()(0, 0);
  EXPECT_GT(p1, p0);
  kf.Update(Meas(3, 4), 0.2);
  EXPECT_LT(kf.covariance()(0, 0), p1);
  // Symmetric.
  EXPECT_NEAR((kf.covariance() - kf.covariance().transpose()).norm(), 0, 1e-12);
}

TEST(KalmanFilterTest, FullMeasurementNoiseWeighsEachDirectionByItsOwnVariance) {
  // Noise 1 m along X (the line of sight), 5 cm along Y: a measurement off
  // by 1 m in both moves X a little and pulls Y most of the way.
  KalmanMeasurementNoise r = KalmanMeasurementNoise::Zero();
  r(0, 0) = 1.0;
  r(1, 1) = 0.05 * 0.05;
  r(2, 2) = r(3, 3) = 0.01;
  GroundKalmanFilter kf;
  kf.Initialize(Meas(0, 0), r);
  EXPECT_DOUBLE_EQ(kf.covariance()(0, 0), 1.0);
  EXPECT_DOUBLE_EQ(kf.covariance()(1, 1), 0.05 * 0.05);
  for (int k = 0; k < 10; ++k) {  // settle, standing at (0, 0)
    kf.Predict(0.2);
    kf.Update(Meas(0, 0), r);
  }
  kf.Predict(0.2);
  kf.Update(Meas(1, 1), r);
  EXPECT_LT(kf.state()(0), 0.4);
  EXPECT_GT(kf.state()(1), 0.7);
  EXPECT_GT(kf.state()(1), 2 * kf.state()(0));
  // The isotropic overload is the full one with IsotropicNoise.
  GroundKalmanFilter a, b;
  a.Initialize(Meas(1, 2), 0.3);
  b.Initialize(Meas(1, 2), a.IsotropicNoise(0.3));
  a.Predict(0.1);
  b.Predict(0.1);
  a.Update(Meas(1.1, 2.2), 0.3);
  b.Update(Meas(1.1, 2.2), b.IsotropicNoise(0.3));
  EXPECT_EQ(a.state(), b.state());
  EXPECT_EQ(a.covariance(), b.covariance());
}

TEST(KalmanFilterTest, CorrelatedHeightNoiseCorrectsPosition) {
  // When the measured height H moves with the measured Y (a foot placed too
  // far makes the person look taller), a measurement 1 m too far that also
  // looks too tall is mostly noise, one that looks too short is mostly
  // motion. Without the correlation both move Y the same.
  KalmanMeasurementNoise r = KalmanMeasurementNoise::Zero();
  r(0, 0) = 0.01;
  r(1, 1) = 1.0;
  r(2, 2) = 0.01;
  r(3, 3) = 0.04;
  r(1, 3) = r(3, 1) = 0.9 * std::sqrt(1.0 * 0.04);
  KalmanMeasurementNoise uncorrelated = r;
  uncorrelated(1, 3) = uncorrelated(3, 1) = 0;
  auto y_after = [](const KalmanMeasurementNoise& noise, double measured_h) {
    GroundKalmanFilter kf;
    kf.Initialize(Meas(0, 0), noise);
    for (int k = 0; k < 20; ++k) {  // learn H = 1.7, standing at (0, 0)
      kf.Predict(0.2);
      kf.Update(Meas(0, 0), noise);
    }
    kf.Predict(0.2);
    kf.Update(Meas(0, 1, 0.5, measured_h), noise);
    return kf.state()(1);
  };
  EXPECT_LT(y_after(r, 1.88), 0.5 * y_after(r, 1.52));
  EXPECT_NEAR(y_after(uncorrelated, 1.88), y_after(uncorrelated, 1.52), 1e-9);
}

TEST(KalmanFilterTest, OptionsValidateNamesTheField) {
  KalmanOptions o;
  o.acceleration_sigma = 0;
  EXPECT_NE(std::string(o.Validate().message()).find("acceleration_sigma"), std::string::npos);
  EXPECT_TRUE(KalmanOptions().Validate().ok());
}

TEST(PropertyModelTest, AcceptsEverythingUntilTrained) {
  PropertyModel m;
  EXPECT_TRUE(m.AcceptsSize(5.0, 0.1));
}

TEST(PropertyModelTest, RejectsThreeSigmaOutliersOnceTrained) {
  PropertyModelOptions o;
  o.min_samples = 20;
  PropertyModel m(o);
  common::Rng rng(3);
  for (int i = 0; i < 500; ++i) {
    m.Learn(1.0 + 0.2 * (rng.Uniform() - 0.5), 0.5 + 0.1 * (rng.Uniform() - 0.5),
            1.75 + 0.2 * (rng.Uniform() - 0.5));
  }
  EXPECT_NEAR(m.height().mean(), 1.75, 0.02);
  EXPECT_TRUE(m.AcceptsSize(0.5, 1.8));
  EXPECT_FALSE(m.AcceptsSize(0.5, 3.0));   // a 3 m "person"
  EXPECT_FALSE(m.AcceptsSize(2.0, 1.75));  // 2 m wide
  // Speed is learned, never a reason to reject (property_model.h).
  EXPECT_NEAR(m.speed().mean(), 1.0, 0.02);
  EXPECT_TRUE(m.AcceptsSize(0.5, 1.75));
}

TEST(RunningStatTest, MatchesClosedFormMeanAndVariance) {
  RunningStat s;
  for (double x : {2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0}) s.Add(x);
  EXPECT_DOUBLE_EQ(s.mean(), 5.0);
  EXPECT_NEAR(s.variance(), 32.0 / 7.0, 1e-12);  // sample variance
}

}  // namespace
}  // namespace moana::core
