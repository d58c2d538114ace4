// The tracker reads its older snapshot versions. A stream stored by an
// older server (a database kept across an upgrade) resumes from a version 1
// or 2 snapshot; no such snapshot is checked in, so this test writes them
// from a version 3 one by the layouts of core/tracker/tracker.cc's
// Snapshot() (version 1: commit 387b7b7, before 2e939cc added each target's
// output filter as version 2; version 3 appended the score gate, the camera
// check, the 2D pixel-scale boxes and the camera-motion state):
//
//   "MOTS", u32 version, i32 samples per cell, i64 next id, i64 last frame,
//   f64 last t, u8 started, f64 pixel scale, u64[2] rng, i64 frames,
//   i64 confirmed, i64 reidentifications, i64 similarity evaluations,
//   3 x (i64 count, f64 mean, f64 m2), u64 targets, then per target:
//     i64 id, i32 state, f64[6] x, f64[36] P,
//     [v >= 2: f64[6] output x, f64[36] output P],
//     i32 hits, i64 last frame, f64 last t, f64[4] last box, f64 ground x,
//     f64 ground y, f64 last conf, u8 has model, [u64 n, n bytes],
//     u64 pending, pending x 81-byte points;
//   [v >= 3: the score gate .. the camera-motion state],
//   [v >= 4: u8 has self-calibrator (0 here: no self_calibrate), u8 self camera],
//   [v >= 5: the 2D row model: u64 n, n x (f64 row, f64 height), i32 since
//    fit, u8 fitted, f64 a, f64 b, f64 floor; 37 zero bytes when empty].
//
// Little-endian, as the tracker writes it. The test's reader takes a
// version 5 snapshot of a tracker without self-calibration and without the
// row model (row_size_2d off: the trackers that wrote versions 1-4 had none)
// apart by that layout and writes the older versions.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/geometry/camera.h"
#include "core/tracker/tracker.h"
#include "tests/testing/status_matchers.h"

namespace moana::core {
namespace {

using ::moana::testing::IsOk;
using ::moana::testing::StatusIs;
using ::testing::HasSubstr;

// A snapshot cut into the pieces the versions differ by.
struct SnapshotPieces {
  std::string header;  // magic .. target count; the version at bytes 4..7
  struct Target {
    std::string head;    // id, state, x, P
    std::string output;  // output x, output P (versions >= 2)
    std::string rest;    // hits .. pending points
  };
  std::vector<Target> targets;
  std::string tail;  // version 3 state
  std::string v4;    // version 4 state (two zero bytes without self-calibration)
  std::string v5;    // version 5 state (37 zero bytes without a row model)
};

constexpr size_t kEmptyRowModelBytes = 8 + 4 + 1 + 3 * 8;

constexpr size_t kHeaderBytes = 4 + 4 + 4 + 8 + 8 + 8 + 1 + 8 + 16 + 4 * 8 + 3 * 24 + 8;
constexpr size_t kFilterBytes = 6 * 8 + 36 * 8;
constexpr size_t kTargetHeadBytes = 8 + 4 + kFilterBytes;
constexpr size_t kTargetFixedBytes = 4 + 8 + 8 + 4 * 8 + 8 + 8 + 8 + 1;
constexpr size_t kPointBytes = 8 + 8 + 8 + 4 * 8 + 8 + 8 + 8 + 1;

template <typename T>
T At(const std::string& s, size_t at) {
  T v{};
  if (at + sizeof(T) <= s.size()) std::memcpy(&v, s.data() + at, sizeof(T));
  return v;
}

// Cuts a version 2 to 5 snapshot (4 and 5: of a tracker without
// self-calibration nor row model); false when it does not follow the layout.
bool Cut(const std::string& s, SnapshotPieces* out) {
  if (s.size() < kHeaderBytes || s.compare(0, 4, "MOTS") != 0) return false;
  const uint32_t version = At<uint32_t>(s, 4);
  if (version < 2) return false;
  out->header = s.substr(0, kHeaderBytes);
  const uint64_t n = At<uint64_t>(s, kHeaderBytes - 8);
  size_t at = kHeaderBytes;
  for (uint64_t i = 0; i < n; ++i) {
    SnapshotPieces::Target t;
    if (at + kTargetHeadBytes + kFilterBytes + kTargetFixedBytes > s.size()) return false;
    t.head = s.substr(at, kTargetHeadBytes);
    at += kTargetHeadBytes;
    t.output = s.substr(at, kFilterBytes);
    at += kFilterBytes;
    const size_t rest_begin = at;
    at += kTargetFixedBytes;
    if (s[at - 1] != 0) at += 8 + At<uint64_t>(s, at);  // the appearance model
    const uint64_t pending = At<uint64_t>(s, at);
    at += 8 + pending * kPointBytes;
    if (at > s.size()) return false;
    t.rest = s.substr(rest_begin, at - rest_begin);
    out->targets.push_back(std::move(t));
  }
  out->tail = version >= 3 ? s.substr(at) : std::string();
  if (version >= 5) {
    const std::string empty(kEmptyRowModelBytes, '\0');
    if (out->tail.size() < empty.size() ||
        out->tail.compare(out->tail.size() - empty.size(), empty.size(), empty) != 0) {
      return false;
    }
    out->v5 = empty;
    out->tail.resize(out->tail.size() - empty.size());
  }
  if (version >= 4) {
    if (out->tail.size() < 2 || out->tail.compare(out->tail.size() - 2, 2, std::string(2, '\0')) != 0) {
      return false;
    }
    out->v4 = out->tail.substr(out->tail.size() - 2);
    out->tail.resize(out->tail.size() - 2);
  }
  return true;
}

// The snapshot of `pieces` as version 1 to 5 would write it.
std::string Write(const SnapshotPieces& pieces, uint32_t version) {
  std::string out = pieces.header;
  std::memcpy(out.data() + 4, &version, sizeof version);
  for (const SnapshotPieces::Target& t : pieces.targets) {
    out += t.head;
    if (version >= 2) out += t.output;
    out += t.rest;
  }
  if (version >= 3) out += pieces.tail;
  if (version >= 4) out += pieces.v4;
  if (version >= 5) out += pieces.v5;
  return out;
}

std::string AsVersion(const std::string& snapshot, uint32_t version) {
  SnapshotPieces pieces;
  EXPECT_TRUE(Cut(snapshot, &pieces)) << "the snapshot does not follow the documented layout";
  return Write(pieces, version);
}

// The options of a tracker as versions 1-4 knew it: no 2D row model.
TrackerOptions Options() {
  TrackerOptions o = TrackerOptions::Tuned();
  o.use_appearance = false;
  o.frame_rate_hz = 10;
  o.row_size_2d = false;
  return o;
}

// Frame f of three people walking; they come nearer the camera, so their
// boxes grow (a 2D pixel scale taken again from later boxes is another).
FrameInput WalkersFrame(int f) {
  FrameInput in;
  in.frame_index = f;
  in.timestamp_s = (f - 1) * 0.1;
  for (int k = 0; k < 3; ++k) {
    const double h = 60 + 1.5 * f + 10 * k;
    in.detections.push_back({{40.0 + 90 * k + 2.0 * f, 30.0 + 1.2 * f, 0.4 * h, h}, 50.0 + k, -1});
  }
  return in;
}

std::vector<StepResult> RunFrames(Tracker& t, int first, int last) {
  std::vector<StepResult> out;
  for (int f = first; f <= last; ++f) {
    absl::StatusOr<StepResult> r = t.Step(WalkersFrame(f));
    EXPECT_THAT(r, IsOk()) << "frame " << f;
    if (r.ok()) out.push_back(*std::move(r));
  }
  return out;
}

// Every point and outcome, exactly.
void ExpectSameResults(const std::vector<StepResult>& a, const std::vector<StepResult>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a[i].points.size(), b[i].points.size()) << "step " << i;
    for (size_t k = 0; k < a[i].points.size(); ++k) {
      const TrackPoint& p = a[i].points[k];
      const TrackPoint& q = b[i].points[k];
      EXPECT_EQ(p.track_id, q.track_id) << "step " << i << " point " << k;
      EXPECT_EQ(p.frame_index, q.frame_index) << "step " << i << " point " << k;
      EXPECT_EQ(p.ground_m.x(), q.ground_m.x()) << "step " << i << " point " << k;
      EXPECT_EQ(p.ground_m.y(), q.ground_m.y()) << "step " << i << " point " << k;
    }
    ASSERT_EQ(a[i].detections.size(), b[i].detections.size());
    for (size_t k = 0; k < a[i].detections.size(); ++k) {
      EXPECT_EQ(a[i].detections[k].track_id, b[i].detections[k].track_id)
          << "step " << i << " detection " << k;
    }
  }
}

class TrackerSnapshotTest : public ::testing::TestWithParam<uint32_t> {};

// A 2D stream (no camera) stored by an older server: restored from its
// version 1 or 2 snapshot it goes on exactly as the tracker the snapshot was
// taken from, with the same identities and the same pseudo-metre scale.
TEST_P(TrackerSnapshotTest, OlderVersionRestoresAndContinuesExactly) {
  const uint32_t version = GetParam();
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<Tracker> original, Tracker::Create(Options(), nullptr));
  const std::vector<StepResult> before = RunFrames(*original, 1, 20);
  ASSERT_FALSE(before.back().points.empty()) << "no track confirmed in 20 frames";
  const std::string old = AsVersion(original->Snapshot(), version);
  ASSERT_EQ(At<uint32_t>(old, 4), version);

  ASSERT_OK_AND_ASSIGN(std::unique_ptr<Tracker> restored,
                       Tracker::Restore(Options(), nullptr, old));
  EXPECT_EQ(restored->last_frame_index(), 20);
  EXPECT_EQ(restored->Stats().frames, original->Stats().frames);
  EXPECT_EQ(restored->Stats().active_targets, original->Stats().active_targets);
  // Everything the old version holds is read back where it belongs.
  EXPECT_EQ(AsVersion(restored->Snapshot(), version), old);

  const std::vector<StepResult> expected = RunFrames(*original, 21, 45);
  const std::vector<StepResult> continued = RunFrames(*restored, 21, 45);
  ExpectSameResults(expected, continued);
}

// Version 1 has no output filter: each target's starts as its association
// filter (what the tracker did before version 2 existed).
TEST(TrackerSnapshotVersionOneTest, OutputFilterStartsFromTheAssociationFilter) {
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<Tracker> original, Tracker::Create(Options(), nullptr));
  RunFrames(*original, 1, 12);
  const std::string v1 = AsVersion(original->Snapshot(), 1);
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<Tracker> restored, Tracker::Restore(Options(), nullptr, v1));
  SnapshotPieces pieces;
  ASSERT_TRUE(Cut(restored->Snapshot(), &pieces));
  ASSERT_FALSE(pieces.targets.empty());
  for (const SnapshotPieces::Target& t : pieces.targets) {
    EXPECT_EQ(t.output, t.head.substr(8 + 4)) << "target " << At<int64_t>(t.head, 0);
  }
}

TEST(TrackerSnapshotVersionOneTest, WithACameraItIsInUseWithoutTheCheck) {
  // A camera 5 m up at the origin looking along +Y, 30 degrees down.
  const double c = std::cos(M_PI / 6), s = std::sin(M_PI / 6);
  Eigen::Matrix3d k_times_r;
  k_times_r << 600, 0, 0, 0, -600 * s, -600 * c, 0, c, -s;
  k_times_r.row(0) += 320 * k_times_r.row(2);
  k_times_r.row(1) += 240 * k_times_r.row(2);
  Eigen::Matrix<double, 3, 4> p;
  p.leftCols<3>() = k_times_r;
  p.col(3) = -k_times_r * Eigen::Vector3d(0, 0, 5);
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<Camera> cam, MakeProjectionCamera(p, 640, 480));
  std::shared_ptr<const Camera> camera(std::move(cam));
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<Tracker> original, Tracker::Create(Options(), camera));
  RunFrames(*original, 1, 5);
  const std::string v1 = AsVersion(original->Snapshot(), 1);
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<Tracker> restored, Tracker::Restore(Options(), camera, v1));
  EXPECT_EQ(restored->camera_status().state, CameraState::kInUse);
  EXPECT_EQ(restored->last_frame_index(), 5);
  EXPECT_THAT(restored->Step(WalkersFrame(6)), IsOk());
  // Taken with a camera, restored without one: refused.
  EXPECT_THAT(Tracker::Restore(Options(), nullptr, AsVersion(original->Snapshot(), 3)),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("camera")));
}

TEST(TrackerSnapshotVersionOneTest, CutShortOrWithTrailingBytesIsRefused) {
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<Tracker> original, Tracker::Create(Options(), nullptr));
  RunFrames(*original, 1, 12);
  const std::string v1 = AsVersion(original->Snapshot(), 1);
  EXPECT_THAT(Tracker::Restore(Options(), nullptr, v1.substr(0, v1.size() - 1)),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("tracker snapshot")));
  EXPECT_THAT(Tracker::Restore(Options(), nullptr, v1 + "x"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("trailing bytes")));
  std::string v6 = v1;
  v6[4] = 6;
  EXPECT_THAT(Tracker::Restore(Options(), nullptr, v6),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("version 6")));
}

TEST(TrackerSnapshotCurrentVersionTest, RestoredTrackerWritesTheSameBytes) {
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<Tracker> original, Tracker::Create(Options(), nullptr));
  RunFrames(*original, 1, 20);
  const std::string current = original->Snapshot();
  ASSERT_EQ(At<uint32_t>(current, 4), 5u) << "a new snapshot version: extend this test's layout";
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<Tracker> restored,
                       Tracker::Restore(Options(), nullptr, current));
  EXPECT_EQ(restored->Snapshot(), current);
}

// With the 2D row model (the default): its samples and fit travel in the
// snapshot, and the restored stream goes on exactly.
TEST(TrackerSnapshotCurrentVersionTest, TheRowModelIsRestoredAndGoesOnExactly) {
  TrackerOptions o = Options();
  o.row_size_2d = true;
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<Tracker> original, Tracker::Create(o, nullptr));
  RunFrames(*original, 1, 40);  // 120 boxes: the model is fitted
  const std::string current = original->Snapshot();
  SnapshotPieces pieces;
  EXPECT_FALSE(Cut(current, &pieces)) << "the row model should hold samples";
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<Tracker> restored, Tracker::Restore(o, nullptr, current));
  EXPECT_EQ(restored->Snapshot(), current);
  ExpectSameResults(RunFrames(*original, 41, 70), RunFrames(*restored, 41, 70));
  // A cut-short row model is refused, naming the snapshot.
  EXPECT_THAT(Tracker::Restore(o, nullptr, current.substr(0, current.size() - 9)),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("tracker snapshot")));
}

INSTANTIATE_TEST_SUITE_P(Versions, TrackerSnapshotTest, ::testing::Values(1u, 2u, 3u, 4u, 5u),
                         [](const ::testing::TestParamInfo<uint32_t>& info) {
                           return absl::StrCat("V", info.param);
                         });

}  // namespace
}  // namespace moana::core
