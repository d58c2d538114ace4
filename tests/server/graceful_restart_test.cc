// Graceful restart: a server stopped by SIGTERM (or MoanaServer::Shutdown)
// keeps its open streams in the store with a final snapshot at their last
// processed frame; after the restart a client re-opening a stream resumes
// exactly there, so nothing is sent twice and the stored points and the
// client's result are those of an uninterrupted offline run. With
// close_streams_on_shutdown the streams are closed instead; a stream its
// client closed stays closed either way.
//
// The replays run against the real `moana-server` binary (SIGTERM, exit
// status) and, for the status messages and the options, an in-process server
// on a database.
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "storage/sqlite_track_store.h"
#include "tests/server/server_process.h"
#include "tests/server/server_test_util.h"
#include "tests/testing/status_matchers.h"

namespace moana::testing {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;
using Clock = std::chrono::steady_clock;

constexpr int kSnapshotEvery = 10;

// What a stopped server left in the database for one stream.
struct StoredState {
  bool closed = true;
  int64_t snapshot_frame = -1;  // -1: no snapshot
  int64_t max_point_frame = 0;
};

absl::StatusOr<StoredState> ReadStoredState(const std::string& db_path,
                                            const std::string& stream_id) {
  storage::SqliteTrackStoreOptions so;
  so.path = db_path;
  absl::StatusOr<std::unique_ptr<storage::SqliteTrackStore>> db =
      storage::SqliteTrackStore::Open(so);
  if (!db.ok()) return db.status();
  StoredState state;
  absl::StatusOr<storage::StreamInfo> info = (*db)->GetStream(stream_id);
  if (!info.ok()) return info.status();
  state.closed = info->closed_at_us.has_value();
  absl::StatusOr<storage::SnapshotRecord> snapshot = (*db)->LatestSnapshot(stream_id);
  if (snapshot.ok()) state.snapshot_frame = snapshot->last_frame_index;
  storage::PointQuery q;
  q.stream_ids = {stream_id};
  q.page_size = 100000;
  do {
    absl::StatusOr<storage::PointPage> page = (*db)->QueryPoints(q);
    if (!page.ok()) return page.status();
    for (const storage::StoredPoint& p : page->points) {
      state.max_point_frame = std::max(state.max_point_frame, p.point.frame_index);
    }
    q.page_token = page->next_page_token;
  } while (!q.page_token.empty());
  absl::Status st = (*db)->Close(absl::Now() + absl::Seconds(10));
  if (!st.ok()) return st;
  return state;
}

class GracefulRestartTest : public ServerBinaryTest {
 protected:
  GracefulRestartTest() : ServerBinaryTest("graceful_restart", "x.db") {}

  // The binary on 127.0.0.1:`port` with the database; its port, or -1.
  int StartServer(const std::string& log_name, int port,
                  std::vector<std::string> extra = {}) {
    std::vector<std::string> args = {"--db", db_path_, "--snapshot-every",
                                     absl::StrCat(kSnapshotEvery), "--workers", "2",
                                     "--shutdown-deadline", "2"};
    args.insert(args.end(), extra.begin(), extra.end());
    return server_.Start(log_name, port, args);
  }

  // An in-process server on the database.
  absl::StatusOr<std::unique_ptr<server::MoanaServer>> StartInProcess(bool close_on_shutdown) {
    server::ServerOptions options = TestOptions();
    options.db_path = db_path_;
    options.snapshot_interval_frames = kSnapshotEvery;
    options.close_streams_on_shutdown = close_on_shutdown;
    return server::MoanaServer::Start(options);
  }

  // Stops the running binary gracefully, starts it again on `port` and
  // checks that the database holds every point of `stream_id` exactly once,
  // byte-identical to the offline run: the MOT rows of the stored points,
  // and each track's summary length equal to its number of stored points (a
  // point written twice would count twice).
  void ExpectStoredOnceAsOffline(const std::string& stream_id, int port) {
    ASSERT_TRUE(server_.StopGracefully());
    ASSERT_EQ(StartServer("check.log", port), port);
    ASSERT_OK_AND_ASSIGN(auto c, ConnectLocal(port));
    ExpectStoredOnceAs(*c, stream_id, offline_);
  }
};

// SIGTERM between frames 37 and 38 (not a snapshot frame: the periodic one
// is at 30). The server exits 0 leaving the stream open with a snapshot at
// 37 and every point up to 37 stored; the replay, reconnecting, is told
// resumed after 37 by the restarted server and sends 38.. once.
TEST_F(GracefulRestartTest, SigtermKeepsTheStreamAndTheReplayResumesAtItsLastFrame) {
  const std::string id = "ci-restart";
  constexpr int64_t kStopBefore = 38;
  ASSERT_GT(seq_.info.seq_length, kStopBefore + 10);
  const int port = PickFreePort();
  ASSERT_GT(port, 0);
  ASSERT_EQ(StartServer("server1.log", port), port);
  ASSERT_OK_AND_ASSIGN(auto c, ConnectLocal(port));

  client::ReplayOptions replay;
  replay.stream_id = id;
  replay.reconnect_timeout_s = 60;
  bool restarted = false;
  bool exited_cleanly = false;
  absl::StatusOr<StoredState> kept = absl::UnknownError("not stopped");
  int port2 = -1;
  replay.before_frame = [&](int64_t f) {
    if (f != kStopBefore || restarted) return true;
    restarted = true;
    exited_cleanly = server_.StopGracefully();
    kept = ReadStoredState(db_path_, id);
    port2 = StartServer("server2.log", port);
    return true;  // frame 38 goes to the old call, which the server has ended
  };
  ASSERT_OK_AND_ASSIGN(client::ReplayResult r, client::ReplaySequence(*c, seq_, replay));
  ASSERT_TRUE(restarted);
  ASSERT_EQ(port2, port);
  EXPECT_TRUE(exited_cleanly) << "moana-server did not exit 0 on SIGTERM";

  // What the stopped server left: the stream open, a snapshot at the last
  // processed frame, every processed frame's points committed.
  ASSERT_OK(kept.status());
  EXPECT_FALSE(kept->closed);
  EXPECT_EQ(kept->snapshot_frame, kStopBefore - 1);
  EXPECT_EQ(kept->max_point_frame, kStopBefore - 1);

  // The replay resumed once, after frame 37, and sent every frame once.
  EXPECT_FALSE(r.opened.resumed());
  EXPECT_EQ(r.reconnects, 1);
  EXPECT_THAT(r.resumed_after, ElementsAre(kStopBefore - 1));
  EXPECT_EQ(r.frames_sent, seq_.info.seq_length);
  EXPECT_EQ(r.frames_rejected, 0);
  // The restarted server tracked only the frames after 37.
  ASSERT_OK_AND_ASSIGN(v1::ServerStatus status, c->GetServerStatus());
  EXPECT_EQ(status.frames_total(), seq_.info.seq_length - (kStopBefore - 1));
  // The client's result is the uninterrupted one.
  EXPECT_EQ(MotBytes(r.rows, "replay.txt"), offline_);

  ExpectStoredOnceAsOffline(id, port);

  // The replay closed the stream at its end (CloseStream): after another
  // restart it starts fresh.
  ASSERT_OK_AND_ASSIGN(auto c3, ConnectLocal(port));
  client::ReplayOptions again;
  again.stream_id = id;
  again.stop_after_frames = 1;
  ASSERT_OK_AND_ASSIGN(client::ReplayResult fresh, client::ReplaySequence(*c3, seq_, again));
  EXPECT_FALSE(fresh.opened.resumed());
  EXPECT_EQ(fresh.opened.last_frame_index(), 0);
}

// The same through `moana-client replay --reconnect`, paced in real time so
// that the SIGTERM lands mid-replay: the tool's output file is the offline
// result, it reports one reconnect resuming after the frame the stopped
// server kept.
TEST_F(GracefulRestartTest, MoanaClientReplayReconnectsAcrossARestart) {
  const std::string id = "ci-cli-restart";
  const std::string client_binary = absl::StrCat(MOANA_BINARY_DIR, "/client/moana-client");
  ASSERT_TRUE(std::filesystem::exists(client_binary)) << client_binary << " is missing";
  const int port = PickFreePort();
  ASSERT_GT(port, 0);
  ASSERT_EQ(StartServer("server1.log", port), port);
  ASSERT_OK_AND_ASSIGN(auto c, ConnectLocal(port));
  ASSERT_OK_AND_ASSIGN(std::string seq_dir, CiSequenceDir());

  const std::string out = absl::StrCat(dir_, "/client.txt");
  const std::string client_log = absl::StrCat(dir_, "/client.log");
  std::filesystem::remove(out);
  const std::vector<std::string> args = {client_binary, "replay", seq_dir, "--server",
                                         absl::StrCat("127.0.0.1:", port), "--stream-id", id,
                                         "--realtime", "--reconnect", "60", "--quiet", "-o", out};
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    FILE* log = std::fopen(client_log.c_str(), "w");
    if (log != nullptr) {
      dup2(fileno(log), STDOUT_FILENO);
      dup2(fileno(log), STDERR_FILENO);
    }
    std::vector<char*> argv;
    for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(client_binary.c_str(), argv.data());
    _exit(127);
  }
  // Stop once the stream has a few frames (the replay takes 6 s at 10 fps).
  const auto deadline = Clock::now() + std::chrono::seconds(30);
  int64_t seen = 0;
  while (Clock::now() < deadline) {
    absl::StatusOr<v1::StreamInfo> info = c->DescribeStream(id);
    if (info.ok()) seen = info->last_frame_index();
    if (seen >= 5) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  EXPECT_GE(seen, 5) << "the replay did not start; client log:\n" << ReadAll(client_log);
  EXPECT_TRUE(server_.StopGracefully());
  ASSERT_OK_AND_ASSIGN(StoredState kept, ReadStoredState(db_path_, id));
  EXPECT_FALSE(kept.closed);
  EXPECT_EQ(kept.snapshot_frame, kept.max_point_frame);
  ASSERT_EQ(StartServer("server2.log", port), port);

  int wstatus = 0;
  ASSERT_EQ(waitpid(pid, &wstatus, 0), pid);
  const std::string log = ReadAll(client_log);
  ASSERT_TRUE(WIFEXITED(wstatus) && WEXITSTATUS(wstatus) == 0) << log;
  EXPECT_THAT(log, HasSubstr(absl::StrCat("reconnected 1 times; resumed after frames ",
                                          kept.snapshot_frame, "\n")));
  EXPECT_LT(kept.snapshot_frame, seq_.info.seq_length) << "the SIGTERM came after the replay";
  EXPECT_EQ(ReadAll(out), offline_);
  ExpectStoredOnceAsOffline(id, port);
}

// In process: the call attached at shutdown is told UNAVAILABLE, naming the
// stream, its last frame and that it can be resumed; a half-closed stream is
// kept too; a stream its client closed stays closed; a kept stream closed by
// CloseStream after the restart (without re-opening it) does not resume.
TEST_F(GracefulRestartTest, ShutdownTellsTheClientAndKeepsOnlyStreamsNotClosed) {
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s1, StartInProcess(false));
  ASSERT_OK_AND_ASSIGN(auto c1, ConnectLocal(s1->port()));
  client::ReplayOptions part;
  part.close_at_end = false;
  part.stop_after_frames = 3;
  for (const std::string id : {"half-closed", "client-closed", "closed-after"}) {
    part.stream_id = id;
    ASSERT_OK(client::ReplaySequence(*c1, seq_, part).status());
  }
  ASSERT_OK(c1->CloseStream("client-closed").status());
  client::ReplayOptions live;
  live.stream_id = "live";
  live.before_frame = [&](int64_t f) {
    if (f == 8) s1->Shutdown();  // the call is waiting for frame 8
    return true;
  };
  EXPECT_THAT(client::ReplaySequence(*c1, seq_, live),
              StatusIs(absl::StatusCode::kUnavailable,
                       ::testing::AllOf(HasSubstr("shutting down for a restart"),
                                        HasSubstr("'live' is kept at frame 7"),
                                        HasSubstr("can be resumed"))));
  s1.reset();

  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s2, StartInProcess(false));
  ASSERT_OK_AND_ASSIGN(auto c2, ConnectLocal(s2->port()));
  ASSERT_OK(c2->CloseStream("closed-after").status());
  EXPECT_THAT(c2->CloseStream("client-closed"),
              StatusIs(absl::StatusCode::kNotFound, ::testing::_));
  client::ReplayOptions probe;
  probe.close_at_end = false;
  probe.stop_after_frames = 1;
  const std::map<std::string, int64_t> expected = {
      {"live", 7}, {"half-closed", 3}, {"client-closed", 0}, {"closed-after", 0}};
  for (const auto& [id, last] : expected) {
    probe.stream_id = id;
    ASSERT_OK_AND_ASSIGN(client::ReplayResult r, client::ReplaySequence(*c2, seq_, probe));
    EXPECT_EQ(r.opened.resumed(), last > 0) << id;
    EXPECT_EQ(r.opened.last_frame_index(), last) << id;
  }
}

// close_streams_on_shutdown: the old behaviour, said in the status.
TEST_F(GracefulRestartTest, CloseStreamsOnShutdownClosesThem) {
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s1, StartInProcess(true));
  ASSERT_OK_AND_ASSIGN(auto c1, ConnectLocal(s1->port()));
  client::ReplayOptions live;
  live.stream_id = "closing";
  live.before_frame = [&](int64_t f) {
    if (f == 13) s1->Shutdown();
    return true;
  };
  EXPECT_THAT(client::ReplaySequence(*c1, seq_, live),
              StatusIs(absl::StatusCode::kUnavailable,
                       ::testing::AllOf(HasSubstr("'closing' is closed at frame 12"),
                                        HasSubstr("opening it again starts a new stream"))));
  s1.reset();
  ASSERT_OK_AND_ASSIGN(StoredState state, ReadStoredState(db_path_, "closing"));
  EXPECT_TRUE(state.closed);
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s2, StartInProcess(true));
  ASSERT_OK_AND_ASSIGN(auto c2, ConnectLocal(s2->port()));
  client::ReplayOptions probe;
  probe.stream_id = "closing";
  probe.stop_after_frames = 1;
  ASSERT_OK_AND_ASSIGN(client::ReplayResult r, client::ReplaySequence(*c2, seq_, probe));
  EXPECT_FALSE(r.opened.resumed());
  EXPECT_EQ(r.opened.last_frame_index(), 0);
}

TEST(CloseStreamsOnShutdownOptionTest, ConfigKey) {
  server::ServerOptions options;
  EXPECT_FALSE(options.close_streams_on_shutdown);
  ASSERT_OK(server::ApplyConfigText("close_streams_on_shutdown = true\n", "site.conf", &options));
  EXPECT_TRUE(options.close_streams_on_shutdown);
  EXPECT_THAT(server::ApplyConfigText("close_streams_on_shutdown = maybe\n", "site.conf", &options),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("site.conf:1: key 'close_streams_on_shutdown'")));
}

}  // namespace
}  // namespace moana::testing
