#include "core/tracker/tracker.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <set>

#include "Eigen/Geometry"

#include "tests/testing/cameras.h"
#include "tests/testing/status_matchers.h"

namespace moana::core {
namespace {

using ::moana::testing::IsOk;
using ::moana::testing::StatusIs;
using ::testing::HasSubstr;

// A 640x480 pinhole camera `height` m above the ground at the origin, looking
// along +Y, tilted down by `tilt_deg`, focal length `f` pixels.
std::shared_ptr<const Camera> LookingAlongY(double f, double tilt_deg, double height) {
  const double cx = 320, cy = 240, tilt = tilt_deg * M_PI / 180;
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

// A camera 6 m above the ground, looking along +Y, tilted down by 30 degrees.
std::shared_ptr<const Camera> TestCamera() { return LookingAlongY(700, 30, 6); }

using ::moana::testing::PersonBox;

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

// A camera 1.7 m high looking along +Y, nearly level (as TUD-Stadtmitte's):
// a few pixels of foot-row jitter are metres of depth far away.
std::shared_ptr<const Camera> LowCamera() { return LookingAlongY(1200, 2, 1.7); }

struct JitterRun {
  std::set<int64_t> ids;
  int tracked_frames = 0;
  std::vector<double> depth_errors_m;  // written Y minus the true Y, per point
};

// One walker crossing the view sideways at depth `y_m` in front of the low
// camera; the detector's foot row is `jitter_px` too low for `period`
// frames, then too high for as many (the ACF boxes of TUD-Stadtmitte sit on
// a coarse grid of positions and scales).
JitterRun RunJitteredWalker(TrackerOptions options, double y_m, double jitter_px, int period) {
  options.use_appearance = false;
  auto cam = LowCamera();
  auto tracker = Tracker::Create(options, cam);
  EXPECT_THAT(tracker, IsOk());
  JitterRun out;
  for (int f = 1; f <= 100; ++f) {
    FrameInput in;
    in.frame_index = f;
    in.timestamp_s = (f - 1) / options.frame_rate_hz;
    const double x = -3 + 1.0 * in.timestamp_s;
    Box b = PersonBox(*cam, x, y_m);
    b.height += (f / period) % 2 == 1 ? jitter_px : -jitter_px;  // foot row lower: nearer
    in.detections.push_back({b, 50.0});
    auto r = (*tracker)->Step(in);
    EXPECT_THAT(r, IsOk());
    if (r->detections[0].track_id > 0) {
      out.ids.insert(r->detections[0].track_id);
      ++out.tracked_frames;
    }
    for (const TrackPoint& p : r->points) {
      if (f > 15 && p.frame_index > 15) out.depth_errors_m.push_back(p.ground_m.y() - y_m);
    }
  }
  return out;
}

double Rms(const std::vector<double>& v) {
  double s = 0;
  for (double e : v) s += e * e;
  return v.empty() ? 0 : std::sqrt(s / v.size());
}

TEST(TrackerTest, AnisotropicGateKeepsAWalkerWhoseDepthJitters) {
  TrackerOptions o = TrackerOptions::Tuned();
  o.frame_rate_hz = 25;
  o.pixel_noise_frac = 0.05;
  // 30 m away the foot row's jitter moves the foot point by metres along
  // the line of sight: beyond tau_P x w_D for a round gate.
  o.anisotropic_gate = false;
  const JitterRun euclid = RunJitteredWalker(o, 30, 6, 2);
  o.anisotropic_gate = true;
  const JitterRun shaped = RunJitteredWalker(o, 30, 6, 2);
  std::printf("tracked frames of 100: round gate %d, shaped gate %d\n", euclid.tracked_frames,
              shaped.tracked_frames);
  EXPECT_LT(euclid.tracked_frames, 50);
  EXPECT_GT(shaped.tracked_frames, 90);
  EXPECT_EQ(shaped.ids.size(), 1u);
}

TEST(TrackerTest, AnisotropicGateStillSeparatesWalkersSideBySide) {
  // Across the line of sight the shaped gate is narrower than the round one.
  TrackerOptions o = Options(25);
  o.tau_p_m = 1.5;
  o.pixel_noise_frac = 0.05;
  o.anisotropic_gate = true;
  o.use_appearance = false;
  auto cam = LowCamera();
  ASSERT_OK_AND_ASSIGN(auto tracker, Tracker::Create(o, cam));
  std::map<int, std::set<int64_t>> ids;
  for (int f = 1; f <= 50; ++f) {
    FrameInput in;
    in.frame_index = f;
    in.timestamp_s = (f - 1) / 25.0;
    for (int w = 0; w < 2; ++w) {
      in.detections.push_back({PersonBox(*cam, -1 + 1.2 * w, 20 + 1.0 * in.timestamp_s), 50.0});
    }
    ASSERT_OK_AND_ASSIGN(StepResult r, tracker->Step(in));
    for (int w = 0; w < 2; ++w) {
      if (r.detections[w].track_id > 0) ids[w].insert(r.detections[w].track_id);
    }
  }
  ASSERT_EQ(ids.size(), 2u);
  EXPECT_EQ(ids[0].size(), 1u);
  EXPECT_EQ(ids[1].size(), 1u);
  EXPECT_NE(*ids[0].begin(), *ids[1].begin());
}

TEST(TrackerTest, CameraNoiseOutputSmoothsDepthJitter) {
  TrackerOptions o = TrackerOptions::Tuned();
  o.frame_rate_hz = 25;
  o.pixel_noise_frac = 0.05;
  o.anisotropic_gate = true;  // the same association both times
  o.camera_noise_output = false;
  const JitterRun round = RunJitteredWalker(o, 20, 4, 8);
  o.camera_noise_output = true;
  const JitterRun camera = RunJitteredWalker(o, 20, 4, 8);
  ASSERT_EQ(round.ids.size(), 1u);
  ASSERT_EQ(camera.ids.size(), 1u);
  ASSERT_EQ(round.depth_errors_m.size(), camera.depth_errors_m.size());
  std::printf("depth RMS error: association filter %.3f m, camera-noise output %.3f m\n",
              Rms(round.depth_errors_m), Rms(camera.depth_errors_m));
  EXPECT_LT(Rms(camera.depth_errors_m), 0.8 * Rms(round.depth_errors_m));
}

TEST(TrackerTest, CameraNoiseFilterSmoothsDepthJitterOfTheAssociationFilter) {
  TrackerOptions o = TrackerOptions::Tuned();
  o.frame_rate_hz = 25;
  o.pixel_noise_frac = 0.05;
  o.anisotropic_gate = true;
  o.camera_noise_output = false;  // the written point is the association filter's
  o.camera_noise_filter = false;
  const JitterRun round = RunJitteredWalker(o, 20, 4, 8);
  o.camera_noise_filter = true;
  const JitterRun camera = RunJitteredWalker(o, 20, 4, 8);
  ASSERT_EQ(round.ids.size(), 1u);
  ASSERT_EQ(camera.ids.size(), 1u);
  std::printf("depth RMS error: round noise %.3f m, camera noise %.3f m\n",
              Rms(round.depth_errors_m), Rms(camera.depth_errors_m));
  EXPECT_LT(Rms(camera.depth_errors_m), 0.8 * Rms(round.depth_errors_m));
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

// A walker leaves (its last detection is frame 20, at 10 fps) and, the
// next frame, someone appears 2.4 m beyond where it would be: inside tau_P
// and the re-identification floor's radius (2 m x w_D, w_D 1.4 at 12 m),
// but 1.7 m x w_D in a tenth of a second is beyond 8 m/s x 0.1 s + 0.5 m:
// within the reach they are two people; with no
// speed limit the newcomer inherits the walker's id.
TEST(TrackerTest, NoTargetTakesSomeoneBeyondTheReachOfAPerson) {
  const std::vector<Walker> walkers = {{-3, 12, 1.0, 0.0, 1, 20, {}},
                                       {-3 + 2.0 + 2.4, 12, 1.0, 0.0, 21, 40, {}}};
  auto shared = [](const RunResult& r) {
    int n = 0;
    for (int64_t id : r.ids_of_walker.at(1)) n += r.ids_of_walker.at(0).count(id);
    return n;
  };
  const RunResult reach = RunWalkers(walkers, 40, Options());
  EXPECT_EQ(shared(reach), 0);
  EXPECT_EQ(reach.reidentified, 0);
  TrackerOptions unlimited = Options();
  unlimited.max_speed_mps = 1e9;
  const RunResult r = RunWalkers(walkers, 40, unlimited);
  EXPECT_EQ(shared(r), 1) << "the test's newcomer must be within tau_P of the walker";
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
  o.visibility_threshold = 0.5;
  o.pixel_noise_frac = -0.1;
  EXPECT_THAT(Tracker::Create(o, nullptr),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("pixel_noise_frac")));
  o.pixel_noise_frac = 0;
  o.anisotropic_gate = true;
  EXPECT_THAT(Tracker::Create(o, nullptr),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("pixel_noise_frac")));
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

TEST(TrackerTest, OneOddBoxInTheFirstFrameDoesNotFixTheTwoDimensionalScale) {
  // 2D: the first frame holds only a 1.5 px tall false box (or, second run,
  // a 600 px one); two people 100 px tall walk 6 px a frame from frame 2 on.
  // Were the pixel scale taken from frame 1 alone, 6 px would be 7 pseudo-
  // metres and no walker would ever match its own prediction; it comes from
  // the median of the first boxes instead.
  for (double odd : {1.5, 600.0}) {
    TrackerOptions o = Options();
    o.use_appearance = false;
    auto tracker = Tracker::Create(o, nullptr);
    ASSERT_THAT(tracker, IsOk());
    std::set<int64_t> ids_a, ids_b;
    int tracked = 0;
    for (int f = 1; f <= 40; ++f) {
      FrameInput in;
      in.frame_index = f;
      in.timestamp_s = (f - 1) / 10.0;
      if (f == 1) {
        in.detections.push_back({{300, 200, odd / 2, odd}, 60});
      } else {
        in.detections.push_back({{50.0 + 6 * f, 100, 40, 100}, 60});
        in.detections.push_back({{500.0 - 6 * f, 300, 40, 100}, 60});
      }
      auto r = (*tracker)->Step(in);
      ASSERT_THAT(r, IsOk());
      if (f == 1) continue;
      if (r->detections[0].track_id) ids_a.insert(r->detections[0].track_id);
      if (r->detections[1].track_id) ids_b.insert(r->detections[1].track_id);
      tracked += (r->detections[0].track_id != 0) + (r->detections[1].track_id != 0);
    }
    EXPECT_EQ(ids_a.size(), 1u) << "odd box " << odd;
    EXPECT_EQ(ids_b.size(), 1u) << "odd box " << odd;
    EXPECT_GE(tracked, 2 * 35) << "odd box " << odd;
  }
}

// 2D: four people at different depths walk across (box height 0.5 x foot
// row - 40, as a camera over a flat ground gives); from frame 60 a
// confident false box stands alone at row 250 with 2.4 times the height a
// person has there (a group, or a poster). Judged against one pixel scale
// it is an ordinary near person; against the height by foot row it is no
// person at all.
DetectionStatus OddBoxStatus(bool row_size) {
  TrackerOptions o = Options();
  o.use_appearance = false;
  o.row_size_2d = row_size;
  auto tracker = Tracker::Create(o, nullptr);
  EXPECT_THAT(tracker, IsOk());
  const double rows[] = {200, 280, 360, 440};
  DetectionStatus status = DetectionStatus::kTracked;
  for (int f = 1; f <= 80; ++f) {
    FrameInput in;
    in.frame_index = f;
    in.timestamp_s = (f - 1) / 10.0;
    for (int k = 0; k < 4; ++k) {
      const double y = rows[k], h = 0.5 * y - 40;
      const double x = (k % 2 == 0 ? 40.0 + 5 * f : 600.0 - 5 * f) + 150 * k;
      in.detections.push_back({{x, y - h, 0.4 * h, h}, 60});
    }
    if (f >= 60) in.detections.push_back({{1200, 250 - 204, 80, 204}, 90});
    auto r = (*tracker)->Step(in);
    EXPECT_THAT(r, IsOk());
    if (f == 80) status = r->detections.back().status;
  }
  return status;
}

TEST(TrackerTest, TwoDimensionalModeJudgesBoxSizesByTheirFootRow) {
  EXPECT_EQ(OddBoxStatus(/*row_size=*/true), DetectionStatus::kRejected);
  EXPECT_NE(OddBoxStatus(/*row_size=*/false), DetectionStatus::kRejected);
}

// 2D, 640x480 at 25 fps: one person walks out through the right edge
// (boxes clipped by it); 10 frames later a second box turns up at
// `return_left`, walking left. Returns {ids the two were given that are the
// same, interpolated points}.
std::pair<int, int> WalkOutAndSomeoneAppears(double return_left, double exit_margin) {
  TrackerOptions o = Options(25);
  o.use_appearance = false;
  o.image_width = 640;
  o.image_height = 480;
  o.edge_exit_margin = exit_margin;
  auto tracker = Tracker::Create(o, nullptr);
  EXPECT_THAT(tracker, IsOk());
  std::set<int64_t> first, second;
  int interpolated = 0;
  double left = 300;
  int f = 1;
  auto step = [&](const std::vector<Box>& boxes, std::set<int64_t>* ids) {
    FrameInput in;
    in.frame_index = f;
    in.timestamp_s = (f - 1) / 25.0;
    ++f;
    for (const Box& b : boxes) in.detections.push_back({b, 60});
    auto r = (*tracker)->Step(in);
    EXPECT_THAT(r, IsOk());
    for (const TrackPoint& p : r->points) {
      if (p.interpolated) {
        ++interpolated;
      } else if (ids != nullptr) {
        ids->insert(p.track_id);
      }
    }
  };
  for (; left < 600; left += 4) {  // clipped at x = 640 from left = 560 on
    step({{left, 200, std::min(80.0, 640 - left), 200}}, &first);
  }
  for (int k = 0; k < 10; ++k) step({}, nullptr);
  for (int k = 0; k < 20; ++k) {
    const double l = return_left - 4 * k;
    step({{l, 200, std::min(80.0, 640 - l), 200}}, &second);
  }
  int same = 0;
  for (int64_t id : second) same += first.count(id);
  return {same, interpolated};
}

TEST(TrackerTest, SomeoneWhoWalkedOutOfViewComesBackOnlyThroughThatEdge) {
  // In the middle of the image, 180 px from where the first left: not them.
  EXPECT_EQ(WalkOutAndSomeoneAppears(/*return_left=*/420, 0.05),
            std::make_pair(0, 0));
  // Without the rule the newcomer is taken for the one who left (this is
  // what the test must be able to catch), and the gap between is filled.
  const std::pair<int, int> off = WalkOutAndSomeoneAppears(420, 0);
  EXPECT_EQ(off.first, 1);
  EXPECT_GT(off.second, 0);
  // Back in through the right edge: the same person, the gap out of view
  // not filled.
  EXPECT_EQ(WalkOutAndSomeoneAppears(/*return_left=*/590, 0.05), std::make_pair(1, 0));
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
