// Crops mode and reduced-scale decoding through the service, in process on
// 127.0.0.1:0: a replay that sends each detection's template patch gives
// the bytes `moana track --crops` writes; reduced decoding on the server
// gives what `moana track --reduced-decode` writes; bad crops are answered
// with errors naming the field and detection, and the stream goes on.
#include <string>
#include <vector>

#include "core/appearance/crops.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/imgcodecs.hpp"
#include "tests/server/server_test_util.h"
#include "tests/testing/status_matchers.h"

namespace moana::testing {
namespace {

using ::testing::HasSubstr;

class CropsModeTest : public CiDbTest {
 protected:
  CropsModeTest() : CiDbTest("crops") {}

  // What `moana track SEQ [--crops] [--reduced-decode F ...]` writes.
  std::string Offline(const cli::FrameMode& mode, const std::string& name,
                      int* frames_reduced = nullptr) {
    core::TrackerOptions options = core::TrackerOptions::Tuned();
    options.frame_rate_hz = seq_.info.frame_rate;
    std::string how;
    auto camera = cli::ChooseCamera(seq_, "", &how);
    EXPECT_OK(camera.status());
    if (!camera.ok()) return "";
    absl::StatusOr<cli::OfflineRun> run =
        cli::TrackSequence(seq_, options, *camera, /*use_images=*/true, false, mode);
    EXPECT_OK(run.status());
    if (run.ok() && frames_reduced != nullptr) *frames_reduced = run->frames_reduced;
    return run.ok() ? WriteRows(run->rows, name) : "";
  }

  std::string WriteRows(const std::vector<core::MotRow>& rows, const std::string& name) {
    return ResultFileBytes(rows, "crops", name);
  }

  // Replays the sequence into a fresh in-process server with `options`;
  // the server's metrics page after it into `metrics`.
  absl::StatusOr<client::ReplayResult> Replay(const server::ServerOptions& options,
                                              const client::ReplayOptions& replay,
                                              std::string* metrics) {
    absl::StatusOr<TestServer> t = StartServer(options);
    if (!t.ok()) return t.status();
    absl::StatusOr<std::unique_ptr<client::TrackerClient>> c = t->Client();
    if (!c.ok()) return c.status();
    absl::StatusOr<client::ReplayResult> r = client::ReplaySequence(**c, seq_, replay);
    absl::StatusOr<std::string> page = (*c)->GetMetrics();
    if (page.ok()) *metrics = *page;
    if (r.ok()) {
      EXPECT_EQ(r->frames_sent, seq_.info.seq_length);
      EXPECT_EQ(r->frames_rejected, 0) << (r->errors.empty() ? "" : r->errors[0]);
    }
    return r;
  }
};

TEST_F(CropsModeTest, CropsReplayIsByteIdenticalToOfflineCrops) {
  client::ReplayOptions replay;
  replay.stream_id = "ci-crops";
  replay.send_crops = true;
  std::string metrics;
  ASSERT_OK_AND_ASSIGN(client::ReplayResult r, Replay(TestOptions(), replay, &metrics));
  ASSERT_FALSE(r.rows.empty());
  cli::FrameMode crops;
  crops.crops = true;
  const std::string offline = Offline(crops, "offline-crops.txt");
  ASSERT_FALSE(offline.empty());
  EXPECT_EQ(WriteRows(r.rows, "replay-crops.txt"), offline);
  // The replay really sent crops, not frames: 64 x 64 x 3 bytes per
  // detection and a few bytes of box and score around each.
  const int64_t crop_bytes = static_cast<int64_t>(seq_.detections.size()) * 64 * 64 * 3;
  EXPECT_GE(r.frame_bytes_sent, crop_bytes);
  EXPECT_LT(r.frame_bytes_sent, crop_bytes + 100 * static_cast<int64_t>(seq_.detections.size()) +
                                    100 * seq_.info.seq_length);
  EXPECT_THAT(metrics, HasSubstr("moana_decode_cpu_seconds_total"));
}

TEST_F(CropsModeTest, OfflineCropsDifferFromAnotherFramesCrops) {
  // The byte comparison above can fail: crops of other pixels (the frames
  // shifted by one) track differently.
  cli::FrameMode crops;
  crops.crops = true;
  const std::string offline = Offline(crops, "offline-crops-2.txt");
  core::Sequence shifted = seq_;
  for (core::MotRow& row : shifted.detections) row.box.left += 9;
  core::TrackerOptions options = core::TrackerOptions::Tuned();
  options.frame_rate_hz = seq_.info.frame_rate;
  std::string how;
  ASSERT_OK_AND_ASSIGN(auto camera, cli::ChooseCamera(seq_, "", &how));
  ASSERT_OK_AND_ASSIGN(cli::OfflineRun run,
                       cli::TrackSequence(shifted, options, camera, true, false, crops));
  EXPECT_NE(WriteRows(run.rows, "offline-crops-shifted.txt"), offline);
}

TEST_F(CropsModeTest, ReducedDecodeOnTheServerEqualsOfflineReducedDecode) {
  // The ci boxes are small (about 15 px wide): a ratio of 0.1 lets most
  // frames decode at 1/2.
  server::ServerOptions options = TestOptions();
  options.reduced_decode = 2;
  options.reduced_decode_min_ratio = 0.1;
  client::ReplayOptions replay;
  replay.stream_id = "ci-reduced";
  std::string metrics;
  ASSERT_OK_AND_ASSIGN(client::ReplayResult r, Replay(options, replay, &metrics));
  cli::FrameMode reduced;
  reduced.reduced_decode_max_factor = 2;
  reduced.reduced_decode_min_ratio = 0.1;
  int frames_reduced = 0;
  const std::string offline = Offline(reduced, "offline-reduced.txt", &frames_reduced);
  ASSERT_FALSE(offline.empty());
  EXPECT_EQ(WriteRows(r.rows, "replay-reduced.txt"), offline);
  // Both decoded the same frames at 1/2: most of them, not all.
  EXPECT_GT(frames_reduced, seq_.info.seq_length / 2);
  EXPECT_LT(frames_reduced, seq_.info.seq_length);
  EXPECT_THAT(metrics, HasSubstr(absl::StrCat("moana_frames_reduced_total ", frames_reduced, "\n")));
}

TEST_F(CropsModeTest, BadCropsGetErrorsNamingTheDetectionAndTheStreamGoesOn) {
  server::ServerOptions options = TestOptions();
  options.max_frame_bytes = 200 * 1024;  // 16 crops
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer(options));
  ASSERT_OK_AND_ASSIGN(auto c, t.Client());
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<client::TrackStream> s,
                       c->OpenStream(SequenceOpen(seq_, "bad-crops")));
  int next = 1;
  // Frame f with a good crop on every detection (at least two).
  auto crops_frame = [&](int f) {
    v1::Frame frame = SequenceFrame(seq_, f, /*with_image=*/false);
    while (frame.detections_size() < 2) {
      v1::Detection* d = frame.add_detections();
      d->mutable_box()->set_left(10);
      d->mutable_box()->set_top(10);
      d->mutable_box()->set_width(20);
      d->mutable_box()->set_height(50);
    }
    for (v1::Detection& d : *frame.mutable_detections()) d.set_crop(std::string(64 * 64 * 3, 'x'));
    return frame;
  };
  auto expect_ok = [&] {
    ASSERT_OK_AND_ASSIGN(v1::FrameResult r, s->Send(crops_frame(next)));
    EXPECT_FALSE(r.has_error()) << r.error().message();
    ++next;
  };
  auto expect_error = [&](const v1::Frame& frame, const std::string& text) {
    ASSERT_OK_AND_ASSIGN(v1::FrameResult r, s->Send(frame));
    ASSERT_TRUE(r.has_error()) << "frame " << frame.frame_index() << " accepted; wanted " << text;
    EXPECT_EQ(r.error().code(), static_cast<int>(absl::StatusCode::kInvalidArgument));
    EXPECT_THAT(r.error().message(), HasSubstr(text));
  };
  expect_ok();
  v1::Frame f = crops_frame(next);
  f.mutable_detections(1)->set_crop(std::string(100, 'x'));
  expect_error(f, "frame.detections[1].crop: 100 bytes, expected 12288 (64x64 raw 8-bit BGR");
  f = crops_frame(next);
  f.mutable_detections(1)->clear_crop();
  expect_error(f, "frame.detections[1].crop is empty");
  f = crops_frame(next);
  f.set_image(ReadAll(core::FramePath(seq_, 1)));
  expect_error(f, "frame.image and frame.detections[].crop");
  f = crops_frame(next);
  while (f.detections_size() < 20) *f.add_detections() = f.detections(0);
  {
    ASSERT_OK_AND_ASSIGN(v1::FrameResult r, s->Send(f));
    ASSERT_TRUE(r.has_error());
    EXPECT_EQ(r.error().code(), static_cast<int>(absl::StatusCode::kResourceExhausted));
    EXPECT_THAT(r.error().message(),
                HasSubstr("20 crops of 12288 bytes exceed max_frame_bytes 204800"));
  }
  expect_ok();

  // A stream whose image size is unknown cannot place the crops.
  v1::OpenStream open = SequenceOpen(seq_, "no-size");
  open.set_image_width(0);
  open.set_image_height(0);
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<client::TrackStream> u, c->OpenStream(open));
  ASSERT_OK_AND_ASSIGN(v1::FrameResult r, u->Send(crops_frame(1)));
  ASSERT_TRUE(r.has_error());
  EXPECT_THAT(r.error().message(), HasSubstr("crops need the stream's open.image_width"));
  ASSERT_OK_AND_ASSIGN(v1::StreamInfo info, c->DescribeStream("bad-crops"));
  EXPECT_EQ(info.frames(), 2);
  EXPECT_EQ(info.frame_errors(), 4);
}

}  // namespace
}  // namespace moana::testing
