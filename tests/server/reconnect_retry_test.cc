// The transient refusals a reconnecting replay retries (client::
// IsTransientTrackStatus), in process on 127.0.0.1:0: a stream still
// attached to another Track call (ABORTED), a server full for now
// (RESOURCE_EXHAUSTED with the server's retry hint), and the final refusals
// that are never retried. The replays that retry end with the result of an
// uninterrupted offline run.
#include <memory>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/server/server_test_util.h"
#include "tests/testing/status_matchers.h"

namespace moana::testing {
namespace {

using ::testing::HasSubstr;

class ReconnectRetryTest : public ::testing::Test {
 protected:
  void SetUp() override {
    absl::StatusOr<core::Sequence> seq = LoadCiSequence();
    ASSERT_TRUE(seq.ok()) << seq.status();
    seq_ = *std::move(seq);
    absl::StatusOr<std::string> offline =
        OfflineResult(seq_, core::TrackerOptions::Tuned(), true,
                      TestDir("reconnect_retry") + "/offline.txt");
    ASSERT_TRUE(offline.ok()) << offline.status();
    offline_ = *offline;
  }

  core::Sequence seq_;
  std::string offline_;
};

// A second call attaches the stream while the first still holds it: the
// server refuses the open with ABORTED "attached to another Track call". The
// reconnecting replay retries; once the first call has ended (here: on the
// first retry), it resumes after the first call's frames, and the two calls'
// replies together are the offline result.
TEST_F(ReconnectRetryTest, OpenWhileAnotherCallHoldsTheStreamIsRetried) {
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer());
  ASSERT_OK_AND_ASSIGN(auto c, t.Client());
  const std::string id = "held";
  constexpr int kFirst = 20;

  // The first client: frames 1..20, half-closed (the session stays), then it
  // attaches the stream again and holds it.
  client::ReplayOptions replay;
  replay.stream_id = id;
  replay.stop_after_frames = kFirst;
  ASSERT_OK_AND_ASSIGN(client::ReplayResult part1, client::ReplaySequence(*c, seq_, replay));
  ASSERT_EQ(part1.frames_sent, kFirst);
  v1::OpenStream open = SequenceOpen(seq_, id);
  open.set_camera_id(seq_.info.name);
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<client::TrackStream> holder, c->OpenStream(open));
  ASSERT_EQ(holder->opened().last_frame_index(), kFirst);

  // Without reconnecting the refusal is the replay's status.
  replay.stop_after_frames = 0;
  EXPECT_THAT(client::ReplaySequence(*c, seq_, replay),
              StatusIs(absl::StatusCode::kAborted, HasSubstr("attached to another Track call")));

  std::vector<absl::Status> refusals;
  replay.reconnect_timeout_s = 60;
  replay.on_retry = [&](const absl::Status& st, int retry) {
    refusals.push_back(st);
    if (retry == 1) {
      EXPECT_OK(holder->Finish());  // the first call ends: it detaches
    }
  };
  ASSERT_OK_AND_ASSIGN(client::ReplayResult part2, client::ReplaySequence(*c, seq_, replay));
  ASSERT_GE(refusals.size(), 1u);
  EXPECT_THAT(refusals[0],
              StatusIs(absl::StatusCode::kAborted, HasSubstr("attached to another Track call")));
  EXPECT_EQ(part2.open_retries, static_cast<int>(refusals.size()));
  EXPECT_EQ(part2.reconnects, 0);
  EXPECT_TRUE(part2.opened.resumed());
  EXPECT_EQ(part2.opened.last_frame_index(), kFirst);
  EXPECT_EQ(part2.frames_sent, seq_.info.seq_length - kFirst);
  EXPECT_EQ(part2.frames_rejected, 0);
  std::vector<v1::TrackPoint> combined = part1.points;
  combined.insert(combined.end(), part2.points.begin(), part2.points.end());
  EXPECT_EQ(ResultFileBytes(client::PointsToRows(combined), "reconnect_retry", "held.txt"),
            offline_);
}

// A server at max_streams refuses a new stream with RESOURCE_EXHAUSTED and
// its retry hint (trailing metadata moana-retry-after-ms): the reconnecting
// replay waits at least that long and retries until a stream has closed.
TEST_F(ReconnectRetryTest, FullServerWithRetryHintIsRetriedUntilAStreamCloses) {
  server::ServerOptions options = TestOptions();
  options.max_streams = 1;
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer(options));
  ASSERT_OK_AND_ASSIGN(auto c, t.Client());
  v1::OpenStream other = SequenceOpen(seq_, "other");
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<client::TrackStream> holder, c->OpenStream(other));

  client::ReplayOptions replay;
  replay.stream_id = "waits";
  absl::StatusOr<client::ReplayResult> refused = client::ReplaySequence(*c, seq_, replay);
  EXPECT_THAT(refused, StatusIs(absl::StatusCode::kResourceExhausted, HasSubstr("max_streams 1")));
  EXPECT_EQ(client::RetryAfterMs(refused.status()), 1000);

  int retries = 0;
  replay.reconnect_timeout_s = 60;
  replay.on_retry = [&](const absl::Status& st, int retry) {
    ++retries;
    EXPECT_THAT(st, StatusIs(absl::StatusCode::kResourceExhausted, HasSubstr("max_streams")));
    if (retry == 1) {
      EXPECT_OK(holder->Finish());
      EXPECT_OK(c->CloseStream("other").status());
    }
  };
  ASSERT_OK_AND_ASSIGN(client::ReplayResult r, client::ReplaySequence(*c, seq_, replay));
  EXPECT_GE(retries, 1);
  EXPECT_FALSE(r.opened.resumed());
  EXPECT_EQ(r.frames_sent, seq_.info.seq_length);
  EXPECT_EQ(ResultFileBytes(r.rows, "reconnect_retry", "full.txt"), offline_);
}

// Final refusals end a reconnecting replay at once: never a retry.
TEST_F(ReconnectRetryTest, FinalRefusalsAreNeverRetried) {
  server::ServerOptions options = TestOptions();
  options.tokens = {{"tok", "lab"}};
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer(options));
  int retries = 0;
  client::ReplayOptions replay;
  replay.reconnect_timeout_s = 60;
  replay.on_retry = [&](const absl::Status&, int) { ++retries; };

  ASSERT_OK_AND_ASSIGN(auto anonymous, t.Client());
  replay.stream_id = "a";
  EXPECT_THAT(client::ReplaySequence(*anonymous, seq_, replay),
              StatusIs(absl::StatusCode::kUnauthenticated, HasSubstr("authorization")));
  ASSERT_OK_AND_ASSIGN(auto c, t.Client("tok"));
  replay.stream_id = "bad id";
  EXPECT_THAT(client::ReplaySequence(*c, seq_, replay),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("open.stream_id")));
  replay.stream_id = "a";
  replay.site = "elsewhere";
  EXPECT_THAT(client::ReplaySequence(*c, seq_, replay),
              StatusIs(absl::StatusCode::kPermissionDenied, HasSubstr("open.site")));
  EXPECT_EQ(retries, 0);
}

TEST(IsTransientTrackStatusTest, TheDocumentedTable) {
  using client::IsTransientTrackStatus;
  using client::TrackPhase;
  absl::Status hinted = absl::ResourceExhaustedError("max_streams 1 streams are open");
  hinted.SetPayload(client::kRetryAfterPayload, absl::Cord("250"));
  EXPECT_EQ(client::RetryAfterMs(hinted), 250);
  EXPECT_EQ(client::RetryAfterMs(absl::ResourceExhaustedError("big")), -1);
  for (TrackPhase phase : {TrackPhase::kOpen, TrackPhase::kFrames}) {
    const bool open = phase == TrackPhase::kOpen;
    EXPECT_TRUE(IsTransientTrackStatus(absl::UnavailableError("x"), phase));
    EXPECT_TRUE(IsTransientTrackStatus(absl::DeadlineExceededError("x"), phase));
    EXPECT_EQ(IsTransientTrackStatus(absl::AbortedError("x"), phase), open);
    EXPECT_EQ(IsTransientTrackStatus(hinted, phase), open);
    EXPECT_FALSE(IsTransientTrackStatus(absl::ResourceExhaustedError("big"), phase));
    for (const absl::Status& st :
         {absl::OkStatus(), absl::CancelledError("x"), absl::UnknownError("x"),
          absl::InvalidArgumentError("x"), absl::NotFoundError("x"),
          absl::AlreadyExistsError("x"), absl::PermissionDeniedError("x"),
          absl::UnauthenticatedError("x"), absl::FailedPreconditionError("x"),
          absl::OutOfRangeError("x"), absl::UnimplementedError("x"), absl::InternalError("x"),
          absl::DataLossError("x")}) {
      EXPECT_FALSE(IsTransientTrackStatus(st, phase)) << st;
    }
  }
  // Bounded exponential backoff; the server's hint as the floor, capped.
  EXPECT_DOUBLE_EQ(client::RetryBackoffSeconds(1, -1), 0.1);
  EXPECT_DOUBLE_EQ(client::RetryBackoffSeconds(2, -1), 0.2);
  EXPECT_DOUBLE_EQ(client::RetryBackoffSeconds(5, -1), 1.6);
  EXPECT_DOUBLE_EQ(client::RetryBackoffSeconds(6, -1), 2.0);
  EXPECT_DOUBLE_EQ(client::RetryBackoffSeconds(1000, -1), 2.0);
  EXPECT_DOUBLE_EQ(client::RetryBackoffSeconds(1, 1000), 1.0);
  EXPECT_DOUBLE_EQ(client::RetryBackoffSeconds(1, 3600000), 10.0);
}

}  // namespace
}  // namespace moana::testing
