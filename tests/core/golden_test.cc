// Whole-sequence golden tests: the tracker on sequences the project renders
// itself (the `ci` preset of moana synth, three seeds), scored by our own
// evaluator. The floors are the figures measured when the test was written,
// less a margin; a change that makes tracking worse fails here.
//
// The same checks on the real MOTChallenge sequences run when
// MOANA_DATA_DIR has them, and skip, saying so, when it does not.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "core/cli/track_command.h"
#include "core/eval/mot_metrics.h"
#include "core/synth/synth.h"
#include "opencv2/imgcodecs.hpp"
#include "tests/testing/render_once.h"
#include "tests/testing/status_matchers.h"

namespace moana {
namespace {

namespace fs = std::filesystem;

// Floors: measured figures (see each) less a margin of about 3 points.
struct Floor {
  double mota, idf1, hota;
  int64_t idsw;
  double mota_3d;
};
// ci seeds 1-3 combined, tuned profile, measured: MOTA 85.0, IDF1 91.7,
// HOTA 72.5, 2 ID switches, ground MOTA 87.1. (Ground MOTA was 91.3 with
// the old absolute ACF score limits; the stream-relative limits ignore the
// lowest tenth of ci's boxes, which with ci's few false positives are true
// but half-hidden people. On PETS09-S2L1 + TUD-Stadtmitte the same change
// raised ground MOTA from 77.9 to 79.2: BENCHMARKS.md.)
constexpr Floor kFull = {0.82, 0.88, 0.69, 6, 0.84};
// Motion-only, measured: MOTA 84.6, IDF1 89.0, HOTA 70.7, 2 ID switches.
constexpr Floor kMotion = {0.81, 0.86, 0.67, 6, 0.85};
// PETS09-S2L1 + TUD-Stadtmitte combined, full MOANA, measured: 2D MOTA 77.7,
// IDF1 75.9, HOTA 53.1; ground MOTA 76.0.
constexpr Floor kReal = {0.74, 0.72, 0.50, 1000, 0.72};

struct Loaded {
  core::Sequence seq;
  std::shared_ptr<const core::Camera> camera;
  std::vector<core::MotRow> gt;
};

Loaded Load(const std::string& dir) {
  Loaded l;
  auto seq = core::LoadSequence(dir);
  EXPECT_TRUE(seq.ok()) << seq.status();
  l.seq = *seq;
  std::string how;
  auto cam = cli::ChooseCamera(l.seq, "", &how);
  EXPECT_TRUE(cam.ok()) << cam.status();
  l.camera = *cam;
  auto gt = core::ReadMotFile(l.seq.ground_truth_path, core::MotFileKind::kGroundTruth);
  EXPECT_TRUE(gt.ok()) << gt.status();
  l.gt = *gt;
  return l;
}

// Renders the ci preset with `seed` once per test binary run.
std::string SynthDir(int seed) {
  const std::string dir = std::string(MOANA_TEST_TMPDIR) + "/golden/ci-" + std::to_string(seed);
  auto options = core::SynthPreset("ci");
  EXPECT_TRUE(options.ok());
  options->seed = static_cast<uint64_t>(seed);
  const absl::Status st = testing::RenderOnce(*options, dir);
  EXPECT_TRUE(st.ok()) << st;
  return dir;
}

struct Scores {
  core::eval::SequenceMetrics m2d, m3d;
};

Scores TrackAndScore(const std::vector<std::string>& dirs, bool appearance,
                     std::vector<std::vector<core::MotRow>>* rows_out = nullptr) {
  std::vector<core::eval::SequenceMetrics> m2, m3;
  for (const std::string& dir : dirs) {
    Loaded l = Load(dir);
    core::TrackerOptions o = core::TrackerOptions::Tuned();
    o.frame_rate_hz = l.seq.info.frame_rate;
    o.use_appearance = appearance;
    auto run = cli::TrackSequence(l.seq, o, l.camera, appearance, false);
    EXPECT_TRUE(run.ok()) << run.status();
    if (!run.ok()) return {};
    if (rows_out) rows_out->push_back(run->rows);
    core::eval::EvalOptions e;
    e.seq_length = l.seq.info.seq_length;
    auto a = core::eval::EvaluateSequence(l.gt, run->rows, e);
    EXPECT_TRUE(a.ok()) << a.status();
    m2.push_back(*a);
    e.ground_plane = true;
    auto b = core::eval::EvaluateSequence(l.gt, run->rows, e);
    EXPECT_TRUE(b.ok()) << b.status();
    m3.push_back(*b);
  }
  return {core::eval::Combine(m2), core::eval::Combine(m3)};
}

std::vector<std::string> SynthDirs() { return {SynthDir(1), SynthDir(2), SynthDir(3)}; }

TEST(GoldenTest, FullMoanaOnGeneratedSequencesStaysAboveItsFloor) {
  const Scores s = TrackAndScore(SynthDirs(), /*appearance=*/true);
  std::printf("full: MOTA %.4f IDF1 %.4f HOTA %.4f IDSW %lld MOTA3D %.4f\n", s.m2d.mota, s.m2d.idf1,
              s.m2d.hota, static_cast<long long>(s.m2d.idsw), s.m3d.mota);
  EXPECT_GE(s.m2d.mota, kFull.mota);
  EXPECT_GE(s.m2d.idf1, kFull.idf1);
  EXPECT_GE(s.m2d.hota, kFull.hota);
  EXPECT_LE(s.m2d.idsw, kFull.idsw);
  EXPECT_GE(s.m3d.mota, kFull.mota_3d);
}

TEST(GoldenTest, MotionOnlyOnGeneratedSequencesStaysAboveItsFloor) {
  const Scores s = TrackAndScore(SynthDirs(), /*appearance=*/false);
  std::printf("motion: MOTA %.4f IDF1 %.4f HOTA %.4f IDSW %lld MOTA3D %.4f\n", s.m2d.mota,
              s.m2d.idf1, s.m2d.hota, static_cast<long long>(s.m2d.idsw), s.m3d.mota);
  EXPECT_GE(s.m2d.mota, kMotion.mota);
  EXPECT_GE(s.m2d.idf1, kMotion.idf1);
  EXPECT_LE(s.m2d.idsw, kMotion.idsw);
}

TEST(GoldenTest, SameInputAndOptionsGiveIdenticalResults) {
  std::vector<std::vector<core::MotRow>> a, b;
  TrackAndScore({SynthDir(1)}, true, &a);
  TrackAndScore({SynthDir(1)}, true, &b);
  ASSERT_EQ(a.size(), 1u);
  ASSERT_EQ(b.size(), 1u);
  const std::string pa = std::string(MOANA_TEST_TMPDIR) + "/golden/a.txt";
  const std::string pb = std::string(MOANA_TEST_TMPDIR) + "/golden/b.txt";
  ASSERT_OK(core::WriteMotFile(pa, a[0]));
  ASSERT_OK(core::WriteMotFile(pb, b[0]));
  std::ifstream fa(pa), fb(pb);
  const std::string sa((std::istreambuf_iterator<char>(fa)), {});
  const std::string sb((std::istreambuf_iterator<char>(fb)), {});
  EXPECT_FALSE(sa.empty());
  EXPECT_EQ(sa, sb);
}

std::vector<std::string> RealDirs() {
  const std::string root = MOANA_DATA_DIR;
  std::vector<std::string> dirs;
  for (const char* name : {"PETS09-S2L1", "TUD-Stadtmitte"}) {
    if (fs::exists(root + "/" + name + "/seqinfo.ini")) dirs.push_back(root + "/" + name);
  }
  return dirs;
}

TEST(GoldenRealDataTest, FullMoanaOnMotChallengeStaysAboveItsFloor) {
  const std::vector<std::string> dirs = RealDirs();
  if (dirs.size() != 2) {
    GTEST_SKIP() << "MOTChallenge sequences not found under " << MOANA_DATA_DIR
                 << " (set -DMOANA_DATA_DIR=...): real-data golden test skipped";
  }
  const Scores s = TrackAndScore(dirs, /*appearance=*/true);
  EXPECT_GE(s.m2d.mota, kReal.mota);
  EXPECT_GE(s.m2d.idf1, kReal.idf1);
  EXPECT_GE(s.m3d.mota, kReal.mota_3d);
}

}  // namespace
}  // namespace moana

namespace moana {
namespace {

// Runs frames [first, last] of `l` through `tracker`, appending points.
void RunFrames(core::Tracker& tracker, const Loaded& l, int first, int last,
               std::vector<core::TrackPoint>& points) {
  const auto by_frame = core::GroupByFrame(l.seq.detections);
  for (int f = first; f <= last; ++f) {
    cv::Mat image = cv::imread(core::FramePath(l.seq, f), cv::IMREAD_COLOR);
    ASSERT_FALSE(image.empty());
    core::FrameInput in;
    in.frame_index = f;
    in.timestamp_s = (f - 1) / l.seq.info.frame_rate;
    in.image = &image;
    auto it = by_frame.find(f);
    if (it != by_frame.end()) {
      for (const core::MotRow& r : it->second) in.detections.push_back({r.box, r.conf, -1});
    }
    auto r = tracker.Step(in);
    ASSERT_TRUE(r.ok()) << r.status();
    points.insert(points.end(), r->points.begin(), r->points.end());
  }
}

TEST(SnapshotTest, RestoredTrackerContinuesExactlyAsTheOriginal) {
  Loaded l = Load(SynthDir(2));
  core::TrackerOptions o = core::TrackerOptions::Tuned();
  o.frame_rate_hz = l.seq.info.frame_rate;
  const int n = l.seq.info.seq_length, half = n / 2;
  ASSERT_OK_AND_ASSIGN(auto original, core::Tracker::Create(o, l.camera));
  std::vector<core::TrackPoint> first_half, reference_rest, restored_rest;
  RunFrames(*original, l, 1, half, first_half);
  const std::string snapshot = original->Snapshot();
  EXPECT_EQ(original->last_frame_index(), half);
  RunFrames(*original, l, half + 1, n, reference_rest);

  ASSERT_OK_AND_ASSIGN(auto restored, core::Tracker::Restore(o, l.camera, snapshot));
  EXPECT_EQ(restored->last_frame_index(), half);
  RunFrames(*restored, l, half + 1, n, restored_rest);
  ASSERT_FALSE(reference_rest.empty());
  ASSERT_EQ(restored_rest.size(), reference_rest.size());
  for (size_t i = 0; i < reference_rest.size(); ++i) {
    EXPECT_EQ(restored_rest[i].track_id, reference_rest[i].track_id) << i;
    EXPECT_EQ(restored_rest[i].frame_index, reference_rest[i].frame_index) << i;
    EXPECT_EQ(restored_rest[i].box, reference_rest[i].box) << i;
    EXPECT_EQ(restored_rest[i].ground_m, reference_rest[i].ground_m) << i;
  }
  // The restored tracker's own snapshot is the original's state, byte for byte.
  ASSERT_OK_AND_ASSIGN(auto again, core::Tracker::Restore(o, l.camera, snapshot));
  EXPECT_EQ(again->Snapshot(), snapshot);
}

TEST(SnapshotTest, RejectsForeignTruncatedAndMismatchedSnapshots) {
  Loaded l = Load(SynthDir(1));
  core::TrackerOptions o = core::TrackerOptions::Tuned();
  o.frame_rate_hz = l.seq.info.frame_rate;
  ASSERT_OK_AND_ASSIGN(auto t, core::Tracker::Create(o, l.camera));
  std::vector<core::TrackPoint> points;
  RunFrames(*t, l, 1, 20, points);
  const std::string snapshot = t->Snapshot();
  using ::moana::testing::StatusIs;
  using ::testing::HasSubstr;
  EXPECT_THAT(core::Tracker::Restore(o, l.camera, "hello world"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("not a MOANA")));
  EXPECT_THAT(core::Tracker::Restore(o, l.camera, snapshot.substr(0, snapshot.size() / 2)),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("truncated")));
  core::TrackerOptions other = o;
  other.frame_rate_hz = 25;  // another n
  EXPECT_THAT(core::Tracker::Restore(other, l.camera, snapshot),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("appearance options")));
}

}  // namespace
}  // namespace moana
