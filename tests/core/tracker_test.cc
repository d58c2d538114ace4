#include "core/tracker/tracker.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <set>

#include "Eigen/Geometry"

#include "tests/testing/status_matchers.h"

namespace moana::core {
namespace {

using ::moana::testing::IsOk;
using ::moana::testing::StatusIs;
using ::testing::HasSubstr;

// A camera 6 m above the ground, looking along +Y, tilted down by 30 degrees.
std::shared_ptr<const Camera> TestCamera() {
  const double f = 700, cx = 320, cy = 240, tilt = 30 * M_PI / 180, height = 6;
  Eigen::Matrix3d k;
  k << f, 0, cx, 0, f, cy, 0, 0, 1;
  // Camera axes in world coordinates: x right, y down, z forward.
  const Eigen::Vector3d forward(0, std::cos(tilt), -std::sin(tilt));
  const Eigen::Vector3d right(1, 0, 0);
  const Eigen::Vector3d down = forward.cross(right);
  Eigen::Matrix3d r;
  r.row(0) = right.transpose();
  r.row(1) = down.transpose();
  r.row(2) = forward.transpose();
  const Eigen::Vector3d centre(0, 0, height);
  Eigen::Matrix<double, 3, 4> p;
  p.leftCols<3>() = k * r;
  p.col(3) = -k * r * centre;
  auto cam = MakeProjectionCamera(p, 640, 480);
  EXPECT_THAT(cam, IsOk());
  return std::shared_ptr<const Camera>(std::move(cam).value());
}

// The box of a 1.7 m x 0.5 m person standing at ground point (x, y).
Box PersonBox(const Camera& cam, double x, double y) {
  const Eigen::Vector2d foot = *cam.Project({x, y, 0});
  const Eigen::Vector2d head = *cam.Project({x, y, 1.7});
  const Eigen::Vector2d side = *cam.Project({x + 0.25, y, 0});
  const double h = foot.y() - head.y();
  const double w = 2 * (side.x() - foot.x());
  return {foot.x() - w / 2, foot.y() - h, w, h};
}

struct Walker {
  double x0, y0, vx, vy;
  int first_frame, last_frame;
  std::set<int> missed;  // frames without a detection
};

// Runs walkers through a motion-only tracker; returns gt index -> set of
// track IDs given to it, and counts points.
struct RunResult {
  std::map<int, std::set<int64_t>> ids_of_walker;
  int points = 0;
  int interpolated = 0;
  int reidentified = 0;
};

RunResult RunWalkers(const std::vector<Walker>& walkers, int frames, TrackerOptions options) {
  options.use_appearance = false;
  auto cam = TestCamera();
  auto tracker = Tracker::Create(options, cam);
  EXPECT_THAT(tracker, IsOk());
  RunResult out;
  for (int f = 1; f <= frames; ++f) {
    FrameInput in;
    in.frame_index = f;
    in.timestamp_s = (f - 1) / options.frame_rate_hz;
    std::vector<int> who;
    for (size_t w = 0; w < walkers.size(); ++w) {
      const Walker& k = walkers[w];
      if (f < k.first_frame || f > k.last_frame || k.missed.count(f)) continue;
      const double t = (f - k.first_frame) / options.frame_rate_hz;
      in.detections.push_back({PersonBox(*cam, k.x0 + k.vx * t, k.y0 + k.vy * t), 50.0});
      who.push_back(static_cast<int>(w));
    }
    auto r = (*tracker)->Step(in);
    EXPECT_THAT(r, IsOk());
    EXPECT_EQ(r->detections.size(), in.detections.size());
    for (size_t j = 0; j < who.size(); ++j) {
      if (r->detections[j].track_id > 0) out.ids_of_walker[who[j]].insert(r->detections[j].track_id);
    }
    out.points += static_cast<int>(r->points.size());
    for (const TrackPoint& p : r->points) out.interpolated += p.interpolated;
    for (const TrackEvent& e : r->events) out.reidentified += e.type == TrackEventType::kReidentified;
  }
  return out;
}

TrackerOptions Options(double fps = 10) {
  TrackerOptions o;
  o.frame_rate_hz = fps;
  return o;
}

TEST(TrackerTest, KeepsOneIdPerWalkerWhenPeopleAreApart) {
  const std::vector<Walker> walkers = {
      {-4, 10, 1.2, 0.0, 1, 60, {}}, {3, 14, -1.0, 0.3, 1, 60, {}}, {0, 8, 0.0, 1.1, 5, 60, {}}};
  const RunResult r = RunWalkers(walkers, 60, Options());
  ASSERT_EQ(r.ids_of_walker.size(), 3u);
  std::set<int64_t> all;
  for (const auto& [w, ids] : r.ids_of_walker) {
    EXPECT_EQ(ids.size(), 1u) << "walker " << w;
    all.insert(ids.begin(), ids.end());
  }
  EXPECT_EQ(all.size(), 3u);
  // Every detection of every walker ends up as a point (tentative starts are
  // back-filled on confirmation).
  EXPECT_EQ(r.points, 60 + 60 + 56);
}

TEST(TrackerTest, ReidentifiesAfterMissedDetectionsAndInterpolatesTheGap) {
  std::set<int> missed;
  for (int f = 20; f < 27; ++f) missed.insert(f);
  const std::vector<Walker> walkers = {{-3, 12, 1.0, 0.0, 1, 50, missed}};
  const RunResult r = RunWalkers(walkers, 50, Options());
  ASSERT_EQ(r.ids_of_walker.at(0).size(), 1u);
  EXPECT_EQ(r.reidentified, 1);
  EXPECT_EQ(r.interpolated, 7);
  EXPECT_EQ(r.points, 50);
}

TEST(TrackerTest, WithoutReidentificationAGapGivesANewId) {
  std::set<int> missed;
  for (int f = 20; f < 27; ++f) missed.insert(f);
  TrackerOptions o = Options();
  o.reidentification = false;
  const RunResult r = RunWalkers({{-3, 12, 1.0, 0.0, 1, 50, missed}}, 50, o);
  EXPECT_EQ(r.ids_of_walker.at(0).size(), 2u);
  EXPECT_EQ(r.interpolated, 0);
}

TEST(TrackerTest, LostTargetIsDeletedAfterMaxLost) {
  std::set<int> missed;
  for (int f = 20; f < 45; ++f) missed.insert(f);  // 2.5 s gap
  TrackerOptions o = Options();
  o.max_lost_s = 1.0;
  const RunResult r = RunWalkers({{-3, 12, 0.5, 0.0, 1, 60, missed}}, 60, o);
  EXPECT_EQ(r.ids_of_walker.at(0).size(), 2u);
  EXPECT_EQ(r.reidentified, 0);
}

TEST(TrackerTest, DropsUnconfirmedOneFrameFalsePositives) {
  TrackerOptions o = Options();
  auto tracker = Tracker::Create(o, TestCamera());
  ASSERT_THAT(tracker, IsOk());
  auto cam = TestCamera();
  int points = 0;
  for (int f = 1; f <= 30; ++f) {
    FrameInput in;
    in.frame_index = f;
    in.timestamp_s = (f - 1) / 10.0;
    // A flicker: a detection at a new place every third frame.
    if (f % 3 == 0) in.detections.push_back({PersonBox(*cam, -5.0 + f * 0.35, 9 + (f % 7)), 20.0});
    auto r = (*tracker)->Step(in);
    ASSERT_THAT(r, IsOk());
    points += static_cast<int>(r->points.size());
  }
  EXPECT_EQ(points, 0);
}

TEST(TrackerTest, RejectsBadInputNamingTheFieldAndKeepsItsState) {
  auto tracker = Tracker::Create(Options(), TestCamera());
  ASSERT_THAT(tracker, IsOk());
  FrameInput ok;
  ok.frame_index = 5;
  ok.timestamp_s = 0.5;
  ok.detections.push_back({{100, 100, 40, 100}, 10});
  ASSERT_THAT((*tracker)->Step(ok), IsOk());

  FrameInput nan = ok;
  nan.frame_index = 6;
  nan.timestamp_s = 0.6;
  nan.detections.push_back({{NAN, 100, 40, 100}, 10});
  EXPECT_THAT((*tracker)->Step(nan),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("detections[1].box")));
  FrameInput negative = nan;
  negative.detections[1].box = {10, 10, -4, 20};
  EXPECT_THAT((*tracker)->Step(negative),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("size")));
  FrameInput back = ok;
  back.frame_index = 6;
  back.timestamp_s = 0.1;
  EXPECT_THAT((*tracker)->Step(back),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("backwards")));
  FrameInput same = ok;
  EXPECT_THAT((*tracker)->Step(same),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("frame_index")));
  cv::Mat gray(10, 10, CV_8UC1);
  FrameInput bad_image = ok;
  bad_image.frame_index = 6;
  bad_image.timestamp_s = 0.6;
  bad_image.image = &gray;
  EXPECT_THAT((*tracker)->Step(bad_image),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("image")));
  // After the errors the stream goes on from where it was.
  FrameInput next = ok;
  next.frame_index = 6;
  next.timestamp_s = 0.6;
  EXPECT_THAT((*tracker)->Step(next), IsOk());
}

TEST(TrackerTest, OptionsValidateNamesTheField) {
  TrackerOptions o;
  EXPECT_THAT(Tracker::Create(o, nullptr),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("frame_rate_hz")));
  o.frame_rate_hz = 10;
  o.tau_p_m = -1;
  EXPECT_THAT(Tracker::Create(o, nullptr),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("tau_p_m")));
  o.tau_p_m = 2;
  o.visibility_threshold = 1.5;
  EXPECT_THAT(Tracker::Create(o, nullptr),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("visibility_threshold")));
}

TEST(TrackerTest, AppearanceMemoryInSecondsBecomesSamples) {
  TrackerOptions o;
  o.frame_rate_hz = 7;
  EXPECT_EQ(o.SamplesPerCell(), 21);
  o.frame_rate_hz = 25;
  EXPECT_EQ(o.SamplesPerCell(), 75);
  o.frame_rate_hz = 1000;
  EXPECT_EQ(o.SamplesPerCell(), 255);
}

TEST(TrackerTest, TracksInTwoDimensionsWithoutACamera) {
  TrackerOptions o = Options();
  o.use_appearance = false;
  auto tracker = Tracker::Create(o, nullptr);
  ASSERT_THAT(tracker, IsOk());
  std::set<int64_t> ids_a, ids_b;
  for (int f = 1; f <= 40; ++f) {
    FrameInput in;
    in.frame_index = f;
    in.timestamp_s = (f - 1) / 10.0;
    in.detections.push_back({{50.0 + 4 * f, 100, 40, 100}, 60});
    in.detections.push_back({{500.0 - 3 * f, 300, 50, 120}, 60});
    auto r = (*tracker)->Step(in);
    ASSERT_THAT(r, IsOk());
    if (r->detections[0].track_id) ids_a.insert(r->detections[0].track_id);
    if (r->detections[1].track_id) ids_b.insert(r->detections[1].track_id);
  }
  EXPECT_EQ(ids_a.size(), 1u);
  EXPECT_EQ(ids_b.size(), 1u);
  EXPECT_NE(*ids_a.begin(), *ids_b.begin());
}

TEST(TrackerTest, SameInputGivesSameOutput) {
  const std::vector<Walker> walkers = {{-4, 10, 1.2, 0.0, 1, 40, {10, 11}},
                                       {4, 10, -1.2, 0.0, 1, 40, {}}};
  const RunResult a = RunWalkers(walkers, 40, Options());
  const RunResult b = RunWalkers(walkers, 40, Options());
  EXPECT_EQ(a.ids_of_walker, b.ids_of_walker);
  EXPECT_EQ(a.points, b.points);
}

}  // namespace
}  // namespace moana::core
