// Tests of core/geometry/pole_collector: foreground axes of drawn leaning
// people against a textured background, box poles without frames, and the
// saved state.
#include "core/geometry/pole_collector.h"

#include <cmath>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "opencv2/imgproc.hpp"
#include "tests/testing/status_matchers.h"

namespace moana::core {
namespace {

using ::moana::testing::StatusIs;
using ::testing::HasSubstr;
constexpr double kDeg = 3.14159265358979323846 / 180;
constexpr int kW = 320, kH = 240;

cv::Mat Background() {
  cv::Mat small(kH / 8, kW / 8, CV_8UC3);
  cv::RNG(5).fill(small, cv::RNG::UNIFORM, 60, 200);
  cv::Mat big;
  cv::resize(small, big, cv::Size(kW, kH), 0, 0, cv::INTER_CUBIC);
  return big;
}

// A dark person 80 px tall leaning by `lean_rad` (foot below, head moved
// sideways), foot at (x, 200); returns its bounding box.
Box DrawPerson(cv::Mat& img, double x, double lean_rad) {
  const double height = 80, half_w = 9;
  const cv::Point2d foot(x, 200), head(x + height * std::tan(lean_rad), 200 - height);
  std::vector<cv::Point> quad = {cv::Point(std::lround(head.x - half_w), std::lround(head.y)),
                                 cv::Point(std::lround(head.x + half_w), std::lround(head.y)),
                                 cv::Point(std::lround(foot.x + half_w), std::lround(foot.y)),
                                 cv::Point(std::lround(foot.x - half_w), std::lround(foot.y))};
  cv::fillConvexPoly(img, quad, cv::Scalar(20, 20, 20));
  const double left = std::min(head.x, foot.x) - half_w, right = std::max(head.x, foot.x) + half_w;
  return Box{left, head.y, right - left, height};
}

TEST(PoleCollectorTest, ForegroundAxisMeasuresTheLean) {
  const cv::Mat background = Background();
  PoleCollector collector(kW, kH, PoleCollectorOptions{});
  const double lean = 6 * kDeg;
  for (int f = 1; f <= 60; ++f) {
    cv::Mat frame = background.clone();
    std::vector<Detection> dets;
    if (f > 30) dets.push_back({DrawPerson(frame, 60 + 3.0 * (f - 30), lean), 1.0, -1});
    collector.Add(f, &frame, dets, {7});
  }
  int foreground = 0;
  for (const PoleSample& s : collector.samples()) {
    EXPECT_EQ(s.track_id, 7);
    if (!s.from_foreground) continue;
    ++foreground;
    const Eigen::Vector2d d = s.foot - s.head;
    EXPECT_NEAR(std::atan2(-d.x(), d.y()), lean, 1.0 * kDeg);
    EXPECT_NEAR(d.norm(), 80 / std::cos(lean), 4);
  }
  EXPECT_GE(foreground, 25);
}

TEST(PoleCollectorTest, WithoutFramesPolesAreBoxCentreLines) {
  PoleCollector collector(kW, kH, PoleCollectorOptions{});
  collector.Add(1, nullptr, {{Box{100, 50, 20, 60}, 3.0, -1}}, {});
  ASSERT_EQ(collector.samples().size(), 1u);
  const PoleSample& s = collector.samples()[0];
  EXPECT_FALSE(s.from_foreground);
  EXPECT_EQ(s.head, Eigen::Vector2d(110, 50));
  EXPECT_EQ(s.foot, Eigen::Vector2d(110, 110));
  EXPECT_EQ(s.score, 3.0);
}

TEST(PoleCollectorTest, SkipsOccludedCutAndNonFiniteBoxes) {
  PoleCollector collector(kW, kH, PoleCollectorOptions{});
  collector.Add(1, nullptr,
                {{Box{100, 50, 20, 60}, 1, -1},           // overlaps the next one
                 {Box{110, 60, 20, 60}, 1, -1},
                 {Box{0, 50, 20, 60}, 1, -1},             // cut by the border
                 {Box{NAN, 50, 20, 60}, 1, -1},           // not finite
                 {Box{200, 50, 20, 10}, 1, -1},           // too small
                 {Box{250, 100, 20, 60}, 1, -1}},         // usable
                {});
  ASSERT_EQ(collector.samples().size(), 1u);
  EXPECT_EQ(collector.samples()[0].box.left, 250);
}

TEST(PoleCollectorTest, SavedStateLoadsBackAndBadBytesAreRefused) {
  PoleCollector a(kW, kH, PoleCollectorOptions{});
  a.Add(3, nullptr, {{Box{100, 50, 20, 60}, 2.5, -1}, {Box{200, 40, 24, 70}, 1.5, -1}}, {4, 9});
  const std::string saved = a.Save();
  PoleCollector b(kW, kH, PoleCollectorOptions{});
  ASSERT_OK(b.Load(saved));
  ASSERT_EQ(b.samples().size(), 2u);
  EXPECT_EQ(b.frames_seen(), 1);
  EXPECT_EQ(b.samples()[1].track_id, 9);
  EXPECT_EQ(b.samples()[1].box, (Box{200, 40, 24, 70}));
  EXPECT_EQ(b.Save(), saved);
  EXPECT_THAT(b.Load(saved.substr(0, saved.size() - 3)),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("truncated")));
  EXPECT_THAT(b.Load("nonsense"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("not a pole collector")));
  PoleCollector other_size(640, 480, PoleCollectorOptions{});
  EXPECT_THAT(other_size.Load(saved),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("image size")));
}

}  // namespace
}  // namespace moana::core
