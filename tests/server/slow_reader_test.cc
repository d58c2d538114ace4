// A client that sends frames but does not read the replies. The server reads
// a stream's next frame only once the previous reply is written, and a reply
// is written only as far as the client's HTTP/2 flow-control window lets it,
// so such a stream stalls: the server tracks at most the frames whose
// replies fit in that window (plus the one whose reply is waiting), holds
// one frame and one reply for it, and no worker. Other streams go on
// unaffected. Once the client reads, every reply comes, in order, and the
// stream goes on: nothing is lost.
//
// Counts, not times: the stalled stream's tracked frames are bounded by what
// the client's window can hold, the frames sent but not yet read by what the
// server's window (ServerOptions::stream_window_bytes) can hold; the writer
// is still blocked after a whole replay of another stream; the healthy
// stream's result is byte-identical to offline.
#include <atomic>
#include <chrono>
#include <thread>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/server/server_test_util.h"
#include "tests/testing/status_matchers.h"

namespace moana::testing {
namespace {

// The slow client's stream window: fixed (no BDP probing, which would grow
// it), so the bound below is exact.
constexpr int kClientWindowBytes = 64 * 1024;
// Frames the slow client tries to send: far more than the windows can hold.
constexpr int kFrames = 600;

class SlowReaderTest : public ::testing::Test {
 protected:
  void SetUp() override {
    absl::StatusOr<core::Sequence> seq = LoadCiSequence();
    ASSERT_TRUE(seq.ok()) << seq.status();
    seq_ = *std::move(seq);
  }

  // Frame `f` (any f >= 1): the sequence's frame ((f - 1) mod length) + 1,
  // its detections and image, with increasing index and timestamp.
  v1::TrackRequest FrameRequest(int f) {
    const int src = (f - 1) % seq_.info.seq_length + 1;
    v1::TrackRequest request;
    v1::Frame* frame = request.mutable_frame();
    frame->set_frame_index(f);
    frame->set_timestamp_us(static_cast<int64_t>((f - 1) * 1e6 / seq_.info.frame_rate + 0.5));
    for (const core::MotRow& r : seq_.detections) {
      if (r.frame != src) continue;
      v1::Detection* d = frame->add_detections();
      d->mutable_box()->set_left(r.box.left);
      d->mutable_box()->set_top(r.box.top);
      d->mutable_box()->set_width(r.box.width);
      d->mutable_box()->set_height(r.box.height);
      d->set_score(r.conf);
    }
    frame->set_image(ReadAll(core::FramePath(seq_, src)));
    return request;
  }

  v1::TrackRequest OpenRequest(const std::string& id) {
    v1::TrackRequest request;
    v1::OpenStream* open = request.mutable_open();
    open->set_stream_id(id);
    open->set_frame_rate_hz(seq_.info.frame_rate);
    open->set_image_width(seq_.info.im_width);
    open->set_image_height(seq_.info.im_height);
    core::TrackerOptions t = core::TrackerOptions::Tuned();
    t.frame_rate_hz = seq_.info.frame_rate;
    *open->mutable_options() = client::TrackerOptionsToProto(t);
    return request;
  }

  core::Sequence seq_;
};

TEST_F(SlowReaderTest, AStreamWhoseClientDoesNotReadStallsAtItsWindowAndLosesNothing) {
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer());
  ASSERT_OK_AND_ASSIGN(auto c, t.Client());

  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_HTTP2_BDP_PROBE, 0);
  args.SetInt(GRPC_ARG_HTTP2_STREAM_LOOKAHEAD_BYTES, kClientWindowBytes);
  auto stub = v1::TrackerService::NewStub(
      grpc::CreateCustomChannel(t.address, grpc::InsecureChannelCredentials(), args));
  grpc::ClientContext ctx;
  std::unique_ptr<grpc::ClientReaderWriter<v1::TrackRequest, v1::TrackResponse>> call =
      stub->Track(&ctx);
  std::atomic<int> written{0};
  std::atomic<bool> write_failed{false};
  // Sends the open and every frame without reading; blocks when the windows
  // are full.
  std::thread writer([&] {
    if (!call->Write(OpenRequest("slow"))) {
      write_failed = true;
      return;
    }
    for (int f = 1; f <= kFrames; ++f) {
      if (!call->Write(FrameRequest(f))) {
        write_failed = true;
        return;
      }
      written = f;
    }
  });

  // Meanwhile another stream replays the whole sequence: unaffected.
  client::ReplayOptions replay;
  replay.stream_id = "healthy";
  ASSERT_OK_AND_ASSIGN(client::ReplayResult r, client::ReplaySequence(*c, seq_, replay));
  const std::string path = TestDir("slow_reader") + "/healthy.txt";
  ASSERT_OK(core::WriteMotFile(path, r.rows));
  ASSERT_OK_AND_ASSIGN(std::string offline,
                       OfflineResult(seq_, core::TrackerOptions::Tuned(), true,
                                     TestDir("slow_reader") + "/offline.txt"));
  EXPECT_EQ(ReadAll(path), offline);

  // The slow stream has stalled: wait until its count of tracked frames
  // stops changing (or passes the bound), then check the bound.
  int64_t tracked = -1;
  for (int unchanged = 0; unchanged < 20;) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    absl::StatusOr<v1::StreamInfo> info = c->DescribeStream("slow");
    const int64_t now = info.ok() ? info->frames() : 0;
    unchanged = now == tracked ? unchanged + 1 : 0;
    tracked = now;
  }
  const int sent = written.load();
  std::fprintf(stderr, "slow stream: %lld frames tracked, %d written by the client\n",
               static_cast<long long>(tracked), sent);
  EXPECT_FALSE(write_failed);
  EXPECT_LT(sent, kFrames) << "the client's writes never blocked";

  // Now read every reply: the opened one, then one per frame, in order,
  // none rejected. Their sizes give the bound the stall must have respected:
  // the replies that fit in the client's window, plus the one whose write
  // was waiting for window, plus the one being tracked.
  v1::TrackResponse reply;
  ASSERT_TRUE(call->Read(&reply));
  ASSERT_TRUE(reply.has_opened());
  int64_t window_left = kClientWindowBytes - (static_cast<int64_t>(reply.ByteSizeLong()) + 5);
  int fit = 0;
  for (int f = 1; f <= kFrames; ++f) {
    ASSERT_TRUE(call->Read(&reply)) << "reply " << f << " missing";
    ASSERT_TRUE(reply.has_frame());
    ASSERT_EQ(reply.frame().frame_index(), f);
    ASSERT_FALSE(reply.frame().has_error()) << reply.frame().error().message();
    window_left -= static_cast<int64_t>(reply.ByteSizeLong()) + 5;  // + gRPC's message prefix
    if (window_left >= 0) fit = f;
  }
  writer.join();
  std::fprintf(stderr, "%d replies fit in the client's window\n", fit);
  EXPECT_LE(tracked, fit + 2) << fit << " replies fit in the client's window";
  // What the server buffered for the stalled stream: the frames written
  // after the last one it read had to fit in its receive window
  // (ServerOptions::stream_window_bytes), beside one partly sent (and one
  // frame of slack for gRPC's window accounting). Before the
  // window was fixed, gRPC's BDP probing let a stalled stream pile up
  // megabytes (180 frames of this sequence instead of about 45).
  int64_t server_window_left = t.server->options().stream_window_bytes;
  int fit_server = 0;
  for (int f = static_cast<int>(tracked) + 1; f <= kFrames; ++f) {
    server_window_left -= static_cast<int64_t>(FrameRequest(f).ByteSizeLong()) + 5;
    if (server_window_left < 0) break;
    ++fit_server;
  }
  std::fprintf(stderr, "%d frames fit in the server's window\n", fit_server);
  EXPECT_LE(sent - tracked, fit_server + 3)
      << "frames buffered for the stalled stream beyond the server's window";
  call->WritesDone();
  EXPECT_FALSE(call->Read(&reply));
  const grpc::Status status = call->Finish();
  EXPECT_TRUE(status.ok()) << status.error_message();
  ASSERT_OK_AND_ASSIGN(v1::StreamInfo info, c->DescribeStream("slow"));
  EXPECT_EQ(info.frames(), kFrames);
  EXPECT_EQ(info.frame_errors(), 0);
}

TEST(StreamWindowOptionTest, ConfigKeyAndValidation) {
  server::ServerOptions options;
  EXPECT_EQ(options.stream_window_bytes, 1 << 20);
  ASSERT_OK(server::ApplyConfigText("stream_window_bytes = 262144\n", "site.conf", &options));
  EXPECT_EQ(options.stream_window_bytes, 262144);
  EXPECT_OK(options.Validate());
  EXPECT_THAT(server::ApplyConfigText("stream_window_bytes = big\n", "site.conf", &options),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       ::testing::HasSubstr("site.conf:1: key 'stream_window_bytes'")));
  options.stream_window_bytes = 1000;
  EXPECT_THAT(options.Validate(), StatusIs(absl::StatusCode::kInvalidArgument,
                                           ::testing::HasSubstr("stream_window_bytes")));
}

}  // namespace
}  // namespace moana::testing
