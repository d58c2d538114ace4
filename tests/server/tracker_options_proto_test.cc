// The proto mapping of the tracker options (proto/tracker_options_proto.h)
// against the options table: both list the same fields, every field makes
// the trip core -> proto -> core exactly, and out-of-bounds values are
// refused naming the field, also by OpenStream.
#include "proto/tracker_options_proto.h"

#include <cmath>
#include <limits>
#include <random>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "core/tracker/tracker_options.h"
#include "server/convert.h"
#include "tests/server/server_test_util.h"
#include "tests/testing/status_matchers.h"

namespace moana::testing {
namespace {

using ::testing::HasSubstr;
using ::testing::IsEmpty;

// A value of `f` drawn within its bounds (infinite ones cut at +/-1e6).
core::OptionValue Draw(const core::OptionField& f, std::mt19937_64& rng) {
  switch (f.type) {
    case core::OptionType::kBool: return rng() % 2 == 1;
    case core::OptionType::kEnum: return static_cast<int64_t>(rng() % f.words.size());
    case core::OptionType::kUint64: return static_cast<uint64_t>(rng());
    default: break;
  }
  const double lo = std::max(f.bounds.min, -1e6), hi = std::min(f.bounds.max, 1e6);
  for (;;) {
    const double x = std::uniform_real_distribution<double>(lo, hi)(rng);
    const core::OptionValue v = f.type == core::OptionType::kDouble
                                    ? core::OptionValue(x)
                                    : core::OptionValue(static_cast<int64_t>(std::llround(x)));
    if (core::CheckOptionBounds(f, v, "").ok()) return v;
  }
}

TEST(TrackerOptionsProtoTest, EveryTableFieldHasAProtoFieldOfItsType) {
  EXPECT_THAT(proto::TableFieldsMissingFromProto(), IsEmpty());
}

TEST(TrackerOptionsProtoTest, EveryProtoFieldIsATableField) {
  EXPECT_THAT(proto::ProtoFieldsMissingFromTable(), IsEmpty());
}

TEST(TrackerOptionsProtoTest, EveryFieldRoundTripsExactlyThroughTheProto) {
  std::mt19937_64 rng(20261);
  for (int draw = 0; draw < 50; ++draw) {
    core::TrackerOptions a;
    for (const core::OptionField& f : core::TrackerOptionFields()) {
      if (f.origin == core::OptionOrigin::kUser) f.set(a, Draw(f, rng));
    }
    if (draw == 0) {  // the extremes
      a.min_score = -std::numeric_limits<double>::infinity();
      a.seed = std::numeric_limits<uint64_t>::max();
      a.eta_d = 1.0 / 3.0;
    }
    core::TrackerOptions b;
    ASSERT_OK(proto::ApplyTrackerOptionsProto(proto::TrackerOptionsToProto(a), "", &b));
    for (const core::OptionField& f : core::TrackerOptionFields()) {
      if (f.origin == core::OptionOrigin::kUser) {
        EXPECT_EQ(f.get(b), f.get(a)) << f.name;
      }
    }
    EXPECT_EQ(core::TrackerOptionsText(b), core::TrackerOptionsText(a));
  }
}

TEST(TrackerOptionsProtoTest, AbsentFieldsKeepTheReceiversValues) {
  core::TrackerOptions o = core::TrackerOptions::Tuned();
  v1::TrackerOptions p;
  p.mutable_camera_motion()->set_probe_every(4);
  ASSERT_OK(proto::ApplyTrackerOptionsProto(p, "", &o));
  core::TrackerOptions want = core::TrackerOptions::Tuned();
  want.camera_motion.probe_every = 4;
  EXPECT_EQ(core::TrackerOptionsText(o), core::TrackerOptionsText(want));
}

TEST(TrackerOptionsProtoTest, OutOfBoundsValuesAreRefusedNamingTheField) {
  core::TrackerOptions o;
  v1::TrackerOptions p;
  p.set_appearance_seconds(1e9);
  EXPECT_THAT(server::ApplyProtoTrackerOptions(p, &o),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("open.options.appearance_seconds: 1000000000 is not in (0, 600]")));
  p.Clear();
  p.mutable_camera_check()->set_boxes(0);
  EXPECT_THAT(server::ApplyProtoTrackerOptions(p, &o),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("open.options.camera_check.boxes: 0 is not in [1, 100000]")));
  p.Clear();
  p.set_tau_s(std::nan(""));
  EXPECT_THAT(server::ApplyProtoTrackerOptions(p, &o),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("open.options.tau_s")));
  p.Clear();
  p.set_occlusion_policy(static_cast<v1::TrackerOptions::OcclusionPolicy>(7));
  EXPECT_THAT(server::ApplyProtoTrackerOptions(p, &o),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("open.options.occlusion_policy: unknown value 7")));
}

TEST(TrackerOptionsProtoTest, OpenStreamRefusesAnOutOfBoundsOptionNamingIt) {
  absl::StatusOr<core::Sequence> seq = LoadCiSequence();
  ASSERT_OK(seq.status());
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer());
  ASSERT_OK_AND_ASSIGN(auto c, t.Client());
  client::ReplayOptions replay;
  replay.stream_id = "bad-options";
  replay.tracker.camera_motion.lk_window_px = 201;
  EXPECT_THAT(client::ReplaySequence(*c, *seq, replay),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("open.options.camera_motion.lk_window_px: 201 is not in [5, 101]")));
}

}  // namespace
}  // namespace moana::testing
