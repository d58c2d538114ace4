// Faults of the trajectory database under the real `moana-server` binary (a
// child process with --db and a snapshot every few frames), each followed by
// a restart on the same path and a replay of the synthetic "ci" sequence
// that resumes: what the database holds at the end must be exactly an
// uninterrupted offline run's points, each stored once, and the fault must
// have been reported to the clients (GetServerStatus) while it lasted.
//
//  - the database file deleted, or replaced by another file, while the
//    server runs;
//  - a file that is not a database at the path when the server starts;
//  - a full disk (RLIMIT_FSIZE on the server process: every write past the
//    limit fails with EFBIG, as on a full file system; no root needed);
//  - SIGKILL again and again while writer batches are in flight.
//
// And a file that is not a database refused at start (the server exits
// non-zero naming the path and why).
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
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
using ::testing::HasSubstr;

constexpr int kSnapshotEvery = 5;

class StoreFaultsTest : public ServerBinaryTest {
 protected:
  StoreFaultsTest() : ServerBinaryTest("store_faults", "site.db") {}

  std::vector<std::string> ServerArgs() const {
    return {"--db", db_path_, "--snapshot-every", absl::StrCat(kSnapshotEvery), "--workers", "2",
            "--shutdown-deadline", "1"};
  }
  int StartServer(const std::string& log_name, int port = 0) {
    return server_.Start(log_name, port, ServerArgs());
  }

  // Waits until nothing is queued for the store and the writer has processed
  // every write (GetServerStatus), for up to 20 s.
  static void WaitForWriter(client::TrackerClient& c) {
    const auto deadline = Clock::now() + std::chrono::seconds(20);
    while (Clock::now() < deadline) {
      absl::StatusOr<v1::ServerStatus> s = c.GetServerStatus();
      if (s.ok() && s->store().queued_items() == 0) {
        std::this_thread::sleep_for(std::chrono::milliseconds(200));
        absl::StatusOr<v1::ServerStatus> again = c.GetServerStatus();
        if (again.ok() && again->store().queued_items() == 0 &&
            again->store().durable_through() == s->store().durable_through()) {
          return;
        }
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    ADD_FAILURE() << "the store's writer did not settle within 20 s";
  }

  // The replay of the whole sequence on a restarted server: it resumes the
  // stream (`expect_resumed`) and finishes it; then the stored points must be
  // the offline run's, each once, and every track's length its point count.
  void ResumeAndExpectEverythingStoredOnce(const std::string& id, int port, bool expect_resumed) {
    ASSERT_OK_AND_ASSIGN(auto c, ConnectLocal(port));
    client::ReplayOptions replay;
    replay.stream_id = id;
    replay.close_at_end = false;
    ASSERT_OK_AND_ASSIGN(client::ReplayResult r, client::ReplaySequence(*c, seq_, replay));
    EXPECT_EQ(r.opened.resumed(), expect_resumed);
    EXPECT_EQ(r.frames_rejected, 0);
    WaitForWriter(*c);
    ExpectStoredOnce(*c, id);
  }

  // Starts the server (c_ its client) and replays frames 1..`frames` of
  // stream `id`, kept open, until the writer has stored them.
  client::ReplayResult StartAndReplayFirst(const std::string& id, int frames) {
    client::ReplayResult r;
    const int port = StartServer("server1.log");
    EXPECT_GT(port, 0);
    absl::StatusOr<std::unique_ptr<client::TrackerClient>> c = ConnectLocal(port);
    EXPECT_TRUE(c.ok()) << c.status();
    if (port <= 0 || !c.ok()) return r;
    c_ = *std::move(c);
    replay_.stream_id = id;
    replay_.close_at_end = false;
    replay_.stop_after_frames = frames;
    absl::StatusOr<client::ReplayResult> part = client::ReplaySequence(*c_, seq_, replay_);
    EXPECT_TRUE(part.ok()) << part.status();
    if (!part.ok()) return r;
    EXPECT_EQ(part->frames_rejected, 0);
    WaitForWriter(*c_);
    return *std::move(part);
  }

  void ExpectStoredOnce(client::TrackerClient& c, const std::string& id) {
    ExpectStoredOnceAs(c, id, offline_);
  }

  std::unique_ptr<client::TrackerClient> c_;
  client::ReplayOptions replay_;

  // Runs the server on the database to its exit (it must not start), and
  // expects a failure exit whose message names the path and `why`.
  void ExpectRefusedAtStart(const std::string& why) {
    const std::string log = absl::StrCat(dir_, "/refused.log");
    std::vector<std::string> argv_s = {server_.binary(), "--listen", "127.0.0.1:0",
                                       "--http-listen", "off"};
    for (const std::string& a : ServerArgs()) argv_s.push_back(a);
    const pid_t pid = fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      FILE* out = std::fopen(log.c_str(), "w");
      if (out != nullptr) {
        dup2(fileno(out), STDOUT_FILENO);
        dup2(fileno(out), STDERR_FILENO);
      }
      std::vector<char*> argv;
      for (const std::string& a : argv_s) argv.push_back(const_cast<char*>(a.c_str()));
      argv.push_back(nullptr);
      execv(argv[0], argv.data());
      _exit(127);
    }
    int wstatus = 0;
    const auto deadline = Clock::now() + std::chrono::seconds(30);
    pid_t done = 0;
    while ((done = waitpid(pid, &wstatus, WNOHANG)) == 0 && Clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    if (done != pid) {
      kill(pid, SIGKILL);
      waitpid(pid, &wstatus, 0);
      FAIL() << "moana-server started on a database it should refuse; its log:\n" << ReadAll(log);
    }
    EXPECT_TRUE(WIFEXITED(wstatus) && WEXITSTATUS(wstatus) != 0) << ReadAll(log);
    EXPECT_THAT(ReadAll(log), HasSubstr(db_path_));
    EXPECT_THAT(ReadAll(log), HasSubstr(why));
  }

};

// The file deleted under the running server (an operator's `rm site.db`):
// SQLite would go on writing to the unlinked file and a restart would find
// an empty database. The store notices at its next write, saves what was
// committed back at the path and reports it; tracking goes on; the
// restarted server resumes the stream from the saved file.
TEST_F(StoreFaultsTest, DeletedDatabaseIsSavedBackReportedAndResumedFrom) {
  const std::string id = "ci-deleted";
  const client::ReplayResult part1 = StartAndReplayFirst(id, 30);
  ASSERT_NE(c_, nullptr);
  client::TrackerClient* c = c_.get();
  client::ReplayOptions replay = replay_;

  ASSERT_TRUE(std::filesystem::remove(db_path_));
  // The rest of the sequence: tracked and answered as if nothing happened.
  replay.stop_after_frames = 0;
  ASSERT_OK_AND_ASSIGN(client::ReplayResult part2, client::ReplaySequence(*c, seq_, replay));
  EXPECT_TRUE(part2.opened.resumed());
  EXPECT_EQ(part2.frames_rejected, 0);
  std::vector<v1::TrackPoint> all = part1.points;
  all.insert(all.end(), part2.points.begin(), part2.points.end());
  EXPECT_EQ(MotBytes(client::PointsToRows(all), "client.txt"), offline_);

  // Reported to clients, naming the path and what to do.
  const auto deadline = Clock::now() + std::chrono::seconds(20);
  std::string writer_status;
  while (writer_status.empty() && Clock::now() < deadline) {
    ASSERT_OK_AND_ASSIGN(v1::ServerStatus s, c->GetServerStatus());
    writer_status = s.store().writer_status();
    if (writer_status.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  EXPECT_THAT(writer_status, HasSubstr(db_path_));
  EXPECT_THAT(writer_status, HasSubstr("deleted or replaced"));
  EXPECT_THAT(writer_status, HasSubstr("restart"));
  EXPECT_TRUE(std::filesystem::exists(db_path_)) << "nothing was saved back at the path";

  server_.Kill();
  const int port2 = StartServer("server2.log");
  ASSERT_GT(port2, 0);
  ResumeAndExpectEverythingStoredOnce(id, port2, /*expect_resumed=*/true);
}

// Another file moved over the path while the server runs: it is left alone,
// the open database is saved beside it, and the restart refuses the foreign
// file naming the path; with the saved file put back, the stream resumes.
TEST_F(StoreFaultsTest, ReplacedDatabaseIsSavedBesideAndTheStrangerRefusedAtRestart) {
  const std::string id = "ci-replaced";
  StartAndReplayFirst(id, 20);
  ASSERT_NE(c_, nullptr);
  client::TrackerClient* c = c_.get();
  client::ReplayOptions replay = replay_;
  const std::string garbage = absl::StrCat(dir_, "/garbage");
  {
    std::ofstream out(garbage, std::ios::binary);
    for (int i = 0; i < 2000; ++i) out << "this is not an SQLite database. ";
  }
  std::filesystem::rename(garbage, db_path_);
  replay.stop_after_frames = 10;
  ASSERT_OK_AND_ASSIGN(client::ReplayResult part2, client::ReplaySequence(*c, seq_, replay));
  EXPECT_EQ(part2.frames_rejected, 0);
  WaitForWriter(*c);
  ASSERT_OK_AND_ASSIGN(v1::ServerStatus s, c->GetServerStatus());
  EXPECT_THAT(s.store().writer_status(), HasSubstr("deleted or replaced"));
  EXPECT_THAT(s.store().writer_status(), HasSubstr(".recovered-"));
  std::string recovered;
  for (const auto& e : std::filesystem::directory_iterator(dir_)) {
    if (e.path().filename().string().rfind("site.db.recovered-", 0) == 0) {
      recovered = e.path().string();
    }
  }
  ASSERT_FALSE(recovered.empty()) << "no saved copy beside the path";

  // The stranger at the path is refused at start, naming the path.
  server_.Kill();
  ExpectRefusedAtStart("not a database");

  // The operator puts the saved file back.
  RemoveDb();
  std::filesystem::rename(recovered, db_path_);
  const int port2 = StartServer("server2.log");
  ASSERT_GT(port2, 0);
  ResumeAndExpectEverythingStoredOnce(id, port2, /*expect_resumed=*/true);
}

TEST_F(StoreFaultsTest, GarbageAtTheDatabasePathIsRefusedAtStartNamingIt) {
  {
    std::ofstream out(db_path_, std::ios::binary);
    for (int i = 0; i < 500; ++i) out << "garbage, not SQLite ";
  }
  ExpectRefusedAtStart("not a database");
  // A cut database (a copy that stopped half-way) too.
  RemoveDb();
  const int port = StartServer("whole.log");
  ASSERT_GT(port, 0);
  ASSERT_TRUE(server_.StopGracefully());
  const std::string whole = ReadAll(db_path_);
  ASSERT_GT(whole.size(), 4096u);
  {
    std::ofstream out(db_path_, std::ios::binary | std::ios::trunc);
    out << whole.substr(0, 100);
  }
  ExpectRefusedAtStart(db_path_);
}

// A full disk: the server may write only so many bytes to any file. Frames
// are still tracked and answered, the failed writes are reported naming the
// database, and after a restart with room the replay (resumed from the
// newest snapshot the store accepted, which never lies past a lost point, or
// from the start) stores every frame's points once.
TEST_F(StoreFaultsTest, FullDiskLosesNothingOnceThereIsRoomAndIsReported) {
  const std::string id = "ci-full";
  // Room for the first frames' points and snapshots (about 1 MiB each with
  // the appearance models; the WAL file grows by every commit until a
  // checkpoint at 4 MiB, which it never reaches); the rest does not fit.
  constexpr rlim_t kFileLimitBytes = 3 * 1024 * 1024;
  server_.SetChildSetup([] {
    signal(SIGXFSZ, SIG_IGN);  // a write past the limit fails with EFBIG
    const rlimit limit{kFileLimitBytes, kFileLimitBytes};
    setrlimit(RLIMIT_FSIZE, &limit);
  });
  const int port = StartServer("full.log");
  ASSERT_GT(port, 0);
  ASSERT_OK_AND_ASSIGN(auto c, ConnectLocal(port));
  client::ReplayOptions replay;
  replay.stream_id = id;
  replay.close_at_end = false;
  ASSERT_OK_AND_ASSIGN(client::ReplayResult full, client::ReplaySequence(*c, seq_, replay));
  EXPECT_EQ(full.frames_rejected, 0);
  EXPECT_EQ(MotBytes(full.rows, "client.txt"), offline_) << "tracking depended on the disk";
  WaitForWriter(*c);
  ASSERT_OK_AND_ASSIGN(v1::ServerStatus s, c->GetServerStatus());
  EXPECT_GT(s.store().committed_points(), 0) << "nothing fitted: the limit is too small";
  EXPECT_GT(s.store().failed_items() + s.store().sink_write_errors(), 0)
      << "nothing failed: the limit is too large for the test";
  EXPECT_THAT(s.store().last_error(), HasSubstr(db_path_));
  EXPECT_THAT(s.store().last_error(),
              ::testing::AnyOf(HasSubstr("disk I/O error"), HasSubstr("disk is full"),
                               HasSubstr("not stored")));
  EXPECT_LE(std::filesystem::file_size(db_path_), kFileLimitBytes);

  server_.Kill();
  server_.SetChildSetup(nullptr);
  const int port2 = StartServer("roomy.log");
  ASSERT_GT(port2, 0);
  ASSERT_OK_AND_ASSIGN(auto c2, ConnectLocal(port2));
  ASSERT_OK_AND_ASSIGN(client::ReplayResult again, client::ReplaySequence(*c2, seq_, replay));
  EXPECT_EQ(again.frames_rejected, 0);
  WaitForWriter(*c2);
  ExpectStoredOnce(*c2, id);
}

// SIGKILL four times during one reconnecting replay, each time without
// waiting for the writer, with a snapshot every few frames (so that a batch
// with a snapshot blob is usually being written): every restart resumes
// from the newest committed snapshot, and in the end every frame's points
// are stored once and each track's length is its number of points.
TEST_F(StoreFaultsTest, KilledMidBatchAgainAndAgainStoresEveryFrameOnce) {
  const std::string id = "ci-killed";
  const int port = PickFreePort();
  ASSERT_GT(port, 0);
  ASSERT_EQ(StartServer("start.log", port), port);
  ASSERT_OK_AND_ASSIGN(auto c, ConnectLocal(port));
  const std::vector<int64_t> kill_before = {14, 27, 41, 53};
  size_t kills = 0;
  client::ReplayOptions replay;
  replay.stream_id = id;
  replay.close_at_end = false;
  replay.reconnect_timeout_s = 60;
  replay.before_frame = [&](int64_t f) {
    if (kills < kill_before.size() && f == kill_before[kills]) {
      server_.Kill();
      ++kills;
      EXPECT_EQ(StartServer(absl::StrCat("restart", kills, ".log"), port), port);
    }
    return true;
  };
  ASSERT_OK_AND_ASSIGN(client::ReplayResult r, client::ReplaySequence(*c, seq_, replay));
  ASSERT_EQ(kills, kill_before.size());
  EXPECT_EQ(r.reconnects, static_cast<int>(kill_before.size()));
  EXPECT_EQ(MotBytes(r.rows, "client.txt"), offline_);
  ASSERT_OK_AND_ASSIGN(auto c2, ConnectLocal(port));
  WaitForWriter(*c2);
  ExpectStoredOnce(*c2, id);
}

}  // namespace
}  // namespace moana::testing
