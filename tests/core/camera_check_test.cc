#include "core/geometry/camera_check.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>

#include "Eigen/Geometry"

#include "tests/testing/status_matchers.h"

namespace moana::core {
namespace {

using ::moana::testing::IsOk;
using ::moana::testing::StatusIs;
using ::testing::HasSubstr;

// A 640x480 camera `height_m` above the origin looking along +Y, tilted down
// by `tilt_deg`; `world_scale` > 1 makes its world units that much larger
// (every person measures 1/world_scale as tall).
std::unique_ptr<Camera> Camera640(double tilt_deg, double height_m, double world_scale = 1) {
  const double f = 700, tilt = tilt_deg * M_PI / 180;
  Eigen::Matrix3d k;
  k << f, 0, 320, 0, f, 240, 0, 0, 1;
  const Eigen::Vector3d forward(0, std::cos(tilt), -std::sin(tilt));
  const Eigen::Vector3d right(1, 0, 0);
  Eigen::Matrix3d r;
  r.row(0) = right.transpose();
  r.row(1) = forward.cross(right).transpose();
  r.row(2) = forward.transpose();
  Eigen::Matrix<double, 3, 4> p;
  p.leftCols<3>() = k * r;
  p.col(3) = -k * r * Eigen::Vector3d(0, 0, height_m);
  p.leftCols<3>() *= world_scale;
  auto cam = MakeProjectionCamera(p, 640, 480);
  EXPECT_THAT(cam, IsOk());
  return std::move(cam).value();
}

// Boxes of 1.75 m people on a grid of ground points in front of `truth`.
std::vector<Box> PeopleSeenBy(const Camera& truth, int n) {
  std::vector<Box> out;
  for (int i = 0; i < n; ++i) {
    const double x = -3 + (i % 7), y = 6 + (i / 7) % 8;
    const Eigen::Vector2d foot = *truth.Project({x, y, 0});
    const Eigen::Vector2d head = *truth.Project({x, y, 1.75});
    const double h = foot.y() - head.y();
    out.push_back({foot.x() - 0.2 * h, head.y(), 0.4 * h, h});
  }
  return out;
}

TEST(CameraCheckTest, TheRightCameraIsUsableAfterTheBoxCount) {
  const auto cam = Camera640(25, 6);
  CameraCheck check;
  const std::vector<Box> boxes = PeopleSeenBy(*cam, 30);
  for (size_t i = 0; i < boxes.size(); ++i) {
    EXPECT_EQ(check.state(), CameraCheck::State::kPending) << i;
    check.Add(*cam, boxes[i]);
  }
  EXPECT_EQ(check.state(), CameraCheck::State::kUsable);
  EXPECT_EQ(check.plausible(), 30);
  EXPECT_THAT(check.reason(), HasSubstr("median measured height 1.75 m"));
}

TEST(CameraCheckTest, ACameraWithTheWrongScaleIsUnusable) {
  const auto truth = Camera640(25, 6);
  const auto wrong = Camera640(25, 6, /*world_scale=*/2.5);  // people measure 0.7 m
  CameraCheck check;
  for (const Box& b : PeopleSeenBy(*truth, 30)) check.Add(*wrong, b);
  EXPECT_EQ(check.state(), CameraCheck::State::kUnusable);
  EXPECT_THAT(check.reason(), HasSubstr("camera unusable"));
}

TEST(CameraCheckTest, ACameraThatPutsFeetAboveTheHorizonIsUnusable) {
  const auto truth = Camera640(25, 6);
  // Looking up at 3 degrees below the horizontal from 0.5 m: most feet of
  // the true camera's view lie above its horizon or measure absurdly.
  const auto wrong = Camera640(3, 0.5);
  CameraCheck check;
  for (const Box& b : PeopleSeenBy(*truth, 30)) check.Add(*wrong, b);
  EXPECT_EQ(check.state(), CameraCheck::State::kUnusable);
  EXPECT_THAT(check.reason(), HasSubstr("above the horizon or behind the camera"));
}

TEST(CameraCheckTest, SaveAndLoadContinueTheSameDecision) {
  const auto cam = Camera640(25, 6);
  const std::vector<Box> boxes = PeopleSeenBy(*cam, 30);
  CameraCheck a, b;
  for (int i = 0; i < 12; ++i) a.Add(*cam, boxes[i]);
  b.Load(a.Save());
  for (int i = 12; i < 30; ++i) {
    a.Add(*cam, boxes[i]);
    b.Add(*cam, boxes[i]);
  }
  EXPECT_EQ(b.state(), a.state());
  EXPECT_EQ(b.reason(), a.reason());
}

TEST(CameraCheckTest, BadOptionsNameTheField) {
  CameraCheckOptions o;
  o.boxes = 0;
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("boxes")));
  o = {};
  o.min_plausible_share = 1.5;
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument,
                                     HasSubstr("min_plausible_share")));
  o = {};
  o.max_median_height_m = 0.5;
  EXPECT_THAT(o.Validate(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("median_height")));
}

}  // namespace
}  // namespace moana::core
