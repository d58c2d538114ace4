// Replay through the service equals `moana track`, byte for byte, beyond the
// tuned profile the other tests use: the paper profile, every Table IV mode
// on both profiles, and random draws of every option within its bounds (a
// property test with a fixed seed). Options that travel in the proto but
// were dropped or rounded on the way would show here.
#include <algorithm>
#include <cmath>
#include <random>
#include <string>

#include "absl/strings/str_cat.h"
#include "core/common/args.h"
#include "core/tracker/tracker_options.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/server/server_test_util.h"
#include "tests/testing/status_matchers.h"

namespace moana::testing {
namespace {

class ReplayOptionsTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    absl::StatusOr<core::Sequence> seq = LoadCiSequence();
    ASSERT_TRUE(seq.ok()) << seq.status();
    seq_ = new core::Sequence(*std::move(seq));
    absl::StatusOr<TestServer> t = StartServer();
    ASSERT_TRUE(t.ok()) << t.status();
    server_ = new TestServer(*std::move(t));
  }
  static void TearDownTestSuite() {
    if (server_ != nullptr) server_->server->Shutdown();
    delete server_;
    delete seq_;
  }

  // Replays the ci sequence with `options` and expects the offline bytes.
  void ExpectReplayEqualsOffline(const core::TrackerOptions& options, const std::string& name) {
    ASSERT_OK_AND_ASSIGN(auto c, server_->Client());
    client::ReplayOptions replay;
    replay.stream_id = name;
    replay.tracker = options;
    ASSERT_OK_AND_ASSIGN(client::ReplayResult r, client::ReplaySequence(*c, *seq_, replay));
    EXPECT_EQ(r.frames_rejected, 0);
    const std::string dir = TestDir("replay_options");
    const std::string got = dir + "/" + name + ".replay.txt";
    ASSERT_OK(core::WriteMotFile(got, r.rows));
    ASSERT_OK_AND_ASSIGN(std::string offline,
                         OfflineResult(*seq_, options, options.use_appearance,
                                       dir + "/" + name + ".offline.txt"));
    EXPECT_FALSE(offline.empty());
    EXPECT_EQ(ReadAll(got), offline) << name;
  }

  static core::Sequence* seq_;
  static TestServer* server_;
};
core::Sequence* ReplayOptionsTest::seq_ = nullptr;
TestServer* ReplayOptionsTest::server_ = nullptr;

// The options `moana track --profile P --mode M` uses.
core::TrackerOptions FromFlags(const std::string& profile, const std::string& mode) {
  const std::string p = profile, m = mode;
  const char* argv[] = {"--profile", p.c_str(), "--mode", m.c_str()};
  common::Args args;
  EXPECT_OK(args.Parse(4, argv));
  core::TrackerOptions o = core::TrackerOptions::Tuned();
  EXPECT_OK(cli::ApplyTrackerFlags(args, o));
  return o;
}

TEST_F(ReplayOptionsTest, PaperProfileAndEveryTableFourModeReplayAsOffline) {
  for (const char* profile : {"paper", "tuned"}) {
    for (const char* mode :
         {"full", "motion", "no-cross", "no-reid", "no-adaptive", "no-spatial", "rpt"}) {
      SCOPED_TRACE(absl::StrCat(profile, " ", mode));
      ExpectReplayEqualsOffline(FromFlags(profile, mode), absl::StrCat(profile, "-", mode));
    }
  }
}

// A draw near the paper's values: each numeric option uniform in
// [paper / 2, paper x 2] (or the first tenth of its bounds when the paper
// value is 0) cut to its bounds, bools and enums at random; redrawn until
// the rules between fields hold.
core::TrackerOptions RandomOptions(std::mt19937_64& rng, double frame_rate_hz) {
  for (;;) {
    core::TrackerOptions o;
    for (const core::OptionField& f : core::TrackerOptionFields()) {
      if (f.origin != core::OptionOrigin::kUser) continue;
      core::OptionValue v = f.paper;
      if (f.type == core::OptionType::kBool) {
        v = rng() % 2 == 1;
      } else if (f.type == core::OptionType::kEnum) {
        v = static_cast<int64_t>(rng() % f.words.size());
      } else if (f.type == core::OptionType::kUint64) {
        v = static_cast<uint64_t>(rng());
      } else {
        const double p = f.type == core::OptionType::kDouble
                             ? std::get<double>(f.paper)
                             : static_cast<double>(std::get<int64_t>(f.paper));
        if (!std::isfinite(p)) continue;  // no limit stays no limit
        double lo = p / 2, hi = p * 2;
        if (p == 0) lo = f.bounds.min, hi = f.bounds.min + (f.bounds.max - f.bounds.min) / 10;
        lo = std::max(lo, f.bounds.min);
        hi = std::min(hi, f.bounds.max);
        const double x = std::uniform_real_distribution<double>(lo, hi)(rng);
        v = f.type == core::OptionType::kDouble
                ? core::OptionValue(x)
                : core::OptionValue(static_cast<int64_t>(std::llround(x)));
        if (!core::CheckOptionBounds(f, v, "").ok()) v = f.paper;
      }
      f.set(o, v);
    }
    core::TrackerOptions check = o;
    check.frame_rate_hz = frame_rate_hz;
    if (check.Validate().ok()) return o;
  }
}

TEST_F(ReplayOptionsTest, RandomOptionsWithinBoundsReplayAsOffline) {
  std::mt19937_64 rng(4242);
  for (int draw = 0; draw < 4; ++draw) {
    const core::TrackerOptions o = RandomOptions(rng, seq_->info.frame_rate);
    SCOPED_TRACE(core::TrackerOptionsText(o));
    ExpectReplayEqualsOffline(o, absl::StrCat("random-", draw));
  }
}

}  // namespace
}  // namespace moana::testing
