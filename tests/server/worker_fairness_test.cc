// Streams share the tracking workers fairly: while one heavy stream floods
// the server (many detections and a full image per frame, sent as fast as
// its window allows), light streams go through whole replays, and the
// worker pool's counts show no stream was passed over more than once by
// each other stream. Counts and ordering only, no times:
//   - the light streams start after the heavy one has been answered, and the
//     heavy one stops sending only after every light stream is done;
//   - every light frame is answered, in order, without error;
//   - one worker, four calls: no call with a frame waiting was passed over
//     more than three times (round-robin), no call ever had more than one
//     frame queued, and every frame was a turn of its own.
#include <algorithm>
#include <atomic>
#include <thread>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/server/server_test_util.h"
#include "tests/testing/status_matchers.h"

namespace moana::testing {
namespace {

constexpr int kLightStreams = 3;
constexpr int kLightFrames = 40;
// Extra boxes on every heavy frame (a grid over the image), beside the
// sequence's own detections.
constexpr int kExtraBoxes = 30;

using Call = grpc::ClientReaderWriter<v1::TrackRequest, v1::TrackResponse>;

class WorkerFairnessTest : public ::testing::Test {
 protected:
  void SetUp() override {
    absl::StatusOr<core::Sequence> seq = LoadCiSequence();
    ASSERT_TRUE(seq.ok()) << seq.status();
    seq_ = *std::move(seq);
  }

  v1::TrackRequest Open(const std::string& id) {
    v1::TrackRequest request;
    *request.mutable_open() = SequenceOpen(seq_, id);
    return request;
  }

  v1::TrackRequest HeavyFrame(int f) {
    v1::TrackRequest request;
    *request.mutable_frame() = SequenceFrame(seq_, f, /*with_image=*/true);
    const int cols = 6, rows = kExtraBoxes / cols;
    const double w = seq_.info.im_width / (cols + 1.0), h = seq_.info.im_height / (rows + 1.0);
    for (int i = 0; i < kExtraBoxes; ++i) {
      v1::Detection* d = request.mutable_frame()->add_detections();
      d->mutable_box()->set_left((i % cols) * w + 2);
      d->mutable_box()->set_top((i / cols) * h + 2);
      d->mutable_box()->set_width(w * 0.8);
      d->mutable_box()->set_height(h * 1.6);
      d->set_score(50);
    }
    return request;
  }

  core::Sequence seq_;
};

TEST_F(WorkerFairnessTest, LightStreamsAreNotStarvedByAFloodingHeavyStream) {
  server::ServerOptions options = TestOptions();
  options.worker_threads = 1;  // every call competes for the one worker
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer(options));
  auto stub = v1::TrackerService::NewStub(
      grpc::CreateChannel(t.address, grpc::InsecureChannelCredentials()));

  // The heavy stream: a writer that never waits for replies, a reader that
  // counts them.
  grpc::ClientContext heavy_ctx;
  std::unique_ptr<Call> heavy = stub->Track(&heavy_ctx);
  std::atomic<bool> stop{false};
  std::atomic<int> heavy_sent{0}, heavy_answered{0}, heavy_errors{0};
  std::atomic<bool> heavy_ended{false};
  std::thread heavy_writer([&] {
    if (heavy->Write(Open("heavy"))) {
      for (int f = 1; !stop.load(); ++f) {
        if (!heavy->Write(HeavyFrame(f))) break;
        heavy_sent = f;
      }
    }
    heavy->WritesDone();
  });
  std::thread heavy_reader([&] {
    v1::TrackResponse reply;
    while (heavy->Read(&reply)) {
      if (!reply.has_frame()) continue;
      if (reply.frame().has_error()) ++heavy_errors;
      ++heavy_answered;
    }
    heavy_ended = true;
  });
  // The flood is on before any light stream opens (an ordering, not a wait
  // for time: the heavy stream has been answered a few frames).
  while (heavy_answered.load() < 5 && !heavy_ended.load()) std::this_thread::yield();
  if (heavy_ended.load()) {
    stop = true;
    heavy_writer.join();
    heavy_reader.join();
    FAIL() << "the heavy stream ended before the light ones opened: " << heavy->Finish().error_message();
  }
  const int heavy_before = heavy_answered.load();

  // The light streams: the sequence's own detections, no image, one frame
  // at a time (send, then read its reply).
  std::vector<int> answered(kLightStreams, 0), in_order(kLightStreams, 1), errors(kLightStreams, 0);
  std::vector<grpc::Status> finished(kLightStreams);
  std::vector<std::thread> lights;
  for (int i = 0; i < kLightStreams; ++i) {
    lights.emplace_back([&, i] {
      grpc::ClientContext ctx;
      std::unique_ptr<Call> call = stub->Track(&ctx);
      v1::TrackResponse reply;
      if (!call->Write(Open(absl::StrCat("light-", i))) || !call->Read(&reply)) return;
      for (int f = 1; f <= kLightFrames; ++f) {
        v1::TrackRequest request;
        *request.mutable_frame() = SequenceFrame(seq_, f, /*with_image=*/false);
        if (!call->Write(request) || !call->Read(&reply)) break;
        if (!reply.has_frame() || reply.frame().frame_index() != f) in_order[i] = 0;
        if (reply.frame().has_error()) ++errors[i];
        ++answered[i];
      }
      call->WritesDone();
      finished[i] = call->Finish();
    });
  }
  for (std::thread& l : lights) l.join();
  const int heavy_during = heavy_answered.load() - heavy_before;
  const bool heavy_ended_early = heavy_ended.load();

  stop = true;
  heavy_writer.join();
  heavy_reader.join();
  const grpc::Status heavy_status = heavy->Finish();
  const server::WorkerPool::Counts counts = t.server->worker_pool().counts();

  std::fprintf(stderr,
               "heavy: %d sent, %d answered (%d while the light streams ran); pool: %llu tasks, "
               "at most %llu passes over one waiting call, at most %llu queued per call\n",
               heavy_sent.load(), heavy_answered.load(), heavy_during,
               static_cast<unsigned long long>(counts.tasks_started),
               static_cast<unsigned long long>(counts.max_passed_over),
               static_cast<unsigned long long>(counts.max_queued_per_key));
  for (int i = 0; i < kLightStreams; ++i) {
    EXPECT_EQ(answered[i], kLightFrames) << "light-" << i;
    EXPECT_TRUE(in_order[i]) << "light-" << i;
    EXPECT_EQ(errors[i], 0) << "light-" << i;
    EXPECT_TRUE(finished[i].ok()) << "light-" << i << ": " << finished[i].error_message();
  }
  // The heavy stream was open and sending for the whole of the light
  // streams' replays, and was served meanwhile too.
  EXPECT_GT(heavy_during, 0);
  EXPECT_FALSE(heavy_ended_early);
  EXPECT_EQ(heavy_errors.load(), 0);
  EXPECT_TRUE(heavy_status.ok()) << heavy_status.error_message();
  // One worker, four calls with work: round-robin passes a waiting call over
  // at most once per other call.
  EXPECT_LE(counts.max_passed_over, static_cast<uint64_t>(kLightStreams));
  // A call has one frame queued or running at a time.
  EXPECT_EQ(counts.max_queued_per_key, 1u);
  // Every open and every frame was a turn of its own: a call whose next
  // frame arrived while its worker was still busy with the last one did not
  // keep the worker for it (so the passes above count frames).
  EXPECT_EQ(counts.tasks_started,
            static_cast<uint64_t>(1 + heavy_answered.load() + kLightStreams * (1 + kLightFrames)));
}

}  // namespace
}  // namespace moana::testing
