#include "core/tracker/kalman_filter.h"

#include <gtest/gtest.h>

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

TEST(KalmanFilterTest, OptionsValidateNamesTheField) {
  KalmanOptions o;
  o.acceleration_sigma = 0;
  EXPECT_NE(std::string(o.Validate().message()).find("acceleration_sigma"), std::string::npos);
  EXPECT_TRUE(KalmanOptions().Validate().ok());
}

TEST(PropertyModelTest, AcceptsEverythingUntilTrained) {
  PropertyModel m;
  EXPECT_TRUE(m.AcceptsSize(5.0, 0.1));
  EXPECT_TRUE(m.AcceptsSpeed(50));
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
  EXPECT_TRUE(m.AcceptsSpeed(1.1));
  EXPECT_FALSE(m.AcceptsSpeed(5.0));
}

TEST(RunningStatTest, MatchesClosedFormMeanAndVariance) {
  RunningStat s;
  for (double x : {2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0}) s.Add(x);
  EXPECT_DOUBLE_EQ(s.mean(), 5.0);
  EXPECT_NEAR(s.variance(), 32.0 / 7.0, 1e-12);  // sample variance
}

}  // namespace
}  // namespace moana::core
