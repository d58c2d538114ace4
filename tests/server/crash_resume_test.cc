// Crash safety of the real `moana-server` binary: it runs as a child process
// with a SQLite database and a tracker snapshot every 10 frames; a replay of
// the synthetic "ci" sequence is interrupted after frame 35 by SIGKILL; the
// server restarted on the same database restores the stream from its
// snapshot at frame 30 and the replay finishes. The stored points, and the
// points the client received (up to the snapshot from the first server, the
// rest from the second), are then exactly those of an uninterrupted offline
// run.
#include <chrono>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/server/server_process.h"
#include "tests/server/server_test_util.h"
#include "tests/testing/status_matchers.h"

namespace moana::testing {
namespace {

using Clock = std::chrono::steady_clock;

constexpr int kSnapshotEvery = 10;

class CrashResumeTest : public ServerBinaryTest {
 protected:
  CrashResumeTest() : ServerBinaryTest("crash_resume", "x.db") {}

  // Starts the server on 127.0.0.1:0 with the database; its port, or -1.
  int StartServer(const std::string& log_name) {
    return server_.Start(log_name, 0,
                         {"--db", db_path_, "--snapshot-every", absl::StrCat(kSnapshotEvery),
                          "--workers", "2", "--shutdown-deadline", "1"});
  }
  void KillServer() { server_.Kill(); }
  bool StopServerGracefully() { return server_.StopGracefully(); }

  static absl::StatusOr<std::unique_ptr<client::TrackerClient>> Connect(int port) {
    return ConnectLocal(port);
  }
  static v1::QueryTrajectoriesRequest AllOf(const std::string& stream_id) {
    return AllPointsOf(stream_id);
  }
};

TEST_F(CrashResumeTest, KilledServerResumesFromItsSnapshotAndStoresEveryPointOnce) {
  const std::string id = "ci-crash";
  const int64_t kSnapshotFrame = 3 * kSnapshotEvery;  // the newest snapshot before the kill
  const int64_t kKillAfter = kSnapshotFrame + 5;
  ASSERT_GT(seq_.info.seq_length, kKillAfter + 10);
  const std::string& offline = offline_;

  const int port1 = StartServer("server1.log");
  ASSERT_GT(port1, 0);
  ASSERT_OK_AND_ASSIGN(auto c1, Connect(port1));
  client::ReplayOptions replay;
  replay.stream_id = id;
  // Frames 1..30: these replies are the client's part of the final result.
  replay.stop_after_frames = kSnapshotFrame;
  ASSERT_OK_AND_ASSIGN(client::ReplayResult part1, client::ReplaySequence(*c1, seq_, replay));
  EXPECT_FALSE(part1.opened.resumed());
  ASSERT_EQ(part1.frames_sent, kSnapshotFrame);
  ASSERT_EQ(part1.frames_rejected, 0);

  // Frames 31..35 on the same server (an in-process resume), then, with the
  // call still open before frame 36, SIGKILL. Their replies are lost with the
  // server's state after the snapshot: the restarted server tracks them again.
  bool killed = false;
  replay.stop_after_frames = 0;
  replay.before_frame = [&](int64_t f) {
    if (f <= kKillAfter) return true;
    // Once a point of a frame after the snapshot is committed, the snapshot
    // (queued before it in the store's FIFO) is committed too.
    const auto deadline = Clock::now() + std::chrono::seconds(20);
    while (StoredMaxFrame(*c1, id) <= kSnapshotFrame && Clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    KillServer();
    killed = true;
    return false;  // cancels the call
  };
  absl::StatusOr<client::ReplayResult> part2 = client::ReplaySequence(*c1, seq_, replay);
  ASSERT_TRUE(killed) << part2.status();
  EXPECT_FALSE(part2.ok());

  // Restart on the same database; the same replay continues after the
  // snapshot.
  const int port2 = StartServer("server2.log");
  ASSERT_GT(port2, 0);
  ASSERT_OK_AND_ASSIGN(auto c2, Connect(port2));
  replay.before_frame = nullptr;
  replay.close_at_end = false;
  ASSERT_OK_AND_ASSIGN(client::ReplayResult part3, client::ReplaySequence(*c2, seq_, replay));
  EXPECT_TRUE(part3.opened.resumed());
  EXPECT_EQ(part3.opened.last_frame_index(), kSnapshotFrame);
  EXPECT_EQ(part3.frames_sent, seq_.info.seq_length - kSnapshotFrame);
  EXPECT_EQ(part3.frames_rejected, 0);

  // (b) What the client received is the uninterrupted result.
  std::vector<v1::TrackPoint> combined = part1.points;
  combined.insert(combined.end(), part3.points.begin(), part3.points.end());
  EXPECT_EQ(MotBytes(client::PointsToRows(combined), "combined.txt"), offline);

  // (a) The database holds every point exactly once: wait until the last
  // frame's step is committed (points of the last frame appear), then compare.
  int64_t last_frame = 0;
  for (const v1::TrackPoint& p : part3.points) last_frame = std::max(last_frame, p.frame_index());
  const auto deadline = Clock::now() + std::chrono::seconds(20);
  while (StoredMaxFrame(*c2, id) < last_frame && Clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_OK_AND_ASSIGN(std::vector<v1::TrackPoint> stored, c2->QueryAllPoints(AllOf(id)));
  ASSERT_OK_AND_ASSIGN(std::string stored_mot, client::FormatPoints(stored, "mot"));
  EXPECT_EQ(stored_mot, offline);
  EXPECT_EQ(stored.size(), client::PointsToRows(combined).size());

  // A stream closed by CloseStream starts fresh after a restart: the
  // graceful stop (SIGTERM) flushes the close into the store first.
  ASSERT_OK(c2->CloseStream(id).status());
  ASSERT_TRUE(StopServerGracefully());
  const int port3 = StartServer("server3.log");
  ASSERT_GT(port3, 0);
  ASSERT_OK_AND_ASSIGN(auto c3, Connect(port3));
  replay.stop_after_frames = 1;
  ASSERT_OK_AND_ASSIGN(client::ReplayResult fresh, client::ReplaySequence(*c3, seq_, replay));
  EXPECT_FALSE(fresh.opened.resumed());
  EXPECT_EQ(fresh.opened.last_frame_index(), 0);
}

// The same crash within one replay that reconnects (ReplayOptions::
// reconnect_timeout_s, `moana-client replay --reconnect`): SIGKILL before
// frame 36, restart on the same port; the replay is told resumed after 30,
// drops the replies to 31..35 it had received, sends them again and its
// result is the uninterrupted one.
TEST_F(CrashResumeTest, ReconnectingReplayDropsTheRepliesAfterTheSnapshot) {
  const std::string id = "ci-crash-reconnect";
  const int64_t kSnapshotFrame = 3 * kSnapshotEvery;
  const int64_t kKillBefore = kSnapshotFrame + 6;
  const std::string& offline = offline_;
  const int port = PickFreePort();
  ASSERT_GT(port, 0);
  const std::vector<std::string> args = {"--db", db_path_, "--snapshot-every",
                                         absl::StrCat(kSnapshotEvery), "--workers", "2"};
  ASSERT_EQ(server_.Start("server1.log", port, args), port);
  ASSERT_OK_AND_ASSIGN(auto c, Connect(port));
  client::ReplayOptions replay;
  replay.stream_id = id;
  replay.reconnect_timeout_s = 60;
  bool killed = false;
  int port2 = -1;
  replay.before_frame = [&](int64_t f) {
    if (f != kKillBefore || killed) return true;
    // Once a point of a frame after the snapshot is committed, so is the
    // snapshot (queued before it).
    const auto deadline = Clock::now() + std::chrono::seconds(20);
    while (StoredMaxFrame(*c, id) <= kSnapshotFrame && Clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    KillServer();
    killed = true;
    port2 = server_.Start("server2.log", port, args);
    return true;
  };
  ASSERT_OK_AND_ASSIGN(client::ReplayResult r, client::ReplaySequence(*c, seq_, replay));
  ASSERT_TRUE(killed);
  ASSERT_EQ(port2, port);
  EXPECT_EQ(r.reconnects, 1);
  EXPECT_THAT(r.resumed_after, ::testing::ElementsAre(kSnapshotFrame));
  // 31..35 were sent twice.
  EXPECT_EQ(r.frames_sent, seq_.info.seq_length + (kKillBefore - 1 - kSnapshotFrame));
  EXPECT_EQ(MotBytes(r.rows, "reconnected.txt"), offline);
  EXPECT_EQ(r.rows.size(), client::PointsToRows(r.points).size());
}

TEST_F(CrashResumeTest, RestoreWithOtherOptionsIsRefusedNamingTheField) {
  const std::string id = "ci-mismatch";
  const int port1 = StartServer("mismatch1.log");
  ASSERT_GT(port1, 0);
  ASSERT_OK_AND_ASSIGN(auto c1, Connect(port1));
  client::ReplayOptions replay;
  replay.stream_id = id;
  replay.stop_after_frames = kSnapshotEvery + 2;
  ASSERT_OK_AND_ASSIGN(client::ReplayResult part1, client::ReplaySequence(*c1, seq_, replay));
  ASSERT_EQ(part1.frames_rejected, 0);
  const auto deadline = Clock::now() + std::chrono::seconds(20);
  while (StoredMaxFrame(*c1, id) <= kSnapshotEvery && Clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  KillServer();

  const int port2 = StartServer("mismatch2.log");
  ASSERT_GT(port2, 0);
  ASSERT_OK_AND_ASSIGN(auto c2, Connect(port2));
  client::ReplayOptions other = replay;
  other.stop_after_frames = 1;
  other.tracker.tau_s += 0.05;
  EXPECT_THAT(client::ReplaySequence(*c2, seq_, other),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       ::testing::AllOf(::testing::HasSubstr("open.options"),
                                        ::testing::HasSubstr("tau_s="))));
  // With the stored options it resumes from the snapshot.
  replay.stop_after_frames = 1;
  ASSERT_OK_AND_ASSIGN(client::ReplayResult again, client::ReplaySequence(*c2, seq_, replay));
  EXPECT_TRUE(again.opened.resumed());
  EXPECT_EQ(again.opened.last_frame_index(), kSnapshotEvery);
}

TEST(SnapshotOptionTest, ConfigKeyAndValidation) {
  server::ServerOptions options;
  EXPECT_EQ(options.snapshot_interval_frames, 50);
  ASSERT_OK(server::ApplyConfigText("snapshot_interval_frames = 7\n", "site.conf", &options));
  EXPECT_EQ(options.snapshot_interval_frames, 7);
  EXPECT_THAT(server::ApplyConfigText("snapshot_interval_frames = x\n", "site.conf", &options),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       ::testing::HasSubstr("site.conf:1: key 'snapshot_interval_frames'")));
  options.snapshot_interval_frames = 0;
  EXPECT_OK(options.Validate());
  options.snapshot_interval_frames = -1;
  EXPECT_THAT(options.Validate(), StatusIs(absl::StatusCode::kInvalidArgument,
                                           ::testing::HasSubstr("snapshot_interval_frames")));
}

}  // namespace
}  // namespace moana::testing
