// The offline runner on streams nobody tuned it for: a detector on another
// score scale, a camera that is wrong, and a run that tracks nothing. Every
// sequence is one the project renders itself (moana synth's ci preset).
#include "core/cli/track_command.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <map>
#include <set>
#include <string>
#include <tuple>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/common/args.h"
#include "core/eval/mot_metrics.h"
#include "core/synth/synth.h"
#include "core/tracker/tracker_options.h"
#include "tests/testing/cameras.h"
#include "tests/testing/render_once.h"
#include "tests/testing/status_matchers.h"

namespace moana::cli {
namespace {

namespace fs = std::filesystem;
using ::moana::testing::StatusIs;
using ::testing::HasSubstr;

struct Ci {
  core::Sequence seq;
  std::shared_ptr<const core::Camera> camera;
  std::vector<core::MotRow> gt;
};

Ci RenderCi(int seed) {
  const std::string dir =
      std::string(MOANA_TEST_TMPDIR) + "/track_command/ci-" + std::to_string(seed);
  auto options = core::SynthPreset("ci");
  EXPECT_TRUE(options.ok());
  options->seed = static_cast<uint64_t>(seed);
  EXPECT_OK(testing::RenderOnce(*options, dir));
  Ci ci;
  auto seq = core::LoadSequence(dir);
  EXPECT_OK(seq.status());
  ci.seq = *seq;
  std::string how;
  auto cam = ChooseCamera(ci.seq, "", &how);
  EXPECT_OK(cam.status());
  ci.camera = *cam;
  auto gt = core::ReadMotFile(ci.seq.ground_truth_path, core::MotFileKind::kGroundTruth);
  EXPECT_OK(gt.status());
  ci.gt = *gt;
  return ci;
}

// A rendered sequence and its ground truth (no camera chosen).
Ci LoadRendered(const std::string& dir) {
  Ci ci;
  auto seq = core::LoadSequence(dir);
  EXPECT_OK(seq.status());
  if (seq.ok()) ci.seq = *seq;
  auto gt = core::ReadMotFile(ci.seq.ground_truth_path, core::MotFileKind::kGroundTruth);
  EXPECT_OK(gt.status());
  if (gt.ok()) ci.gt = *gt;
  return ci;
}

OfflineRun TrackCi(const Ci& ci, std::shared_ptr<const core::Camera> camera,
               core::TrackerOptions o = core::TrackerOptions::Tuned()) {
  o.frame_rate_hz = ci.seq.info.frame_rate;
  auto run = TrackSequence(ci.seq, o, std::move(camera), /*use_images=*/true, false);
  EXPECT_OK(run.status());
  return run.ok() ? *run : OfflineRun{};
}

double Mota(const Ci& ci, const OfflineRun& run) {
  core::eval::EvalOptions e;
  e.seq_length = ci.seq.info.seq_length;
  auto m = core::eval::EvaluateSequence(ci.gt, run.rows, e);
  EXPECT_OK(m.status());
  return m.ok() ? m->mota : 0;
}

// (frame, id, box) of every row: the tracks, without the confidence column.
std::vector<std::tuple<int, int, double, double, double, double>> Tracks(const OfflineRun& r) {
  std::vector<std::tuple<int, int, double, double, double, double>> out;
  for (const core::MotRow& row : r.rows) {
    out.emplace_back(row.frame, row.id, row.box.left, row.box.top, row.box.width,
                     row.box.height);
  }
  return out;
}

// Parses `argv` (without the program) and applies the tracker flags to the
// tuned options.
absl::StatusOr<core::TrackerOptions> Flags(std::vector<const char*> argv) {
  common::Args args;
  absl::Status st = args.Parse(static_cast<int>(argv.size()), argv.data(), {"hist"});
  if (!st.ok()) return st;
  core::TrackerOptions o = core::TrackerOptions::Tuned();
  st = ApplyTrackerFlags(args, o);
  if (!st.ok()) return st;
  st = args.CheckAllUsed();
  if (!st.ok()) return st;
  return o;
}

TEST(TrackerFlagsTest, EveryTableFieldIsSetByItsFlag) {
  for (const core::OptionField& f : core::TrackerOptionFields()) {
    if (*f.flag == '\0') continue;
    const core::TrackerOptions tuned = core::TrackerOptions::Tuned();
    // A value other than the tuned one, as the user would type it.
    core::OptionValue v = f.get(tuned);
    if (f.type == core::OptionType::kBool) {
      v = !std::get<bool>(v);
    } else if (f.type == core::OptionType::kEnum) {
      v = (std::get<int64_t>(v) + 1) % static_cast<int64_t>(f.words.size());
    } else if (f.type == core::OptionType::kDouble) {
      const double x = std::get<double>(v);
      v = std::isfinite(x) && f.bounds.Contains(x / 2) && x != 0 ? x / 2 : f.bounds.Contains(0.5) ? 0.5 : 1.0;
    } else if (f.type == core::OptionType::kUint64) {
      v = std::get<uint64_t>(v) + 1;
    } else {
      const int64_t x = std::get<int64_t>(v);
      v = f.bounds.Contains(static_cast<double>(x + 1)) ? x + 1 : x - 1;
    }
    ASSERT_NE(v, f.get(tuned)) << f.name;
    const std::string flag = absl::StrCat("--", f.flag);
    const std::string text = core::FormatOptionValue(f, v);
    ASSERT_OK_AND_ASSIGN(core::TrackerOptions o, Flags({flag.c_str(), text.c_str()}));
    EXPECT_EQ(f.get(o), v) << flag << " " << text;
  }
}

TEST(TrackerFlagsTest, OutOfBoundsFlagValuesAreRefusedNamingTheFlag) {
  EXPECT_THAT(Flags({"--score-window", "0"}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("flag --score-window")));
  EXPECT_THAT(Flags({"--n-seconds", "1e9"}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("flag --n-seconds")));
  EXPECT_THAT(Flags({"--gate", "round"}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("euclid or camera")));
  EXPECT_THAT(Flags({"--occlusion", "hide"}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("lose or coast")));
}

TEST(TrackerFlagsTest, CompositeFlagsSetTheirFieldsAndAFieldFlagWins) {
  ASSERT_OK_AND_ASSIGN(core::TrackerOptions paper, Flags({"--profile", "paper"}));
  EXPECT_EQ(paper.tau_p_m, 2.0);
  ASSERT_OK_AND_ASSIGN(core::TrackerOptions o,
                       Flags({"--tau-f", "20", "--tau-lbp", "25", "--mode", "no-reid"}));
  EXPECT_EQ(o.appearance.tau_color, 20);
  EXPECT_EQ(o.appearance.tau_gradient, 20);
  EXPECT_EQ(o.appearance.tau_lbp, 25);
  EXPECT_FALSE(o.reidentification);
  ASSERT_OK_AND_ASSIGN(o, Flags({"--features", "grad", "--hist"}));
  EXPECT_FALSE(o.appearance.use_rgb);
  EXPECT_TRUE(o.appearance.use_gradient);
  EXPECT_EQ(o.appearance.representation, core::AppearanceOptions::Representation::kHistogram);
}

TEST(TrackerFlagsTest, HelpShowsTheRealDefaultsAndBounds) {
  const std::string help = TrackerFlagsHelp();
  EXPECT_THAT(help, HasSubstr("--tau-p X"));
  EXPECT_THAT(help, HasSubstr("paper 2, tuned 1.5; in (0, 100]"));
  // It once said 6 s here, and "no limit" for the gap ceiling.
  EXPECT_THAT(help, HasSubstr("seconds a lost target waits for re-identification (default 3;"));
  EXPECT_THAT(help, HasSubstr("--reid-max-gap X"));
  EXPECT_THAT(help, HasSubstr("(default 1e+09; in [0, 1e+09])"));
  EXPECT_THAT(help, HasSubstr("--gate euclid|camera"));
  for (const core::OptionField& f : core::TrackerOptionFields()) {
    if (*f.flag != '\0') {
      EXPECT_THAT(help, HasSubstr(absl::StrCat("--", f.flag, " "))) << f.name;
    }
  }
}

TEST(TrackCommandTest, ProbabilityScoresTrackExactlyAsTheirAcfLikeOriginals) {
  // The same boxes, once with ci's ACF-like scores (about 1..100) and once
  // squashed into (0, 1) as a Faster R-CNN or YOLO detector would score them.
  Ci acf = RenderCi(1);
  Ci prob = acf;
  for (core::MotRow& r : prob.seq.detections) r.conf = 1 / (1 + std::exp(-(r.conf - 50) / 12));
  const OfflineRun a = TrackCi(acf, acf.camera);
  const OfflineRun p = TrackCi(prob, prob.camera);
  ASSERT_GT(a.rows.size(), 100u);
  EXPECT_EQ(Tracks(a), Tracks(p));
  // And a raw margin scale with negatives.
  Ci margin = acf;
  for (core::MotRow& r : margin.seq.detections) r.conf = (r.conf - 40) / 20;
  EXPECT_EQ(Tracks(TrackCi(margin, margin.camera)), Tracks(a));
}

TEST(TrackCommandTest, AnUnusableCameraIsReportedAndDroppedForTwoDimensions) {
  const Ci ci = RenderCi(2);
  ASSERT_NE(ci.camera, nullptr);
  // The true camera with its world units 3 times too large: every person
  // measures about 0.6 m tall.
  auto wrong = testing::ScaledWorldCamera(*ci.camera, 3.0);
  ASSERT_OK(wrong.status());

  const OfflineRun dropped = TrackCi(ci, std::shared_ptr<const core::Camera>(std::move(*wrong)));
  EXPECT_EQ(dropped.camera.state, core::CameraState::kDropped);
  EXPECT_THAT(dropped.camera.reason, HasSubstr("camera unusable"));
  EXPECT_GT(dropped.camera.dropped_at_frame, 0);
  // Dropped means tracked in 2D: nearly as well as with no camera at all,
  // and no ground columns.
  const OfflineRun none = TrackCi(ci, nullptr);
  EXPECT_GT(Mota(ci, dropped), Mota(ci, none) - 0.05);
  ASSERT_FALSE(dropped.rows.empty());
  EXPECT_FALSE(dropped.rows.front().world_x.has_value());
  // The true camera passes.
  const OfflineRun good = TrackCi(ci, ci.camera);
  EXPECT_EQ(good.camera.state, core::CameraState::kInUse);
  EXPECT_TRUE(good.rows.front().world_x.has_value());
}

TEST(TrackCommandTest, ZeroTracksFromManyDetectionsIsReported) {
  const Ci ci = RenderCi(3);
  core::TrackerOptions o = core::TrackerOptions::Tuned();
  o.birth_min_score = 1e9;  // a limit on a scale the detector does not use
  const OfflineRun run = TrackCi(ci, ci.camera, o);
  EXPECT_TRUE(run.rows.empty());
  const std::string warning = core::QuietStreamWarning(run.stats);
  EXPECT_THAT(warning, HasSubstr("not one track confirmed"));
  EXPECT_THAT(warning, HasSubstr("detections received"));
  // A normal run has no warning.
  EXPECT_EQ(core::QuietStreamWarning(TrackCi(ci, ci.camera).stats), "");
}

TEST(TrackCommandTest, APanningCameraIsDetectedAndCompensated) {
  // The pan preset, sweeping faster: about 15 px of image motion a frame.
  const std::string dir = std::string(MOANA_TEST_TMPDIR) + "/track_command/fast-pan";
  {
    auto options = core::SynthPreset("pan");
    ASSERT_OK(options.status());
    options->frames = 120;
    options->pan_sweep_deg = 30;
    options->pan_sweep_period_s = 4;
    ASSERT_OK(testing::RenderOnce(*options, dir));
  }
  const Ci pan = LoadRendered(dir);
  auto idf1 = [&](const OfflineRun& run) {
    core::eval::EvalOptions e;
    e.seq_length = pan.seq.info.seq_length;
    auto m = core::eval::EvaluateSequence(pan.gt, run.rows, e);
    EXPECT_OK(m.status());
    return m.ok() ? m->idf1 : 0;
  };
  core::TrackerOptions off = core::TrackerOptions::Tuned();
  off.compensate_camera_motion = false;
  const OfflineRun compensated = TrackCi(pan, nullptr);
  const OfflineRun plain = TrackCi(pan, nullptr, off);
  EXPECT_TRUE(compensated.camera.moving);
  EXPECT_FALSE(plain.camera.moving);
  std::printf("IDF1 compensated %.3f, not %.3f\n", idf1(compensated), idf1(plain));
  EXPECT_GT(idf1(compensated), idf1(plain) + 0.15);

  // A camera given for a moving view is dropped, saying why.
  std::string how;
  auto self = ChooseCamera(pan.seq, "self", &how);
  ASSERT_OK(self.status());
  const OfflineRun dropped = TrackCi(pan, *self);
  EXPECT_EQ(dropped.camera.state, core::CameraState::kDropped);
  EXPECT_THAT(dropped.camera.reason, HasSubstr("camera moves"));
}

TEST(TrackCommandTest, AStaticCameraIsNeverFoundMoving) {
  for (int seed : {1, 2, 3}) {
    const Ci ci = RenderCi(seed);
    core::TrackerOptions off = core::TrackerOptions::Tuned();
    off.compensate_camera_motion = false;
    const OfflineRun on = TrackCi(ci, ci.camera);
    EXPECT_FALSE(on.camera.moving) << seed;
    EXPECT_EQ(on.camera.state, core::CameraState::kInUse) << seed;
    EXPECT_EQ(Tracks(on), Tracks(TrackCi(ci, ci.camera, off))) << seed;
  }
}

}  // namespace
}  // namespace moana::cli

namespace moana::cli {
namespace {

// Identity switches in frames [first, last] of `rows` against `gt`: each
// ground-truth box is matched to the result box of highest IoU (>= 0.5); a
// switch is a ground-truth person whose matched id differs from the one it
// had when last matched.
int SwitchesIn(const std::vector<core::MotRow>& gt, const std::vector<core::MotRow>& rows,
               int first, int last) {
  std::map<int, int> last_id;  // gt id -> result id
  int switches = 0;
  for (int f = first; f <= last; ++f) {
    for (const core::MotRow& g : gt) {
      if (g.frame != f) continue;
      double best = 0.5;
      int id = 0;
      for (const core::MotRow& r : rows) {
        if (r.frame == f && core::Iou(g.box, r.box) >= best) {
          best = core::Iou(g.box, r.box);
          id = r.id;
        }
      }
      if (id == 0) continue;
      auto it = last_id.find(g.id);
      if (it != last_id.end() && it->second != id) ++switches;
      last_id[g.id] = id;
    }
  }
  return switches;
}

std::set<int> IdsAt(const std::vector<core::MotRow>& rows, int frame) {
  std::set<int> ids;
  for (const core::MotRow& r : rows) {
    if (r.frame == frame) ids.insert(r.id);
  }
  return ids;
}

TEST(TrackCommandTest, OnlineSelfCalibrationSwitchesToMetresWithoutBreakingIdentities) {
  // A generated sequence whose calibration file is not given to the tracker.
  const std::string dir = std::string(MOANA_TEST_TMPDIR) + "/track_command/crossing";
  auto options = core::SynthPreset("crossing");
  ASSERT_OK(options.status());
  ASSERT_OK(testing::RenderOnce(*options, dir));
  const Ci seq = LoadRendered(dir);
  core::TrackerOptions online = core::TrackerOptions::Tuned();
  online.self_calibrate = true;
  online.self_calibration_s = 8;
  online.image_width = seq.seq.info.im_width;
  online.image_height = seq.seq.info.im_height;
  core::TrackerOptions two_d = online;
  two_d.self_calibrate = false;
  const OfflineRun a = TrackCi(seq, nullptr, online);
  const OfflineRun b = TrackCi(seq, nullptr, two_d);
  ASSERT_EQ(a.self_calibration.state, core::SelfCalibrationState::kAdopted)
      << a.self_calibration.reason;
  EXPECT_EQ(a.camera.state, core::CameraState::kInUse) << a.camera.reason;
  const int s = static_cast<int>(a.self_calibration.frame_index);
  EXPECT_EQ(s, 81);  // 8 s at 10 fps
  // Up to the switch both runs are the same 2D tracker (points written after
  // it can reach back by a re-identified gap, at most max_lost_s = 3 s).
  const int early = s - 40;
  std::vector<core::MotRow> before_a, before_b;
  for (const core::MotRow& r : a.rows) {
    if (r.frame < early) before_a.push_back(r);
  }
  for (const core::MotRow& r : b.rows) {
    if (r.frame < early) before_b.push_back(r);
  }
  ASSERT_EQ(before_a.size(), before_b.size());
  for (size_t i = 0; i < before_a.size(); ++i) {
    EXPECT_EQ(before_a[i].id, before_b[i].id);
    EXPECT_EQ(before_a[i].box.left, before_b[i].box.left);
  }
  // Around the switch: no identity switch that the 2D run does not have, and
  // every track of the frame before it goes on.
  const int with_switch = SwitchesIn(seq.gt, a.rows, s - 5, s + 10);
  const int without = SwitchesIn(seq.gt, b.rows, s - 5, s + 10);
  std::printf("identity switches in frames %d-%d: %d online, %d in 2D\n", s - 5, s + 10,
              with_switch, without);
  EXPECT_LE(with_switch, without);
  const std::set<int> ids_before = IdsAt(a.rows, s - 1);
  const std::set<int> ids_after = IdsAt(a.rows, s + 1);
  ASSERT_FALSE(ids_before.empty());
  for (int id : ids_before) {
    EXPECT_TRUE(ids_after.count(id) > 0 || IdsAt(b.rows, s + 1).count(id) == 0)
        << "track " << id << " ends at the switch";
  }
  // Metres from the switch on: rows after it have ground columns, the 2D
  // warm-up has none.
  for (const core::MotRow& r : a.rows) {
    if (r.frame < early) {
      EXPECT_FALSE(r.world_x.has_value()) << "frame " << r.frame;
    }
    if (r.frame > s + 5) {
      EXPECT_TRUE(r.world_x.has_value()) << "frame " << r.frame;
    }
  }
}

}  // namespace
}  // namespace moana::cli
