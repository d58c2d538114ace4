// The real `moana-server` binary as a child process, for the tests that kill
// or stop it and start it again on the same database (crash and graceful
// restart): start on a port (0: any) and learn it from the startup line,
// SIGKILL, SIGTERM with the exit status.
#ifndef MOANA_TESTS_SERVER_SERVER_PROCESS_H_
#define MOANA_TESTS_SERVER_SERVER_PROCESS_H_

#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <map>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "gtest/gtest.h"
#include "tests/server/server_test_util.h"

namespace moana::testing {

// A free port on 127.0.0.1 for a server that must come back on the same
// address after a restart; -1 when none was found. Taken below the kernel's
// ephemeral range, so that while the server is down no other socket (a
// bind to port 0, an outgoing connection of another test) is handed it.
inline int PickFreePort() {
  int ephemeral_low = 32768;
  {
    std::FILE* f = std::fopen("/proc/sys/net/ipv4/ip_local_port_range", "r");
    if (f != nullptr) {
      int low = 0, high = 0;
      if (std::fscanf(f, "%d %d", &low, &high) == 2 && low > 2048) ephemeral_low = low;
      std::fclose(f);
    }
  }
  const int first = std::min(10000, ephemeral_low / 2);
  std::mt19937 random(static_cast<unsigned>(getpid()) * 2654435761u ^
                      static_cast<unsigned>(
                          std::chrono::steady_clock::now().time_since_epoch().count()));
  std::uniform_int_distribution<int> pick(first, ephemeral_low - 1);
  for (int attempt = 0; attempt < 100; ++attempt) {
    const int port = pick(random);
    const int fd = socket(AF_INET, SOCK_STREAM, 0);
    if (fd < 0) return -1;
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    addr.sin_port = htons(static_cast<uint16_t>(port));
    const bool free = bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0;
    close(fd);
    if (free) return port;
  }
  return -1;
}

class ServerProcess {
 public:
  // Logs go to `dir`/<log name>.
  explicit ServerProcess(std::string dir)
      : binary_(absl::StrCat(MOANA_BINARY_DIR, "/server/moana-server")), dir_(std::move(dir)) {}
  ~ServerProcess() { Kill(); }
  ServerProcess(const ServerProcess&) = delete;
  ServerProcess& operator=(const ServerProcess&) = delete;

  const std::string& binary() const { return binary_; }
  bool running() const { return pid_ > 0; }
  pid_t pid() const { return pid_; }

  // Run in the child between fork and exec by the next Starts (resource
  // limits, signal dispositions; only async-signal-safe calls). Null: none.
  void SetChildSetup(std::function<void()> setup) { child_setup_ = std::move(setup); }

  // Starts `moana-server --listen 127.0.0.1:<port> <args>` and returns its
  // port, read from its startup line ("listening on port N"); -1 on failure
  // (with a test failure saying why).
  int Start(const std::string& log_name, int port, const std::vector<std::string>& args) {
    log_ = absl::StrCat(dir_, "/", log_name);
    std::filesystem::remove(log_);
    // No web port: parallel test runs would fight over the default 8080.
    std::vector<std::string> argv_s = {binary_, "--listen", absl::StrCat("127.0.0.1:", port),
                                       "--http-listen", "off"};
    argv_s.insert(argv_s.end(), args.begin(), args.end());
    const pid_t pid = fork();
    if (pid < 0) {
      ADD_FAILURE() << "fork failed";
      return -1;
    }
    if (pid == 0) {
      FILE* out = std::fopen(log_.c_str(), "w");
      if (out != nullptr) {
        dup2(fileno(out), STDOUT_FILENO);
        dup2(fileno(out), STDERR_FILENO);
      }
      if (child_setup_) child_setup_();
      std::vector<char*> argv;
      for (const std::string& a : argv_s) argv.push_back(const_cast<char*>(a.c_str()));
      argv.push_back(nullptr);
      execv(binary_.c_str(), argv.data());
      _exit(127);
    }
    pid_ = pid;
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    const std::string marker = "listening on port ";
    while (std::chrono::steady_clock::now() < deadline) {
      const std::string text = ReadAll(log_);
      const size_t at = text.find(marker);
      if (at != std::string::npos) {
        int bound = 0;
        if (std::sscanf(text.c_str() + at + marker.size(), "%d", &bound) == 1 && bound > 0) {
          return bound;
        }
      }
      int wstatus = 0;
      if (waitpid(pid_, &wstatus, WNOHANG) == pid_) {
        pid_ = -1;
        ADD_FAILURE() << "moana-server exited before listening; its log:\n" << text;
        return -1;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    ADD_FAILURE() << "moana-server did not start listening within 30 s; its log:\n"
                  << ReadAll(log_);
    Kill();
    return -1;
  }

  void Kill() {
    if (pid_ <= 0) return;
    kill(pid_, SIGKILL);
    int wstatus = 0;
    waitpid(pid_, &wstatus, 0);
    pid_ = -1;
  }

  // SIGTERM, then waits up to 20 s for the exit (SIGKILL after that). True
  // when it exited with status 0.
  bool StopGracefully() {
    if (pid_ <= 0) return false;
    kill(pid_, SIGTERM);
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
    while (std::chrono::steady_clock::now() < deadline) {
      int wstatus = 0;
      if (waitpid(pid_, &wstatus, WNOHANG) == pid_) {
        pid_ = -1;
        return WIFEXITED(wstatus) && WEXITSTATUS(wstatus) == 0;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    ADD_FAILURE() << "moana-server did not stop within 20 s of SIGTERM; its log:\n"
                  << ReadAll(log_);
    Kill();
    return false;
  }

  // The log of the latest Start.
  std::string log() const { return ReadAll(log_); }

 private:
  const std::string binary_;
  const std::string dir_;
  std::string log_;
  pid_t pid_ = -1;
  std::function<void()> child_setup_;
};

// Every *.log file of `dir` (the servers' and clients' output), for a failed
// test's report.
inline std::string LogsOf(const std::string& dir) {
  std::string all;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    if (entry.path().extension() != ".log") continue;
    absl::StrAppend(&all, "----- ", entry.path().filename().string(), "\n",
                    ReadAll(entry.path().string()));
  }
  return all;
}

// A client of the server on 127.0.0.1:`port`.
inline absl::StatusOr<std::unique_ptr<client::TrackerClient>> ConnectLocal(int port) {
  client::ClientOptions options;
  options.address = absl::StrCat("127.0.0.1:", port);
  options.rpc_timeout_s = 10;
  return client::TrackerClient::Connect(options);
}

inline v1::QueryTrajectoriesRequest AllPointsOf(const std::string& stream_id) {
  v1::QueryTrajectoriesRequest q;
  q.set_stream_id(stream_id);
  return q;
}

// Largest frame index among the stream's stored points (0 when none).
inline int64_t StoredMaxFrame(client::TrackerClient& c, const std::string& stream_id) {
  absl::StatusOr<std::vector<v1::TrackPoint>> points = c.QueryAllPoints(AllPointsOf(stream_id));
  if (!points.ok()) return 0;
  int64_t max_frame = 0;
  for (const v1::TrackPoint& p : *points) max_frame = std::max(max_frame, p.frame_index());
  return max_frame;
}

// The stored points of `stream_id` against `offline_mot` (the offline run's
// result file): every point once, byte-identical, and each track's summary
// length equal to its number of stored points (a point written twice would
// count twice).
inline void ExpectStoredOnceAs(client::TrackerClient& c, const std::string& stream_id,
                               const std::string& offline_mot) {
  absl::StatusOr<std::vector<v1::TrackPoint>> stored = c.QueryAllPoints(AllPointsOf(stream_id));
  ASSERT_TRUE(stored.ok()) << stored.status();
  absl::StatusOr<std::string> stored_mot = client::FormatPoints(*stored, "mot");
  ASSERT_TRUE(stored_mot.ok()) << stored_mot.status();
  EXPECT_EQ(*stored_mot, offline_mot) << "the stored points are not the offline run's";
  std::map<int64_t, int64_t> points_per_track;
  for (const v1::TrackPoint& p : *stored) ++points_per_track[p.track_id()];
  ASSERT_FALSE(points_per_track.empty());
  for (const auto& [track, n] : points_per_track) {
    absl::StatusOr<v1::GetTrackResponse> t = c.GetTrack(stream_id, track);
    ASSERT_TRUE(t.ok()) << t.status();
    EXPECT_EQ(t->track().length(), n) << "track " << track << " has points written twice";
  }
}

// A fixture for the tests of the real binary on a database of the test's
// own: TestDir(area/<test name>) (one folder per test: ctest may run the
// tests of a file in parallel) holds the database `db_name` (removed at the
// start) and the logs, printed when the test fails; seq_ is the ci
// sequence, offline_ its offline result (`moana track` with images).
class ServerBinaryTest : public ::testing::Test {
 protected:
  ServerBinaryTest(const std::string& area, const std::string& db_name)
      : dir_(TestDir(absl::StrCat(
            area, "/", ::testing::UnitTest::GetInstance()->current_test_info()->name()))),
        db_path_(absl::StrCat(dir_, "/", db_name)),
        server_(dir_) {}

  void SetUp() override {
    ASSERT_TRUE(std::filesystem::exists(server_.binary()))
        << server_.binary() << " is missing: build the moana-server target before this test";
    absl::StatusOr<core::Sequence> seq = LoadCiSequence();
    ASSERT_TRUE(seq.ok()) << seq.status();
    seq_ = *std::move(seq);
    RemoveDb();
    absl::StatusOr<std::string> offline =
        OfflineResult(seq_, core::TrackerOptions::Tuned(), /*use_images=*/true,
                      absl::StrCat(dir_, "/offline.txt"));
    ASSERT_TRUE(offline.ok()) << offline.status();
    offline_ = *std::move(offline);
  }

  void TearDown() override {
    server_.Kill();
    if (HasFailure()) std::fprintf(stderr, "logs of %s:\n%s", dir_.c_str(), LogsOf(dir_).c_str());
  }

  // The database and its WAL and shared-memory files.
  void RemoveDb() {
    for (const char* suffix : {"", "-wal", "-shm"}) {
      std::filesystem::remove(absl::StrCat(db_path_, suffix));
    }
  }

  // `rows` as `moana track` writes them, as bytes (also left in dir_/name).
  std::string MotBytes(const std::vector<core::MotRow>& rows, const std::string& name) {
    const std::string path = absl::StrCat(dir_, "/", name);
    const absl::Status st = core::WriteMotFile(path, rows);
    EXPECT_TRUE(st.ok()) << st;
    return ReadAll(path);
  }

  const std::string dir_;
  const std::string db_path_;
  ServerProcess server_;
  core::Sequence seq_;
  std::string offline_;
};

}  // namespace moana::testing

#endif  // MOANA_TESTS_SERVER_SERVER_PROCESS_H_
