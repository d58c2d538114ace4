// The systemd notification protocol: SdNotify's datagrams on a socket of our
// own (path and abstract), the watchdog interval from the environment, and
// the real moana-server binary telling a fake service manager READY=1,
// WATCHDOG=1 pings and STOPPING=1 on SIGTERM.
#include "server/sd_notify.h"

#include <sys/socket.h>
#include <sys/time.h>
#include <sys/un.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <string>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/server/server_process.h"
#include "tests/server/server_test_util.h"
#include "tests/testing/status_matchers.h"

namespace moana::testing {
namespace {

using ::testing::HasSubstr;

// A datagram socket standing in for systemd's notify socket, bound at
// `name` (a path, or "@..." for the abstract namespace).
class FakeManager {
 public:
  explicit FakeManager(const std::string& name) : name_(name) {
    fd_ = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::memcpy(addr.sun_path, name.data(), name.size());
    if (name[0] == '@') addr.sun_path[0] = '\0';
    else std::filesystem::remove(name);
    bound_ = bind(fd_, reinterpret_cast<sockaddr*>(&addr),
                  static_cast<socklen_t>(offsetof(sockaddr_un, sun_path) + name.size())) == 0;
    timeval tv{.tv_sec = 10, .tv_usec = 0};
    setsockopt(fd_, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
  }
  ~FakeManager() {
    close(fd_);
    if (name_[0] != '@') std::filesystem::remove(name_);
  }
  bool bound() const { return bound_; }

  // The next datagram; "" after 10 s without one.
  std::string Receive() {
    char buf[4096];
    const ssize_t n = recv(fd_, buf, sizeof(buf), 0);
    return n > 0 ? std::string(buf, static_cast<size_t>(n)) : std::string();
  }

 private:
  const std::string name_;
  int fd_ = -1;
  bool bound_ = false;
};

class SdNotifyTest : public ::testing::Test {
 protected:
  void TearDown() override {
    unsetenv("NOTIFY_SOCKET");
    unsetenv("WATCHDOG_USEC");
    unsetenv("WATCHDOG_PID");
  }
  const std::string dir_ = TestDir("sd_notify");
};

TEST_F(SdNotifyTest, IsANoOpWithoutAServiceManager) {
  unsetenv("NOTIFY_SOCKET");
  EXPECT_OK(server::SdNotify("READY=1"));
}

TEST_F(SdNotifyTest, SendsTheStateToASocketPath) {
  const std::string path = absl::StrCat(dir_, "/notify.sock");
  FakeManager manager(path);
  ASSERT_TRUE(manager.bound());
  setenv("NOTIFY_SOCKET", path.c_str(), 1);
  ASSERT_OK(server::SdNotify("READY=1\nSTATUS=up"));
  EXPECT_EQ(manager.Receive(), "READY=1\nSTATUS=up");
}

TEST_F(SdNotifyTest, SendsTheStateToAnAbstractSocket) {
  const std::string name = absl::StrCat("@moana-sd-notify-test-", getpid());
  FakeManager manager(name);
  ASSERT_TRUE(manager.bound());
  setenv("NOTIFY_SOCKET", name.c_str(), 1);
  ASSERT_OK(server::SdNotify("WATCHDOG=1"));
  EXPECT_EQ(manager.Receive(), "WATCHDOG=1");
}

TEST_F(SdNotifyTest, RefusesARelativeSocketPathAndReportsAMissingOne) {
  setenv("NOTIFY_SOCKET", "relative.sock", 1);
  EXPECT_THAT(server::SdNotify("READY=1"), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("relative.sock")));
  setenv("NOTIFY_SOCKET", absl::StrCat(dir_, "/nobody-listens.sock").c_str(), 1);
  EXPECT_THAT(server::SdNotify("READY=1"), StatusIs(absl::StatusCode::kUnavailable, HasSubstr("nobody-listens")));
}

TEST_F(SdNotifyTest, WatchdogIntervalIsHalfOfWatchdogUsecForThisProcess) {
  unsetenv("WATCHDOG_USEC");
  EXPECT_EQ(server::SdWatchdogInterval(), absl::ZeroDuration());
  setenv("WATCHDOG_USEC", "30000000", 1);
  EXPECT_EQ(server::SdWatchdogInterval(), absl::Seconds(15));
  setenv("WATCHDOG_PID", absl::StrCat(getpid()).c_str(), 1);
  EXPECT_EQ(server::SdWatchdogInterval(), absl::Seconds(15));
  setenv("WATCHDOG_PID", absl::StrCat(getpid() + 1).c_str(), 1);
  EXPECT_EQ(server::SdWatchdogInterval(), absl::ZeroDuration());
  unsetenv("WATCHDOG_PID");
  setenv("WATCHDOG_USEC", "soon", 1);
  EXPECT_EQ(server::SdWatchdogInterval(), absl::ZeroDuration());
}

TEST_F(SdNotifyTest, ServerBinaryNotifiesReadyWatchdogAndStopping) {
  ServerProcess server(dir_);
  ASSERT_TRUE(std::filesystem::exists(server.binary()));
  const std::string name = absl::StrCat("@moana-sd-notify-server-test-", getpid());
  FakeManager manager(name);
  ASSERT_TRUE(manager.bound());
  // The child inherits the environment: systemd would set these.
  setenv("NOTIFY_SOCKET", name.c_str(), 1);
  setenv("WATCHDOG_USEC", "200000", 1);  // pings every 100 ms
  const int port = server.Start("server.log", 0, {"--shutdown-deadline", "1"});
  unsetenv("NOTIFY_SOCKET");
  unsetenv("WATCHDOG_USEC");
  ASSERT_GT(port, 0);
  EXPECT_THAT(manager.Receive(), HasSubstr(absl::StrCat("READY=1\nSTATUS=serving on port ", port)));
  EXPECT_EQ(manager.Receive(), "WATCHDOG=1");
  EXPECT_EQ(manager.Receive(), "WATCHDOG=1");
  ASSERT_TRUE(server.StopGracefully()) << server.log();
  bool stopping = false;  // watchdog pings may come before it
  for (int i = 0; i < 10000 && !stopping; ++i) {
    const std::string m = manager.Receive();
    if (m.empty()) break;
    stopping = m.rfind("STOPPING=1", 0) == 0;
  }
  EXPECT_TRUE(stopping);
}

}  // namespace
}  // namespace moana::testing
