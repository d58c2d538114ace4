// Integration tests of the tracking service, in process on 127.0.0.1:0:
// whole sequences against the offline tracker, concurrent streams, cancel,
// resume, shutdown with open streams, bad input, idle timeout, metrics.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <future>
#include <thread>

#include "gmock/gmock.h"
#include "grpcpp/generic/generic_stub.h"
#include "gtest/gtest.h"
#include "opencv2/imgcodecs.hpp"
#include "server/status_util.h"
#include "tests/server/server_test_util.h"
#include "tests/testing/cameras.h"
#include "tests/testing/status_matchers.h"

namespace moana::testing {
namespace {

using ::testing::HasSubstr;
using ::testing::SizeIs;

class TrackServiceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    absl::StatusOr<core::Sequence> seq = LoadCiSequence();
    ASSERT_TRUE(seq.ok()) << seq.status();
    seq_ = *std::move(seq);
  }

  // The frame `f` of the sequence as the replay sends it.
  v1::Frame MakeFrame(int f, bool with_image = true) {
    return SequenceFrame(seq_, f, with_image);
  }

  v1::OpenStream MakeOpen(const std::string& id) {
    return SequenceOpen(seq_, id, "cam");
  }

  std::string Offline(bool use_images) {
    absl::StatusOr<std::string> r =
        OfflineResult(seq_, core::TrackerOptions::Tuned(), use_images,
                      TestDir("offline") + (use_images ? "/full.txt" : "/motion.txt"));
    EXPECT_TRUE(r.ok()) << r.status();
    return r.ok() ? *r : "";
  }

  std::string WriteRows(const std::vector<core::MotRow>& rows, const std::string& name) {
    const std::string path = TestDir("results") + "/" + name;
    EXPECT_OK(core::WriteMotFile(path, rows));
    return ReadAll(path);
  }

  core::Sequence seq_;
};

TEST_F(TrackServiceTest, ReplayIsByteIdenticalToOfflineTrack) {
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer());
  ASSERT_OK_AND_ASSIGN(auto c, t.Client());
  client::ReplayOptions replay;
  replay.stream_id = "ci-full";
  ASSERT_OK_AND_ASSIGN(client::ReplayResult r, client::ReplaySequence(*c, seq_, replay));
  EXPECT_EQ(r.frames_sent, seq_.info.seq_length);
  EXPECT_EQ(r.frames_rejected, 0);
  EXPECT_FALSE(r.opened.resumed());
  EXPECT_TRUE(r.has_camera);
  const std::string offline = Offline(true);
  ASSERT_FALSE(offline.empty());
  EXPECT_EQ(WriteRows(r.rows, "full.txt"), offline);

  // The sink saw the open, every step in order, and the close.
  t.server->Shutdown();
  ASSERT_THAT(t.sink->opened(), SizeIs(1));
  EXPECT_EQ(t.sink->opened()[0].stream_id, "ci-full");
  const std::vector<server::StepRecord> steps = t.sink->steps("ci-full");
  ASSERT_EQ(steps.size(), static_cast<size_t>(seq_.info.seq_length) + 1);  // + the close
  for (int i = 0; i < seq_.info.seq_length; ++i) EXPECT_EQ(steps[i].frame_index, i + 1);
  ASSERT_THAT(t.sink->closed(), SizeIs(1));
  EXPECT_EQ(t.sink->closed()[0].close_reason, "CloseStream");
  EXPECT_EQ(t.sink->closed()[0].frames, seq_.info.seq_length);
  EXPECT_GE(t.sink->flushes(), 1);
}

TEST_F(TrackServiceTest, MotionOnlyReplayIsByteIdenticalToOfflineTrack) {
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer());
  ASSERT_OK_AND_ASSIGN(auto c, t.Client());
  client::ReplayOptions replay;
  replay.stream_id = "ci-motion";
  replay.send_images = false;
  ASSERT_OK_AND_ASSIGN(client::ReplayResult r, client::ReplaySequence(*c, seq_, replay));
  EXPECT_EQ(WriteRows(r.rows, "motion.txt"), Offline(false));
  // The server really tracked this stream without appearance.
  const std::vector<server::StreamRecord> opened = t.sink->opened();
  ASSERT_EQ(opened.size(), 1u);
  EXPECT_FALSE(opened[0].options.use_appearance);
}

TEST_F(TrackServiceTest, ConcurrentStreamsStayIndependent) {
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer());
  ASSERT_OK_AND_ASSIGN(auto c, t.Client());
  constexpr int kStreams = 3;
  std::vector<absl::StatusOr<client::ReplayResult>> results(kStreams,
                                                            absl::UnknownError("not run"));
  std::vector<std::thread> threads;
  for (int i = 0; i < kStreams; ++i) {
    threads.emplace_back([&, i] {
      client::ReplayOptions replay;
      replay.stream_id = absl::StrCat("ci-par-", i);
      results[i] = client::ReplaySequence(*c, seq_, replay);
    });
  }
  for (std::thread& th : threads) th.join();
  const std::string offline = Offline(true);
  for (int i = 0; i < kStreams; ++i) {
    ASSERT_TRUE(results[i].ok()) << results[i].status();
    EXPECT_EQ(WriteRows(results[i]->rows, absl::StrCat("par", i, ".txt")), offline) << i;
  }
}

TEST_F(TrackServiceTest, CancelMidStreamThenResumeContinuesTheSameTracker) {
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer());
  ASSERT_OK_AND_ASSIGN(auto c, t.Client());
  std::vector<v1::TrackPoint> points;
  {
    ASSERT_OK_AND_ASSIGN(std::unique_ptr<client::TrackStream> s, c->OpenStream(MakeOpen("resume")));
    EXPECT_FALSE(s->opened().resumed());
    EXPECT_EQ(s->opened().last_frame_index(), 0);
    for (int f = 1; f <= 25; ++f) {
      ASSERT_OK_AND_ASSIGN(v1::FrameResult r, s->Send(MakeFrame(f)));
      ASSERT_FALSE(r.has_error()) << r.error().message();
      EXPECT_EQ(r.frame_index(), f);
      EXPECT_EQ(r.detections_size(), MakeFrame(f, false).detections_size());
      points.insert(points.end(), r.points().begin(), r.points().end());
    }
    s->Cancel();
    EXPECT_THAT(s->Send(MakeFrame(26)), StatusIs(absl::StatusCode::kCancelled, ::testing::_));
  }
  // The server notices the cancel and detaches the session, keeping it.
  absl::StatusOr<v1::StreamInfo> info;
  for (int i = 0; i < 200; ++i) {
    info = c->DescribeStream("resume");
    if (info.ok() && !info->attached()) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_FALSE(info->attached());
  EXPECT_EQ(info->last_frame_index(), 25);
  EXPECT_EQ(info->frames(), 25);

  ASSERT_OK_AND_ASSIGN(std::unique_ptr<client::TrackStream> s, c->OpenStream(MakeOpen("resume")));
  EXPECT_TRUE(s->opened().resumed());
  EXPECT_EQ(s->opened().last_frame_index(), 25);
  // A frame already processed is rejected; the stream goes on.
  ASSERT_OK_AND_ASSIGN(v1::FrameResult again, s->Send(MakeFrame(25)));
  ASSERT_TRUE(again.has_error());
  EXPECT_EQ(again.error().code(), static_cast<int>(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(again.error().message(), HasSubstr("frame_index 25 already processed (last 25)"));
  for (int f = 26; f <= seq_.info.seq_length; ++f) {
    ASSERT_OK_AND_ASSIGN(v1::FrameResult r, s->Send(MakeFrame(f)));
    ASSERT_FALSE(r.has_error()) << r.error().message();
    points.insert(points.end(), r.points().begin(), r.points().end());
  }
  EXPECT_OK(s->Finish());
  // Cancel + resume loses nothing: the same result as one uninterrupted run.
  EXPECT_EQ(WriteRows(client::PointsToRows(points), "resumed.txt"), Offline(true));
  ASSERT_OK_AND_ASSIGN(v1::StreamInfo closed, c->CloseStream("resume"));
  EXPECT_EQ(closed.frames(), seq_.info.seq_length);
  EXPECT_EQ(closed.frame_errors(), 1);
  EXPECT_THAT(c->DescribeStream("resume"), StatusIs(absl::StatusCode::kNotFound, HasSubstr("resume")));
}

TEST_F(TrackServiceTest, ReplayCancelledByTheClientLeavesTheServerServing) {
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer());
  ASSERT_OK_AND_ASSIGN(auto c, t.Client());
  client::ReplayOptions replay;
  replay.stream_id = "cancelled";
  replay.before_frame = [](int64_t f) { return f < 10; };
  EXPECT_THAT(client::ReplaySequence(*c, seq_, replay),
              StatusIs(absl::StatusCode::kCancelled, ::testing::_));
  replay.stream_id = "after-cancel";
  replay.before_frame = nullptr;
  ASSERT_OK_AND_ASSIGN(client::ReplayResult r, client::ReplaySequence(*c, seq_, replay));
  EXPECT_EQ(WriteRows(r.rows, "after-cancel.txt"), Offline(true));
}

TEST_F(TrackServiceTest, ShutdownWithOpenStreamsFinishesThemAndFlushes) {
  server::ServerOptions options = TestOptions();
  options.shutdown_deadline_s = 2;
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer(options));
  ASSERT_OK_AND_ASSIGN(auto c, t.Client());
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<client::TrackStream> a, c->OpenStream(MakeOpen("sa")));
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<client::TrackStream> b, c->OpenStream(MakeOpen("sb")));
  for (int f = 1; f <= 5; ++f) {
    ASSERT_OK(a->Send(MakeFrame(f)).status());
    ASSERT_OK(b->Send(MakeFrame(f)).status());
  }
  // Half-closed-and-detached session too.
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<client::TrackStream> d, c->OpenStream(MakeOpen("sd")));
  ASSERT_OK(d->Finish());
  const auto t0 = std::chrono::steady_clock::now();
  t.server->Shutdown();
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_LT(seconds, options.shutdown_deadline_s + 1.5);
  EXPECT_THAT(a->Send(MakeFrame(6)), StatusIs(absl::StatusCode::kUnavailable, ::testing::_));
  EXPECT_THAT(b->Finish(), StatusIs(absl::StatusCode::kUnavailable, HasSubstr("shutting down")));
  EXPECT_THAT(t.sink->closed(), SizeIs(3));
  for (const server::StreamRecord& r : t.sink->closed()) EXPECT_EQ(r.close_reason, "server shutdown");
  EXPECT_EQ(t.sink->steps("sa").size(), 6u);  // 5 frames + close
  EXPECT_EQ(t.sink->flushes(), 1);
  // New calls are refused.
  EXPECT_FALSE(c->ListStreams().ok());
}

TEST_F(TrackServiceTest, BadFramesGetTheirStatusAndTheStreamGoesOn) {
  server::ServerOptions options = TestOptions();
  options.max_detections = 8;
  options.max_frame_bytes = 200 * 1024;
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer(options));
  ASSERT_OK_AND_ASSIGN(auto c, t.Client());
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<client::TrackStream> s, c->OpenStream(MakeOpen("bad")));
  int next = 1;
  auto expect_ok = [&] {
    ASSERT_OK_AND_ASSIGN(v1::FrameResult r, s->Send(MakeFrame(next)));
    EXPECT_FALSE(r.has_error()) << r.error().message();
    ++next;
  };
  auto expect_error = [&](const v1::Frame& frame, absl::StatusCode code, const std::string& text) {
    ASSERT_OK_AND_ASSIGN(v1::FrameResult r, s->Send(frame));
    ASSERT_TRUE(r.has_error()) << "frame " << frame.frame_index() << " accepted; wanted " << text;
    EXPECT_EQ(r.error().code(), static_cast<int>(code)) << r.error().message();
    EXPECT_THAT(r.error().message(), HasSubstr(text));
    EXPECT_EQ(r.frame_index(), frame.frame_index());
    EXPECT_EQ(r.detections_size(), 0);
  };
  expect_ok();
  v1::Frame f = MakeFrame(next);
  f.add_detections()->mutable_box()->set_left(std::nan(""));
  expect_error(f, absl::StatusCode::kInvalidArgument, "box.left is nan");
  f = MakeFrame(next);
  v1::Detection* d = f.add_detections();
  d->mutable_box()->set_width(-3);
  d->mutable_box()->set_height(10);
  expect_error(f, absl::StatusCode::kInvalidArgument, ".box.width is -3: must be finite and > 0");
  f = MakeFrame(next);
  d = f.add_detections();
  d->mutable_box()->set_width(5);
  d->mutable_box()->set_height(10);
  d->set_score(std::numeric_limits<double>::infinity());
  expect_error(f, absl::StatusCode::kInvalidArgument, ".score is inf");
  f = MakeFrame(next);
  f.set_image("this is not a jpeg");
  expect_error(f, absl::StatusCode::kInvalidArgument,
               "frame.image: 18 bytes are neither a JPEG nor a PNG");
  {
    // A decompression bomb: a small PNG that declares 20000 x 20000 is refused
    // from its header, before any decoding.
    cv::Mat small(8, 8, CV_8UC3, cv::Scalar(1, 2, 3));
    std::vector<uchar> png;
    ASSERT_TRUE(cv::imencode(".png", small, png));
    const unsigned char big[8] = {0, 0, 0x4e, 0x20, 0, 0, 0x4e, 0x20};
    std::copy(big, big + 8, png.begin() + 16);
    f = MakeFrame(next);
    f.set_image(std::string(png.begin(), png.end()));
    expect_error(f, absl::StatusCode::kResourceExhausted,
                 "declares 20000x20000 = 400000000 pixels, over max_frame_pixels");
    // A real image of another size than the stream's.
    cv::Mat other(50, 60, CV_8UC3, cv::Scalar(1, 2, 3));
    std::vector<uchar> jpg;
    ASSERT_TRUE(cv::imencode(".jpg", other, jpg));
    f = MakeFrame(next);
    f.set_image(std::string(jpg.begin(), jpg.end()));
    expect_error(f, absl::StatusCode::kInvalidArgument, "declares 60x50, not the stream's");
  }
  f = MakeFrame(next);
  f.set_image(std::string(300 * 1024, 'x'));
  expect_error(f, absl::StatusCode::kResourceExhausted, "exceeds max_frame_bytes 204800");
  f = MakeFrame(next);
  for (int i = 0; i < 9; ++i) {
    d = f.add_detections();
    d->mutable_box()->set_width(5);
    d->mutable_box()->set_height(10);
  }
  expect_error(f, absl::StatusCode::kResourceExhausted, "exceeds max_detections 8");
  expect_ok();
  expect_ok();
  f = MakeFrame(next);
  f.set_timestamp_us(0);
  expect_error(f, absl::StatusCode::kInvalidArgument, "frame.timestamp_us 0 goes backwards");
  f = MakeFrame(next - 1);
  expect_error(f, absl::StatusCode::kInvalidArgument, "already processed");
  f = MakeFrame(next);
  f.set_timestamp_us(MakeFrame(next - 1).timestamp_us());
  expect_error(f, absl::StatusCode::kInvalidArgument, "repeats the last frame's");
  f = MakeFrame(next);
  f.set_timestamp_us(std::numeric_limits<int64_t>::max());
  expect_error(f, absl::StatusCode::kInvalidArgument, "is out of range");
  expect_ok();
  // Structural errors end the call with a status naming the field.
  v1::TrackRequest second_open;
  *second_open.mutable_open() = MakeOpen("bad");
  EXPECT_THAT(s->SendRaw(second_open),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("already open")));
  // The server and the session live on.
  ASSERT_OK_AND_ASSIGN(v1::StreamInfo info, c->DescribeStream("bad"));
  EXPECT_EQ(info.frames(), 4);
  EXPECT_EQ(info.frame_errors(), 12);
  ASSERT_OK_AND_ASSIGN(std::string metrics, c->GetMetrics());
  EXPECT_THAT(metrics, HasSubstr("moana_errors_total{code=\"RESOURCE_EXHAUSTED\"} 3"));
  EXPECT_THAT(metrics, HasSubstr("moana_frames_total 4"));
}

TEST_F(TrackServiceTest, AWrongCameraIsDroppedAndDescribedAndItsPointsAre2d) {
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer());
  ASSERT_OK_AND_ASSIGN(auto c, t.Client());
  v1::OpenStream open = MakeOpen("wrongcam");
  std::string how;
  ASSERT_OK_AND_ASSIGN(std::shared_ptr<const core::Camera> truth, cli::ChooseCamera(seq_, "", &how));
  ASSERT_NE(truth, nullptr);
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<core::Camera> wrong, ScaledWorldCamera(*truth, 3.0));
  open.set_calibration(wrong->Serialize());
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<client::TrackStream> s, c->OpenStream(open));
  EXPECT_TRUE(s->opened().has_camera());
  EXPECT_EQ(s->opened().camera_state(), "checking");
  int ground = 0, flat = 0;
  for (int f = 1; f <= seq_.info.seq_length; ++f) {
    ASSERT_OK_AND_ASSIGN(v1::FrameResult r, s->Send(MakeFrame(f)));
    ASSERT_FALSE(r.has_error()) << r.error().message();
    for (const v1::TrackPoint& p : r.points()) (p.has_ground() ? ground : flat)++;
  }
  ASSERT_OK_AND_ASSIGN(v1::StreamInfo info, c->DescribeStream("wrongcam"));
  EXPECT_EQ(info.camera_state(), "dropped");
  EXPECT_THAT(info.camera_note(), HasSubstr("camera unusable"));
  EXPECT_GT(info.camera_dropped_at_frame(), 0);
  EXPECT_GT(info.confirmed_total(), 0) << "still tracks, in 2D";
  // Only the points of the first frames, before the check decided, are on
  // the (wrong) ground plane.
  EXPECT_GT(flat, 100);
  EXPECT_GT(flat, 5 * ground);
  EXPECT_EQ(info.warning(), "");
  EXPECT_EQ(info.detections(), static_cast<int64_t>(seq_.detections.size()));
}

TEST_F(TrackServiceTest, AStreamThatTracksNothingFromManyDetectionsIsFlagged) {
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer());
  ASSERT_OK_AND_ASSIGN(auto c, t.Client());
  v1::OpenStream open = MakeOpen("quiet");
  open.mutable_options()->set_birth_min_score(1e9);  // a scale the detector does not use
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<client::TrackStream> s, c->OpenStream(open));
  for (int f = 1; f <= seq_.info.seq_length; ++f) {
    ASSERT_OK_AND_ASSIGN(v1::FrameResult r, s->Send(MakeFrame(f, /*with_image=*/false)));
    ASSERT_FALSE(r.has_error()) << r.error().message();
  }
  ASSERT_OK_AND_ASSIGN(v1::StreamInfo info, c->DescribeStream("quiet"));
  EXPECT_EQ(info.confirmed_total(), 0);
  EXPECT_THAT(info.warning(), HasSubstr("not one track confirmed"));
  EXPECT_EQ(info.camera_state(), "in use");
}

TEST_F(TrackServiceTest, BadOpensAndUnaryCallsGetCanonicalStatuses) {
  server::ServerOptions options = TestOptions();
  options.max_streams = 2;
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer(options));
  ASSERT_OK_AND_ASSIGN(auto c, t.Client());
  v1::OpenStream open = MakeOpen("x");
  open.set_frame_rate_hz(0);
  EXPECT_THAT(c->OpenStream(open),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("open.frame_rate_hz")));
  open = MakeOpen("bad id!");
  EXPECT_THAT(c->OpenStream(open),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("open.stream_id")));
  open = MakeOpen("x");
  open.set_calibration("moana-camera v1\ngarbage\n");
  EXPECT_THAT(c->OpenStream(open),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("open.calibration")));
  open = MakeOpen("x");
  open.mutable_options()->set_tau_s(-1);
  EXPECT_THAT(c->OpenStream(open),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("open.options")));
  {
    // The first message must be an open.
    grpc::ClientContext ctx;
    auto call = c->stub().Track(&ctx);
    v1::TrackRequest req;
    *req.mutable_frame() = MakeFrame(1, false);
    call->Write(req);
    v1::TrackResponse resp;
    EXPECT_FALSE(call->Read(&resp));
    EXPECT_THAT(client::FromGrpcStatus(call->Finish()),
                StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("must be 'open'")));
  }
  ASSERT_OK_AND_ASSIGN(auto s1, c->OpenStream(MakeOpen("s1")));
  // The same stream id cannot be attached twice.
  EXPECT_THAT(c->OpenStream(MakeOpen("s1")),
              StatusIs(absl::StatusCode::kAborted, HasSubstr("attached to another")));
  ASSERT_OK_AND_ASSIGN(auto s2, c->OpenStream(MakeOpen("s2")));
  EXPECT_THAT(c->OpenStream(MakeOpen("s3")),
              StatusIs(absl::StatusCode::kResourceExhausted, HasSubstr("max_streams 2")));
  EXPECT_THAT(c->DescribeStream("nope"), StatusIs(absl::StatusCode::kNotFound, HasSubstr("nope")));
  EXPECT_THAT(c->CloseStream("nope"), StatusIs(absl::StatusCode::kNotFound, HasSubstr("nope")));
  ASSERT_OK_AND_ASSIGN(std::vector<v1::StreamInfo> list, c->ListStreams());
  ASSERT_THAT(list, SizeIs(2));
  EXPECT_EQ(list[0].stream_id(), "s1");
  EXPECT_TRUE(list[0].attached());
  {
    grpc::ClientContext ctx;
    v1::QueryTrajectoriesResponse resp;
    // This test server has no database: queries say so.
    EXPECT_EQ(c->stub().QueryTrajectories(&ctx, {}, &resp).error_code(),
              grpc::StatusCode::FAILED_PRECONDITION);
  }
  ASSERT_OK_AND_ASSIGN(v1::ServerStatus status, c->GetServerStatus());
  EXPECT_EQ(status.open_streams(), 2);
  EXPECT_EQ(status.max_streams(), 2);
  // Closing an attached stream ends its call after the current frame.
  ASSERT_OK(c->CloseStream("s1").status());
  EXPECT_THAT(s1->Send(MakeFrame(1)).status(), IsOk());  // the frame in flight is answered
  EXPECT_THAT(s1->Send(MakeFrame(2)), StatusIs(absl::StatusCode::kAborted, HasSubstr("closed")));
  for (int i = 0; i < 200 && c->DescribeStream("s1").ok(); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_THAT(c->DescribeStream("s1"), StatusIs(absl::StatusCode::kNotFound, ::testing::_));
  ASSERT_OK_AND_ASSIGN(auto s3, c->OpenStream(MakeOpen("s3")));  // room again
}

TEST_F(TrackServiceTest, IdleSessionsAreClosedAfterTheTimeout) {
  server::ServerOptions options = TestOptions();
  options.idle_timeout_s = 0.2;
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer(options));
  ASSERT_OK_AND_ASSIGN(auto c, t.Client());
  {
    ASSERT_OK_AND_ASSIGN(auto s, c->OpenStream(MakeOpen("idle")));
    ASSERT_OK(s->Send(MakeFrame(1)).status());
    // Attached sessions never time out.
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    ASSERT_OK(c->DescribeStream("idle").status());
    ASSERT_OK(s->Finish());
  }
  for (int i = 0; i < 300 && c->DescribeStream("idle").ok(); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_THAT(c->DescribeStream("idle"), StatusIs(absl::StatusCode::kNotFound, ::testing::_));
  ASSERT_THAT(t.sink->closed(), SizeIs(1));
  EXPECT_EQ(t.sink->closed()[0].close_reason, "idle timeout");
}

TEST_F(TrackServiceTest, MetricsAreServedOverHttp) {
  server::ServerOptions options = TestOptions();
  options.metrics_port = 0;
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer(options));
  ASSERT_OK_AND_ASSIGN(auto c, t.Client());
  ASSERT_OK_AND_ASSIGN(auto s, c->OpenStream(MakeOpen("m")));
  for (int f = 1; f <= 3; ++f) ASSERT_OK(s->Send(MakeFrame(f)).status());
  auto get = [&](const std::string& path) {
    const int fd = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_port = htons(static_cast<uint16_t>(t.server->metrics_port()));
    inet_pton(AF_INET, "127.0.0.1", &addr.sin_addr);
    std::string out;
    if (connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0) {
      const std::string req = absl::StrCat("GET ", path, " HTTP/1.0\r\n\r\n");
      (void)!write(fd, req.data(), req.size());
      char buf[4096];
      ssize_t n;
      while ((n = read(fd, buf, sizeof(buf))) > 0) out.append(buf, static_cast<size_t>(n));
    }
    close(fd);
    return out;
  };
  const std::string page = get("/metrics");
  EXPECT_THAT(page, HasSubstr("HTTP/1.0 200 OK"));
  EXPECT_THAT(page, HasSubstr("moana_frames_total 3\n"));
  EXPECT_THAT(page, HasSubstr("moana_streams_attached 1\n"));
  EXPECT_THAT(page, HasSubstr("moana_step_latency_seconds_count 3\n"));
  EXPECT_THAT(page, HasSubstr("moana_step_latency_seconds_bucket{le=\"+Inf\"} 3\n"));
  EXPECT_THAT(get("/other"), HasSubstr("404"));
}

// grpc.health.v1.Health/Check with an empty request (the whole server),
// called generically: the reply is HealthCheckResponse{status: SERVING},
// i.e. the bytes 08 01.
TEST(HealthTest, TheServerReportsServing) {
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer());
  grpc::GenericStub stub(grpc::CreateChannel(t.address, grpc::InsecureChannelCredentials()));
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  grpc::Slice empty(std::string(""));
  grpc::ByteBuffer request(&empty, 1);
  grpc::ByteBuffer response;
  std::promise<grpc::Status> done;
  stub.UnaryCall(&ctx, "/grpc.health.v1.Health/Check", grpc::StubOptions(), &request, &response,
                 [&done](grpc::Status s) { done.set_value(s); });
  const grpc::Status status = done.get_future().get();
  ASSERT_TRUE(status.ok()) << status.error_message();
  grpc::Slice slice;
  ASSERT_TRUE(response.DumpToSingleSlice(&slice).ok());
  EXPECT_EQ(std::string(reinterpret_cast<const char*>(slice.begin()), slice.size()),
            std::string("\x08\x01", 2));
}

TEST(StatusUtilTest, KeepsCodeAndMessage) {
  grpc::Status s = server::ToGrpcStatus(absl::NotFoundError("stream_id 'a': unknown stream"));
  EXPECT_EQ(s.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(s.error_message(), "stream_id 'a': unknown stream");
  EXPECT_TRUE(server::ToGrpcStatus(absl::OkStatus()).ok());
  EXPECT_EQ(server::CodeName(absl::StatusCode::kResourceExhausted), "RESOURCE_EXHAUSTED");
}

}  // namespace
}  // namespace moana::testing
