// What one client can hold of the server, in process on 127.0.0.1:0: a
// site's streams are capped by max_streams_per_site, so it cannot take every
// one of max_streams; with a database a detached stream is released from
// memory after detached_release_s and resumes exactly where it was; a client
// that stops reading its replies is cut off after write_timeout_s and its
// stream detached.
//
// Counts and events, not times: the waits below poll for an event with a
// generous bound, and what is checked is the event and its effects.
#include <atomic>
#include <chrono>
#include <filesystem>
#include <functional>
#include <thread>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/server/server_test_util.h"
#include "tests/testing/status_matchers.h"

namespace moana::testing {
namespace {

using ::testing::HasSubstr;

class StreamLimitsTest : public CiDbTest {
 protected:
  StreamLimitsTest() : CiDbTest("stream_limits") {}

  // Frame `f` (any f >= 1): the sequence's frame ((f - 1) mod length) + 1,
  // with increasing index and timestamp.
  v1::Frame MakeFrame(int f, bool with_image = true) const {
    return SequenceFrame(seq_, f, with_image);
  }

  v1::OpenStream MakeOpen(const std::string& id) const {
    return SequenceOpen(seq_, id);
  }

  // Polls `done` every 10 ms for up to 20 s.
  static bool Eventually(const std::function<bool()>& done) {
    for (int i = 0; i < 2000; ++i) {
      if (done()) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return done();
  }

};

TEST_F(StreamLimitsTest, OneSiteCannotTakeTheStreamsOfTheOthers) {
  server::ServerOptions options = TestOptions();
  options.max_streams = 4;
  options.max_streams_per_site = 2;
  options.tokens = {{"token-a", "site-a"}, {"token-b", "site-b"}};
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer(options));
  ASSERT_OK_AND_ASSIGN(auto a, t.Client("token-a"));
  ASSERT_OK_AND_ASSIGN(auto b, t.Client("token-b"));
  ASSERT_OK_AND_ASSIGN(auto a1, a->OpenStream(MakeOpen("a1")));
  ASSERT_OK_AND_ASSIGN(auto a2, a->OpenStream(MakeOpen("a2")));
  EXPECT_THAT(a->OpenStream(MakeOpen("a3")),
              StatusIs(absl::StatusCode::kResourceExhausted,
                       ::testing::AllOf(HasSubstr("max_streams_per_site 2"), HasSubstr("site-a"))));
  // A detached stream still counts (it holds its session) ...
  EXPECT_OK(a2->Finish());
  EXPECT_THAT(a->OpenStream(MakeOpen("a3")),
              StatusIs(absl::StatusCode::kResourceExhausted, HasSubstr("max_streams_per_site")));
  // ... and resuming it takes no new room.
  ASSERT_OK_AND_ASSIGN(a2, a->OpenStream(MakeOpen("a2")));
  EXPECT_TRUE(a2->opened().resumed());
  // The other site still has its share.
  ASSERT_OK_AND_ASSIGN(auto b1, b->OpenStream(MakeOpen("b1")));
  ASSERT_OK_AND_ASSIGN(auto b2, b->OpenStream(MakeOpen("b2")));
  ASSERT_OK_AND_ASSIGN(v1::ServerStatus status, a->GetServerStatus());
  EXPECT_EQ(status.open_streams(), 4);

  server::ServerOptions parsed;
  ASSERT_OK(server::ApplyConfigText(
      "max_streams_per_site = 8\ndetached_release_s = 5\n", "site.conf", &parsed));
  EXPECT_EQ(parsed.max_streams_per_site, 8);
  EXPECT_EQ(parsed.detached_release_s, 5);
  EXPECT_OK(parsed.Validate());
  parsed.max_streams_per_site = -1;
  EXPECT_THAT(parsed.Validate(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("max_streams_per_site")));
}

// With a database a detached stream's session is released from memory (it
// no longer counts against max_streams); opening it again restores it from
// the snapshot taken at its last frame, and the whole run is byte-identical
// to one uninterrupted offline run.
TEST_F(StreamLimitsTest, ADetachedStreamIsReleasedAndResumesExactlyWhereItWas) {
  server::ServerOptions options = TestOptions();
  options.db_path = db_path_;
  options.max_streams = 1;
  options.detached_release_s = 0.1;
  options.snapshot_interval_frames = 7;  // the last periodic snapshot is not at frame 25
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s, server::MoanaServer::Start(options));
  ASSERT_OK_AND_ASSIGN(auto c, Connect(*s));
  std::vector<v1::TrackPoint> points;
  {
    ASSERT_OK_AND_ASSIGN(auto stream, c->OpenStream(MakeOpen("released")));
    for (int f = 1; f <= 25; ++f) {
      ASSERT_OK_AND_ASSIGN(v1::FrameResult r, stream->Send(MakeFrame(f)));
      ASSERT_FALSE(r.has_error()) << r.error().message();
      points.insert(points.end(), r.points().begin(), r.points().end());
    }
    EXPECT_OK(stream->Finish());  // the client hangs up: detached
  }
  ASSERT_TRUE(Eventually([&] {
    absl::StatusOr<v1::ServerStatus> status = c->GetServerStatus();
    return status.ok() && status->open_streams() == 0;
  })) << "the detached stream was never released";
  EXPECT_THAT(c->DescribeStream("released"), StatusIs(absl::StatusCode::kNotFound, ::testing::_));
  // Its slot is free: another stream may use it meanwhile.
  {
    ASSERT_OK_AND_ASSIGN(auto other, c->OpenStream(MakeOpen("other")));
    EXPECT_OK(c->CloseStream("other").status());
  }
  ASSERT_TRUE(Eventually([&] {
    absl::StatusOr<v1::ServerStatus> status = c->GetServerStatus();
    return status.ok() && status->open_streams() == 0;
  }));

  ASSERT_OK_AND_ASSIGN(auto stream, c->OpenStream(MakeOpen("released")));
  EXPECT_TRUE(stream->opened().resumed());
  EXPECT_EQ(stream->opened().last_frame_index(), 25);
  for (int f = 26; f <= seq_.info.seq_length; ++f) {
    ASSERT_OK_AND_ASSIGN(v1::FrameResult r, stream->Send(MakeFrame(f)));
    ASSERT_FALSE(r.has_error()) << r.error().message();
    points.insert(points.end(), r.points().begin(), r.points().end());
  }
  EXPECT_OK(stream->Finish());
  const std::string path = TestDir("stream_limits") + "/released.txt";
  ASSERT_OK(core::WriteMotFile(path, client::PointsToRows(points)));
  ASSERT_OK_AND_ASSIGN(std::string offline,
                       OfflineResult(seq_, core::TrackerOptions::Tuned(), true,
                                     TestDir("stream_limits") + "/offline.txt"));
  EXPECT_EQ(ReadAll(path), offline);
}

// A client that sends frames and never reads the replies: once a reply has
// waited write_timeout_s for its window, the call is ended and the stream
// detached, so another call can resume it; the first client, when it reads
// at last, gets its replies and then DEADLINE_EXCEEDED naming the stream.
TEST_F(StreamLimitsTest, AClientThatDoesNotReadIsCutOffAndItsStreamDetached) {
  server::ServerOptions options = TestOptions();
  options.write_timeout_s = 0.3;
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer(options));
  ASSERT_OK_AND_ASSIGN(auto c, t.Client());

  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_HTTP2_BDP_PROBE, 0);
  args.SetInt(GRPC_ARG_HTTP2_STREAM_LOOKAHEAD_BYTES, 64 * 1024);
  auto stub = v1::TrackerService::NewStub(
      grpc::CreateCustomChannel(t.address, grpc::InsecureChannelCredentials(), args));
  grpc::ClientContext ctx;
  auto call = stub->Track(&ctx);
  std::atomic<bool> stop{false};
  std::thread writer([&] {
    v1::TrackRequest open;
    *open.mutable_open() = MakeOpen("deaf");
    if (!call->Write(open)) return;
    for (int f = 1; f <= 2000 && !stop; ++f) {
      v1::TrackRequest frame;
      *frame.mutable_frame() = MakeFrame(f);
      if (!call->Write(frame)) return;  // the server has ended the call
    }
  });
  absl::StatusOr<v1::StreamInfo> info;
  const bool detached = Eventually([&] {
    info = c->DescribeStream("deaf");
    return info.ok() && info->frames() > 0 && !info->attached();
  });
  if (!detached) {
    ctx.TryCancel();
    writer.join();
    FAIL() << "the stream of a client that does not read stayed attached";
  }
  const int64_t tracked = info->frames();
  // Another call resumes it after the last frame tracked.
  ASSERT_OK_AND_ASSIGN(auto resumed, c->OpenStream(MakeOpen("deaf")));
  EXPECT_TRUE(resumed->opened().resumed());
  EXPECT_EQ(resumed->opened().last_frame_index(), tracked);
  ASSERT_OK_AND_ASSIGN(v1::FrameResult next, resumed->Send(MakeFrame(static_cast<int>(tracked) + 1)));
  EXPECT_FALSE(next.has_error()) << next.error().message();
  EXPECT_OK(resumed->Finish());

  // The deaf client reads at last: its replies, in order, then the status.
  stop = true;
  v1::TrackResponse reply;
  ASSERT_TRUE(call->Read(&reply));
  EXPECT_TRUE(reply.has_opened());
  int64_t replies = 0;
  while (call->Read(&reply)) {
    ASSERT_TRUE(reply.has_frame());
    EXPECT_EQ(reply.frame().frame_index(), ++replies);
  }
  writer.join();
  EXPECT_EQ(replies, tracked);
  const grpc::Status status = call->Finish();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::DEADLINE_EXCEEDED) << status.error_message();
  EXPECT_THAT(status.error_message(), HasSubstr("deaf"));
  EXPECT_THAT(status.error_message(), HasSubstr("write_timeout_s"));

  server::ServerOptions parsed;
  ASSERT_OK(server::ApplyConfigText("write_timeout_s = 12.5\n", "site.conf", &parsed));
  EXPECT_EQ(parsed.write_timeout_s, 12.5);
  parsed.write_timeout_s = -1;
  EXPECT_THAT(parsed.Validate(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("write_timeout_s")));
}

}  // namespace
}  // namespace moana::testing
