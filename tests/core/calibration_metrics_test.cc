// Tests of core/eval/calibration_metrics: the pinhole decomposition recovers
// a known projection, the rigid fit is exact, and a camera compared with
// itself (or a rotated copy of its world) has no ground error.
#include "core/eval/calibration_metrics.h"

#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "core/geometry/self_calibration.h"
#include "tests/testing/status_matchers.h"

namespace moana::core::eval {
namespace {

constexpr double kDeg = 3.14159265358979323846 / 180;

TEST(CalibrationMetricsTest, PinholeOfAProjectionCameraIsItsOwnParameters) {
  const auto p = SelfCalibrationProjection(1150, 17 * kDeg, -3 * kDeg, 7.0, 384, 288);
  ASSERT_OK_AND_ASSIGN(auto cam, MakeProjectionCamera(p, 768, 576));
  ASSERT_OK_AND_ASSIGN(PinholeParameters q, ApproximatePinhole(*cam));
  EXPECT_NEAR(q.focal_px, 1150, 1e-4);
  EXPECT_NEAR(q.tilt_rad, 17 * kDeg, 1e-7);
  EXPECT_NEAR(std::abs(q.roll_rad), 3 * kDeg, 1e-7);
  EXPECT_NEAR(q.camera_height_m, 7.0, 1e-9);
  EXPECT_NEAR((q.principal_point - Eigen::Vector2d(384, 288)).norm(), 0, 1e-4);
  EXPECT_LT(q.rms_fit_px, 1e-6);
}

TEST(CalibrationMetricsTest, RigidFitIsExact) {
  const double a = 0.7;
  Eigen::Matrix2d r0;
  r0 << std::cos(a), -std::sin(a), std::sin(a), std::cos(a);
  const Eigen::Vector2d t0(3, -2);
  std::vector<Eigen::Vector2d> from = {{0, 0}, {1, 0}, {0, 2}, {5, 5}}, to;
  for (const auto& p : from) to.push_back(r0 * p + t0);
  Eigen::Matrix2d r;
  Eigen::Vector2d t;
  FitRigid2d(from, to, &r, &t);
  EXPECT_LT((r - r0).norm(), 1e-12);
  EXPECT_LT((t - t0).norm(), 1e-12);
}

TEST(CalibrationMetricsTest, GroundErrorIsZeroForTheSameCameraAndGrowsWithAWrongOne) {
  const auto p = SelfCalibrationProjection(1000, 20 * kDeg, 0, 6.0, 384, 288);
  ASSERT_OK_AND_ASSIGN(auto truth, MakeProjectionCamera(p, 768, 576));
  std::vector<MotRow> gt;
  for (int f = 1; f <= 5; ++f) {
    for (int k = 0; k < 4; ++k) {
      MotRow r;
      r.frame = f;
      r.id = k + 1;
      r.box = Box{100.0 + 120 * k, 150.0 + 20 * f, 30, 80};
      gt.push_back(r);
    }
  }
  ASSERT_OK_AND_ASSIGN(GroundComparison same, CompareOnGround(*truth, *truth, gt));
  EXPECT_EQ(same.num_points, 20);
  EXPECT_NEAR(same.aligned_median_m, 0, 1e-9);
  EXPECT_NEAR(same.distance_median_abs_m, 0, 1e-9);
  const auto q = SelfCalibrationProjection(1000, 24 * kDeg, 0, 6.0, 384, 288);
  ASSERT_OK_AND_ASSIGN(auto wrong, MakeProjectionCamera(q, 768, 576));
  ASSERT_OK_AND_ASSIGN(GroundComparison w, CompareOnGround(*wrong, *truth, gt));
  EXPECT_GT(w.aligned_median_m, 0.1);
  EXPECT_GT(w.distance_median_rel, 0.02);
}

}  // namespace
}  // namespace moana::core::eval
