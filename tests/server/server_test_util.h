// Shared helpers of the server integration tests: an in-process server on
// 127.0.0.1:0, the synthetic "ci" sequence, the offline reference result.
#ifndef MOANA_TESTS_SERVER_SERVER_TEST_UTIL_H_
#define MOANA_TESTS_SERVER_SERVER_TEST_UTIL_H_

#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <unistd.h>

#include "absl/strings/str_cat.h"
#include "client/tracker_client.h"
#include "core/cli/track_command.h"
#include "core/mot/mot_io.h"
#include "core/synth/synth.h"
#include "gtest/gtest.h"
#include "server/moana_server.h"
#include "tests/testing/render_once.h"

namespace moana::testing {

// A directory of this test process's own: ctest runs each test of a suite
// as its own process, in parallel under -j, and a suite's static set-up in
// two of them must not share (and delete) one database.
inline std::string TestDir(const std::string& name) {
  const std::string dir = absl::StrCat(MOANA_TEST_TMPDIR, "/server/", name, "/", getpid());
  std::filesystem::create_directories(dir);
  return dir;
}

// Waits (flushing the store) until `stream_id` is closed in `server`'s
// database: the close is a stream's last write, so once it is committed all
// is. DEADLINE_EXCEEDED after about 10 s of polls.
inline absl::Status WaitClosedInStore(server::MoanaServer& server, const std::string& stream_id) {
  for (int i = 0; i < 1000; ++i) {
    absl::Status flushed = server.store()->Flush(absl::Now() + absl::Seconds(10));
    if (!flushed.ok()) return flushed;
    absl::StatusOr<storage::StreamInfo> info = server.store()->GetStream(stream_id);
    if (info.ok() && info->closed_at_us.has_value()) return absl::OkStatus();
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return absl::DeadlineExceededError(
      absl::StrCat("stream ", stream_id, " was never closed in the store"));
}

inline std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// The "ci" synthetic sequence (320x240, 10 fps, 60 frames), generated once.
inline absl::StatusOr<std::string> CiSequenceDir() {
  static const std::string dir = TestDir("SYNTH-CI");
  absl::StatusOr<core::SynthOptions> options = core::SynthPreset("ci");
  if (!options.ok()) return options.status();
  absl::Status st = RenderOnce(*options, dir);
  if (!st.ok()) return st;
  return dir;
}

// Frame `f` (>= 1) of `seq` as a replay sends it: the detections and image
// of the sequence's frame ((f - 1) mod length) + 1, with index f and the
// timestamp of frame f (so a stream can run past the sequence's end).
inline v1::Frame SequenceFrame(const core::Sequence& seq, int f, bool with_image = true) {
  const int src = (f - 1) % seq.info.seq_length + 1;
  v1::Frame frame;
  frame.set_frame_index(f);
  frame.set_timestamp_us(static_cast<int64_t>((f - 1) * 1e6 / seq.info.frame_rate + 0.5));
  for (const core::MotRow& r : seq.detections) {
    if (r.frame != src) continue;
    v1::Detection* d = frame.add_detections();
    d->mutable_box()->set_left(r.box.left);
    d->mutable_box()->set_top(r.box.top);
    d->mutable_box()->set_width(r.box.width);
    d->mutable_box()->set_height(r.box.height);
    d->set_score(r.conf);
  }
  if (with_image) frame.set_image(ReadAll(core::FramePath(seq, src)));
  return frame;
}

// The OpenStream a replay of `seq` sends: its rate and size, its camera as
// `moana track` chooses it, the tuned options; `camera_id` when not empty.
inline v1::OpenStream SequenceOpen(const core::Sequence& seq, const std::string& stream_id,
                                   const std::string& camera_id = "") {
  v1::OpenStream open;
  open.set_stream_id(stream_id);
  if (!camera_id.empty()) open.set_camera_id(camera_id);
  open.set_frame_rate_hz(seq.info.frame_rate);
  open.set_image_width(seq.info.im_width);
  open.set_image_height(seq.info.im_height);
  std::string how;
  auto camera = cli::ChooseCamera(seq, "", &how);
  if (camera.ok() && *camera != nullptr) open.set_calibration((*camera)->Serialize());
  core::TrackerOptions t = core::TrackerOptions::Tuned();
  t.frame_rate_hz = seq.info.frame_rate;
  *open.mutable_options() = client::TrackerOptionsToProto(t);
  return open;
}

// A database path of the running test's own under TestDir(area), with any
// file left there by an earlier run removed.
inline std::string FreshDbPath(const std::string& area) {
  const std::string path = absl::StrCat(
      TestDir(area), "/", ::testing::UnitTest::GetInstance()->current_test_info()->name(), ".db");
  for (const char* suffix : {"", "-wal", "-shm"}) {
    std::filesystem::remove(absl::StrCat(path, suffix));
  }
  return path;
}

// The ci sequence (rendered once by CiSequenceDir), loaded.
inline absl::StatusOr<core::Sequence> LoadCiSequence() {
  absl::StatusOr<std::string> dir = CiSequenceDir();
  if (!dir.ok()) return dir.status();
  return core::LoadSequence(*dir);
}

// `rows` as `moana track` writes them to TestDir(area)/name, as bytes.
inline std::string ResultFileBytes(const std::vector<core::MotRow>& rows, const std::string& area,
                                   const std::string& name) {
  const std::string path = TestDir(area) + "/" + name;
  EXPECT_TRUE(core::WriteMotFile(path, rows).ok()) << path;
  return ReadAll(path);
}

// What `moana track SEQ -o OUT [--no-images]` writes, as bytes.
inline absl::StatusOr<std::string> OfflineResult(const core::Sequence& seq,
                                                 core::TrackerOptions options, bool use_images,
                                                 const std::string& out_path) {
  options.frame_rate_hz = seq.info.frame_rate;
  if (!use_images) options.use_appearance = false;
  std::string how;
  absl::StatusOr<std::shared_ptr<const core::Camera>> camera = cli::ChooseCamera(seq, "", &how);
  if (!camera.ok()) return camera.status();
  absl::StatusOr<cli::OfflineRun> run =
      cli::TrackSequence(seq, options, *camera, use_images, /*progress=*/false);
  if (!run.ok()) return run.status();
  absl::Status st = core::WriteMotFile(out_path, run->rows);
  if (!st.ok()) return st;
  return ReadAll(out_path);
}

struct TestServer {
  std::shared_ptr<server::InMemoryResultSink> sink;
  std::unique_ptr<server::MoanaServer> server;
  std::string address;

  absl::StatusOr<std::unique_ptr<client::TrackerClient>> Client(const std::string& token = "") {
    client::ClientOptions options;
    options.address = address;
    options.token = token;
    return client::TrackerClient::Connect(options);
  }
};

inline server::ServerOptions TestOptions() {
  server::ServerOptions options;
  options.listen_address = "127.0.0.1:0";
  options.worker_threads = 2;
  options.shutdown_deadline_s = 3;
  return options;
}

inline absl::StatusOr<TestServer> StartServer(server::ServerOptions options = TestOptions()) {
  TestServer t;
  t.sink = std::make_shared<server::InMemoryResultSink>();
  absl::StatusOr<std::unique_ptr<server::MoanaServer>> s =
      server::MoanaServer::Start(options, t.sink);
  if (!s.ok()) return s.status();
  t.server = *std::move(s);
  t.address = absl::StrCat("127.0.0.1:", t.server->port());
  return t;
}

// A fixture with the ci sequence loaded (seq_) and a database path of the
// running test's own under TestDir(area) (db_path_); StartWithDb starts an
// in-process server on it.
class CiDbTest : public ::testing::Test {
 protected:
  explicit CiDbTest(std::string area) : area_(std::move(area)) {}

  void SetUp() override {
    absl::StatusOr<core::Sequence> seq = LoadCiSequence();
    ASSERT_TRUE(seq.ok()) << seq.status();
    seq_ = *std::move(seq);
    db_path_ = FreshDbPath(area_);
  }

  // A client of the in-process server `s` (with `token` when it has tokens).
  static absl::StatusOr<std::unique_ptr<client::TrackerClient>> Connect(
      const server::MoanaServer& s, const std::string& token = "") {
    client::ClientOptions options;
    options.address = absl::StrCat("127.0.0.1:", s.port());
    options.token = token;
    return client::TrackerClient::Connect(options);
  }

  absl::StatusOr<std::unique_ptr<server::MoanaServer>> StartWithDb(
      server::ServerOptions options = TestOptions()) {
    options.db_path = db_path_;
    return server::MoanaServer::Start(options);
  }

  core::Sequence seq_;
  std::string db_path_;

 private:
  std::string area_;
};

}  // namespace moana::testing

#endif  // MOANA_TESTS_SERVER_SERVER_TEST_UTIL_H_
