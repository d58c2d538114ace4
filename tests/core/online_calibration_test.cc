// Online self-calibration inside the tracker (core/tracker/online_calibration.h):
// a tracker created without a camera tracks in 2D, calibrates after its
// warm-up, and goes on in metres with the same track ids; snapshots taken
// during the warm-up and after the switch continue identically; refusals
// keep the stream in 2D and say why.
#include "core/tracker/online_calibration.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <set>
#include <vector>

#include "core/geometry/camera.h"
#include "core/geometry/self_calibration.h"
#include "core/tracker/tracker.h"
#include "tests/testing/cameras.h"
#include "tests/testing/status_matchers.h"

namespace moana::core {
namespace {

using ::moana::testing::IsOk;
using ::moana::testing::StatusIs;
using ::testing::HasSubstr;

constexpr int kWidth = 640, kHeight = 480;
constexpr double kRate = 10;

// A 640x480 pinhole camera `height` m above the ground at the origin,
// looking along +Y, tilted down by `tilt_deg`, focal length `f` pixels.
// (The self-calibration model's own camera, with no roll.)
std::unique_ptr<Camera> LookingAlongY(double f, double tilt_deg, double height) {
  auto cam = MakeProjectionCamera(
      SelfCalibrationProjection(f, tilt_deg * M_PI / 180, 0, height, kWidth / 2.0, kHeight / 2.0),
      kWidth, kHeight);
  EXPECT_THAT(cam, IsOk());
  return std::move(cam).value();
}

using ::moana::testing::PersonBox;

// People walking at several depths (so that pole pairs give the horizon),
// never overlapping in the image nor touching its border in 100 frames: any
// identity change would be the tracker's, not the scene's.
struct Walker {
  double x0, y0, vx, vy;
};
const std::vector<Walker>& Walkers() {
  static const std::vector<Walker> w = {
      {-3.5, 7, 0.2, 0.05}, {-2.5, 19, 0.2, -0.05}, {0.5, 8, 0.2, 0.05},
      {0, 14, 0.2, 0.05},   {3, 12, 0.2, -0.05}};
  return w;
}
Eigen::Vector2d WalkerAt(const Walker& w, int frame) {
  const double t = (frame - 1) / kRate;
  return {w.x0 + w.vx * t, w.y0 + w.vy * t};
}

FrameInput Frame(const Camera& truth, int f) {
  FrameInput in;
  in.frame_index = f;
  in.timestamp_s = (f - 1) / kRate;
  for (size_t k = 0; k < Walkers().size(); ++k) {
    const Eigen::Vector2d p = WalkerAt(Walkers()[k], f);
    // Scores differ between people so that "the confident half" is a choice.
    in.detections.push_back({PersonBox(truth, p.x(), p.y()), 10.0 + static_cast<double>(k), -1});
  }
  return in;
}

TrackerOptions SelfCalibrating(double warmup_s) {
  TrackerOptions o = TrackerOptions::Tuned();
  o.frame_rate_hz = kRate;
  o.use_appearance = false;
  o.self_calibrate = true;
  o.self_calibration_s = warmup_s;
  o.image_width = kWidth;
  o.image_height = kHeight;
  return o;
}

// Everything a run outputs, per frame, for comparisons.
struct Outputs {
  std::vector<std::vector<int64_t>> ids;  // per frame, per detection
  std::vector<TrackPoint> points;
  int64_t switch_frame = 0;  // first frame tracked with the camera
};

void StepAll(Tracker& tracker, const Camera& truth, int from, int to, Outputs& run) {
  for (int f = from; f <= to; ++f) {
    absl::StatusOr<StepResult> r = tracker.Step(Frame(truth, f));
    ASSERT_THAT(r, IsOk());
    std::vector<int64_t> ids;
    for (const DetectionOutcome& o : r->detections) ids.push_back(o.track_id);
    run.ids.push_back(ids);
    run.points.insert(run.points.end(), r->points.begin(), r->points.end());
    if (run.switch_frame == 0 && tracker.camera_status().state != CameraState::kNone) {
      run.switch_frame = f;
    }
  }
}

bool SamePoints(const std::vector<TrackPoint>& a, const std::vector<TrackPoint>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i) {
    if (a[i].track_id != b[i].track_id || a[i].frame_index != b[i].frame_index ||
        a[i].ground_m != b[i].ground_m || a[i].box.left != b[i].box.left ||
        a[i].interpolated != b[i].interpolated) {
      return false;
    }
  }
  return true;
}

TEST(SelfCalibrationTextTest, RoundTripsEveryField) {
  SelfCalibrationStatus s;
  s.state = SelfCalibrationState::kAdopted;
  s.attempts = 2;
  s.frame_index = 301;
  s.timestamp_s = 30.0;
  s.poles = 1234;
  s.lean_poles = 321;
  s.inliers = 999;
  s.focal_px = 1001.25;
  s.focal_sd_px = 12.5;
  s.tilt_deg = 17.125;
  s.roll_deg = -2.5;
  s.camera_height_m = 6.75;
  s.camera_height_sd_m = 0.125;
  s.focal_from_prior = false;
  s.reason = "self-calibrated\nat frame 301";
  s.camera = LookingAlongY(800, 20, 6)->Serialize();
  absl::StatusOr<SelfCalibrationStatus> back = ParseSelfCalibrationText(SelfCalibrationText(s));
  ASSERT_THAT(back, IsOk());
  EXPECT_EQ(back->state, s.state);
  EXPECT_EQ(back->attempts, 2);
  EXPECT_EQ(back->frame_index, 301);
  EXPECT_EQ(back->poles, 1234);
  EXPECT_EQ(back->lean_poles, 321);
  EXPECT_EQ(back->inliers, 999);
  EXPECT_EQ(back->focal_px, 1001.25);
  EXPECT_EQ(back->focal_sd_px, 12.5);
  EXPECT_EQ(back->tilt_deg, 17.125);
  EXPECT_TRUE(std::isnan(back->tilt_sd_deg));  // not computed stays not computed
  EXPECT_EQ(back->roll_deg, -2.5);
  EXPECT_EQ(back->camera_height_m, 6.75);
  EXPECT_EQ(back->camera_height_sd_m, 0.125);
  EXPECT_FALSE(back->focal_from_prior);
  EXPECT_EQ(back->reason, "self-calibrated at frame 301");  // one line
  EXPECT_EQ(back->camera, s.camera);
  EXPECT_THAT(ParseCamera(back->camera, "round trip"), IsOk());
}

TEST(SelfCalibrationTextTest, RejectsForeignTextNamingTheLine) {
  EXPECT_THAT(ParseSelfCalibrationText("moana-camera v1\n"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("camera")));
  EXPECT_THAT(ParseSelfCalibrationText("something else\ncamera\n"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("line 1")));
  EXPECT_THAT(ParseSelfCalibrationText("moana-self-calibration v1\nstate maybe\ncamera\n"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("line 2")));
  EXPECT_THAT(ParseSelfCalibrationText("moana-self-calibration v1\nfocal_px ten\ncamera\n"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("focal_px")));
}

TEST(OnlineCalibrationTest, SwitchesToMetresAfterTheWarmUpKeepingEveryId) {
  const std::unique_ptr<Camera> truth = LookingAlongY(700, 30, 6);
  auto tracker = Tracker::Create(SelfCalibrating(5.0), nullptr);
  ASSERT_THAT(tracker, IsOk());
  EXPECT_EQ((*tracker)->self_calibration().state, SelfCalibrationState::kCollecting);
  Outputs run;
  StepAll(**tracker, *truth, 1, 100, run);
  const SelfCalibrationStatus cal = (*tracker)->self_calibration();
  ASSERT_EQ(cal.state, SelfCalibrationState::kAdopted) << cal.reason;
  // The first attempt at 5 s: frame 51 (t = 5.0 s).
  EXPECT_EQ(cal.frame_index, 51);
  EXPECT_EQ(run.switch_frame, 51);
  EXPECT_EQ((*tracker)->camera_status().state, CameraState::kInUse)
      << (*tracker)->camera_status().reason;
  EXPECT_THAT(ParseCamera(cal.camera, "adopted"), IsOk());
  EXPECT_GT(cal.poles, 100);
  EXPECT_NEAR(cal.camera_height_m, 6.0, 1.2);
  EXPECT_NEAR(cal.tilt_deg, 30.0, 6.0);

  // Identities: each walker has one id from its confirmation to the end,
  // across the switch, and the ids are distinct.
  std::set<int64_t> all;
  for (size_t k = 0; k < Walkers().size(); ++k) {
    std::set<int64_t> ids;
    for (size_t f = 5; f < run.ids.size(); ++f) ids.insert(run.ids[f][k]);
    EXPECT_EQ(ids.size(), 1u) << "walker " << k;
    EXPECT_GT(*ids.begin(), 0) << "walker " << k;
    all.insert(*ids.begin());
  }
  EXPECT_EQ(all.size(), Walkers().size());

  // After the switch the points are metres: the same-frame distance between
  // two walkers is the true one (up to the calibration's scale error).
  std::map<std::pair<int64_t, int64_t>, Eigen::Vector2d> at;  // (frame, id)
  for (const TrackPoint& p : run.points) at[{p.frame_index, p.track_id}] = p.ground_m;
  const int f = 90;
  const int64_t a = run.ids[f - 1][0], b = run.ids[f - 1][1];
  ASSERT_TRUE(at.count({f, a}) && at.count({f, b}));
  const double measured = (at[{f, a}] - at[{f, b}]).norm();
  const double truth_m = (WalkerAt(Walkers()[0], f) - WalkerAt(Walkers()[1], f)).norm();
  EXPECT_NEAR(measured / truth_m, 1.0, 0.2) << measured << " m vs " << truth_m << " m";
  // Speeds are walking speeds in m/s right after the switch (velocity
  // carried over from the 2D motion, not restarted from zero or in pixels).
  const Eigen::Vector2d d = at[{52, a}] - at[{51, a}];
  EXPECT_NEAR(d.norm() * kRate, std::hypot(Walkers()[0].vx, Walkers()[0].vy), 0.3);
}

// A target lost across the switch is predicted on in metres with the
// velocity it had in 2D: person A walks sideways at 1 m/s, unseen in frames
// 46-60 (the switch is at 51); at 61 A is back where it walked to and
// another person B appears where A was last seen. A keeps its id only if
// its ground state carried its velocity over (a standing prediction would
// give A's id to B).
TEST(OnlineCalibrationTest, ALostTargetKeepsMovingThroughTheSwitch) {
  const std::unique_ptr<Camera> truth = LookingAlongY(700, 30, 6);
  const std::vector<Walker> slow = {
      {-4, 20, 0.1, 0}, {0.5, 19, 0.1, 0}, {4, 18, -0.1, 0}, {-2, 13, 0.1, 0}};
  const Walker a = {-3.5, 7.5, 1.0, 0};
  auto tracker = Tracker::Create(SelfCalibrating(5.0), nullptr);
  ASSERT_THAT(tracker, IsOk());
  int64_t id_of_a = 0, id_at_61 = -1, id_of_b = -1;
  for (int f = 1; f <= 75; ++f) {
    FrameInput in;
    in.frame_index = f;
    in.timestamp_s = (f - 1) / kRate;
    for (const Walker& w : slow) {
      const Eigen::Vector2d p = WalkerAt(w, f);
      in.detections.push_back({PersonBox(*truth, p.x(), p.y()), 10.0, -1});
    }
    const Eigen::Vector2d pa = WalkerAt(a, f);
    if (f <= 45 || f >= 61) in.detections.push_back({PersonBox(*truth, pa.x(), pa.y()), 10.0, -1});
    if (f >= 61) {
      const Eigen::Vector2d last = WalkerAt(a, 45);
      in.detections.push_back({PersonBox(*truth, last.x(), last.y()), 10.0, -1});
    }
    absl::StatusOr<StepResult> r = (*tracker)->Step(in);
    ASSERT_THAT(r, IsOk());
    if (f == 45) id_of_a = r->detections[4].track_id;
    if (f == 61) {
      id_at_61 = r->detections[4].track_id;
      id_of_b = r->detections[5].track_id;
    }
  }
  ASSERT_EQ((*tracker)->self_calibration().state, SelfCalibrationState::kAdopted);
  EXPECT_EQ((*tracker)->self_calibration().frame_index, 51);
  ASSERT_GT(id_of_a, 0);
  EXPECT_EQ(id_at_61, id_of_a) << "A came back with another id";
  EXPECT_NE(id_of_b, id_of_a) << "B took A's id";
}

TEST(OnlineCalibrationTest, SnapshotsDuringTheWarmUpAndAfterTheSwitchContinueIdentically) {
  const std::unique_ptr<Camera> truth = LookingAlongY(700, 30, 6);
  const TrackerOptions options = SelfCalibrating(5.0);
  auto straight = Tracker::Create(options, nullptr);
  ASSERT_THAT(straight, IsOk());
  Outputs want;
  StepAll(**straight, *truth, 1, 100, want);
  ASSERT_EQ((*straight)->self_calibration().state, SelfCalibrationState::kAdopted);
  for (int cut : {30, 70}) {  // mid-warm-up, after the switch at 51
    auto first = Tracker::Create(options, nullptr);
    ASSERT_THAT(first, IsOk());
    Outputs got;
    StepAll(**first, *truth, 1, cut, got);
    const std::string snapshot = (*first)->Snapshot();
    auto restored = Tracker::Restore(options, nullptr, snapshot);
    ASSERT_THAT(restored, IsOk()) << "cut " << cut;
    EXPECT_EQ((*restored)->camera_status().state, (*first)->camera_status().state);
    EXPECT_EQ((*restored)->self_calibration().camera, (*first)->self_calibration().camera);
    StepAll(**restored, *truth, cut + 1, 100, got);
    EXPECT_EQ(got.ids, want.ids) << "cut " << cut;
    EXPECT_TRUE(SamePoints(got.points, want.points)) << "cut " << cut;
    EXPECT_EQ((*restored)->self_calibration().frame_index, 51);
  }
}

TEST(OnlineCalibrationTest, WithoutFreezeTheCameraIsRefinedAtTwiceAndFourTimesTheWarmUp) {
  const std::unique_ptr<Camera> truth = LookingAlongY(700, 30, 6);
  TrackerOptions options = SelfCalibrating(2.0);
  options.freeze_calibration = false;
  auto tracker = Tracker::Create(options, nullptr);
  ASSERT_THAT(tracker, IsOk());
  Outputs run;
  StepAll(**tracker, *truth, 1, 60, run);
  EXPECT_EQ(run.switch_frame, 21);
  // Attempts at 2 s (frame 21), 4 s (41); the next is due at 8 s.
  const SelfCalibrationStatus cal = (*tracker)->self_calibration();
  EXPECT_EQ(cal.state, SelfCalibrationState::kAdopted) << cal.reason;
  EXPECT_EQ(cal.attempts, 2);
  EXPECT_EQ(cal.frame_index, 41);
  EXPECT_EQ((*tracker)->camera_status().state, CameraState::kInUse);
  for (size_t k = 0; k < Walkers().size(); ++k) {
    std::set<int64_t> ids;
    for (size_t f = 5; f < run.ids.size(); ++f) ids.insert(run.ids[f][k]);
    EXPECT_EQ(ids.size(), 1u) << "walker " << k;
  }
  // Frozen (the default): one attempt only.
  auto frozen = Tracker::Create(SelfCalibrating(2.0), nullptr);
  ASSERT_THAT(frozen, IsOk());
  Outputs once;
  StepAll(**frozen, *truth, 1, 60, once);
  EXPECT_EQ((*frozen)->self_calibration().attempts, 1);
  EXPECT_EQ((*frozen)->self_calibration().frame_index, 21);
}

TEST(OnlineCalibrationTest, PeopleAtOneDepthAreRefusedAndTheStreamStaysTwoDimensional) {
  const std::unique_ptr<Camera> truth = LookingAlongY(700, 30, 6);
  auto tracker = Tracker::Create(SelfCalibrating(3.0), nullptr);
  ASSERT_THAT(tracker, IsOk());
  for (int f = 1; f <= 40; ++f) {
    FrameInput in;
    in.frame_index = f;
    in.timestamp_s = (f - 1) / kRate;
    // Three people walking sideways along one line 12 m away.
    for (int k = 0; k < 3; ++k) {
      in.detections.push_back(
          {PersonBox(*truth, -5 + 4 * k + 0.05 * f, 12.0), 10.0 + k, -1});
    }
    ASSERT_THAT((*tracker)->Step(in), IsOk());
  }
  const SelfCalibrationStatus cal = (*tracker)->self_calibration();
  EXPECT_EQ(cal.state, SelfCalibrationState::kRefused);
  EXPECT_EQ(cal.frame_index, 31);
  EXPECT_THAT(cal.reason, HasSubstr("refused"));
  EXPECT_TRUE(cal.camera.empty());
  EXPECT_EQ((*tracker)->camera_status().state, CameraState::kNone);
}

TEST(OnlineCalibrationTest, OffByDefaultAndNeverWithACamera) {
  const std::unique_ptr<Camera> truth = LookingAlongY(700, 30, 6);
  TrackerOptions plain = SelfCalibrating(1.0);
  plain.self_calibrate = TrackerOptions().self_calibrate;
  auto no_camera = Tracker::Create(plain, nullptr);
  auto with_camera = Tracker::Create(SelfCalibrating(1.0), LookingAlongY(700, 30, 6));
  ASSERT_THAT(no_camera, IsOk());
  ASSERT_THAT(with_camera, IsOk());
  Outputs a, b;
  StepAll(**no_camera, *truth, 1, 30, a);
  StepAll(**with_camera, *truth, 1, 30, b);
  EXPECT_EQ((*no_camera)->self_calibration().state, SelfCalibrationState::kOff);
  EXPECT_EQ((*no_camera)->camera_status().state, CameraState::kNone);
  EXPECT_EQ((*with_camera)->self_calibration().state, SelfCalibrationState::kOff);
}

TEST(OnlineCalibrationTest, RestoreRefusesASnapshotOfAnotherSelfCalibrationSetting) {
  const std::unique_ptr<Camera> truth = LookingAlongY(700, 30, 6);
  auto tracker = Tracker::Create(SelfCalibrating(5.0), nullptr);
  ASSERT_THAT(tracker, IsOk());
  Outputs run;
  StepAll(**tracker, *truth, 1, 10, run);
  TrackerOptions off = SelfCalibrating(5.0);
  off.self_calibrate = false;
  EXPECT_THAT(Tracker::Restore(off, nullptr, (*tracker)->Snapshot()),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("self-calibration")));
}

}  // namespace
}  // namespace moana::core
