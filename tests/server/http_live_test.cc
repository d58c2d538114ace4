// The live endpoints of the web API in process on 127.0.0.1:0: SSE delivers
// a replay's per-frame updates in order and resumes after Last-Event-ID, a
// client behind the buffer gets 410, live clients beyond the cap get 503 with
// Retry-After while queries still get answered, long-poll waits for the next
// update, and shutdown ends an open SSE response promptly.
#include <atomic>
#include <chrono>
#include <mutex>
#include <thread>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_split.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"
#include "tests/server/server_test_util.h"
#include "tests/testing/status_matchers.h"

// Last: glibc's <resolv.h>, which httplib.h includes, defines _res, a
// parameter name in Eigen's headers.
#include <httplib.h>

namespace moana::testing {
namespace {

using ::testing::HasSubstr;
using json = nlohmann::json;

struct SseEvent {
  int64_t id = -1;
  std::string event = "message";
  std::string data;
};

// Reads an SSE response on its own thread, parsing events until `stop`
// says enough (or the response ends).
class SseReader {
 public:
  SseReader(int port, std::string path, httplib::Headers headers,
            std::function<bool(const SseEvent&)> stop)
      : stop_(std::move(stop)) {
    thread_ = std::thread([this, port, path = std::move(path), headers = std::move(headers)] {
      httplib::Client c("127.0.0.1", port);
      c.set_read_timeout(30, 0);
      httplib::Result r = c.Get(path, headers, [this](const char* data, size_t n) {
        buffer_.append(data, n);
        size_t end;
        while ((end = buffer_.find("\n\n")) != std::string::npos) {
          const std::string block = buffer_.substr(0, end);
          buffer_.erase(0, end + 2);
          SseEvent e;
          bool has_data = false;
          for (absl::string_view line : absl::StrSplit(block, '\n')) {
            if (absl::StartsWith(line, "id: ")) (void)absl::SimpleAtoi(line.substr(4), &e.id);
            if (absl::StartsWith(line, "event: ")) e.event = std::string(line.substr(7));
            if (absl::StartsWith(line, "data: ")) {
              e.data = std::string(line.substr(6));
              has_data = true;
            }
          }
          if (!has_data) continue;  // comments, retry:
          bool enough;
          {
            std::lock_guard<std::mutex> lock(mu_);
            events_.push_back(e);
            enough = stop_(e);
          }
          if (enough) return false;
        }
        return true;
      });
      std::lock_guard<std::mutex> lock(mu_);
      finished_ = true;
      if (r) status_ = r->status;
    });
  }
  ~SseReader() { Join(); }
  void Join() {
    if (thread_.joinable()) thread_.join();
  }
  std::vector<SseEvent> events() {
    std::lock_guard<std::mutex> lock(mu_);
    return events_;
  }
  bool finished() {
    std::lock_guard<std::mutex> lock(mu_);
    return finished_;
  }
  // Waits until `n` events have arrived (false on timeout).
  bool WaitForEvents(size_t n, std::chrono::milliseconds timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < deadline) {
      if (events().size() >= n) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    return false;
  }

 private:
  std::function<bool(const SseEvent&)> stop_;
  std::string buffer_;
  std::mutex mu_;
  std::vector<SseEvent> events_;
  bool finished_ = false;
  int status_ = -1;
  std::thread thread_;
};

server::ServerOptions LiveOptions() {
  server::ServerOptions options = TestOptions();
  options.http_listen_address = "127.0.0.1:0";
  return options;
}

http::FrameUpdate Frame(const std::string& stream, int64_t frame) {
  http::FrameUpdate u;
  u.stream_id = stream;
  u.frame_index = frame;
  u.timestamp_us = frame * 100000;
  u.points.push_back({1, frame, frame * 100000, 0.1 * frame, 2.0, 0.9, false});
  return u;
}

TEST(HttpLiveTest, SseDeliversAReplayInOrderAndResumesAfterLastEventId) {
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer(LiveOptions()));
  ASSERT_OK_AND_ASSIGN(core::Sequence seq, LoadCiSequence());
  const int port = t.server->http_port();
  auto is_close = [](const SseEvent& e) { return absl::StrContains(e.data, "\"kind\":\"close\""); };
  SseReader live(port, "/api/v1/events?after=0", {}, is_close);
  ASSERT_OK_AND_ASSIGN(auto c, t.Client());
  client::ReplayOptions replay;
  replay.stream_id = "live-ci";
  replay.send_images = false;
  ASSERT_OK_AND_ASSIGN(client::ReplayResult r, client::ReplaySequence(*c, seq, replay));
  live.Join();
  const std::vector<SseEvent> events = live.events();
  // open, one per frame, close; numbered 1, 2, 3, ... without a gap.
  ASSERT_EQ(events.size(), static_cast<size_t>(seq.info.seq_length) + 2);
  int64_t frame = 0;
  for (size_t i = 0; i < events.size(); ++i) {
    EXPECT_EQ(events[i].id, static_cast<int64_t>(i) + 1);
    const json u = json::parse(events[i].data);
    EXPECT_EQ(u["seq"], events[i].id);
    EXPECT_EQ(u["stream"], "live-ci");
    if (u["kind"] == "frame") {
      EXPECT_GT(u["frame"].get<int64_t>(), frame) << "frames in order";
      frame = u["frame"];
    }
  }
  EXPECT_EQ(json::parse(events.front().data)["kind"], "open");
  // The points sent live are the replay's result, point for point.
  size_t points = 0;
  for (const SseEvent& e : events) points += json::parse(e.data)["points"].size();
  EXPECT_EQ(points, r.rows.size());

  // Reconnecting with Last-Event-ID (as EventSource does) resumes after it.
  SseReader resumed(port, "/api/v1/events", {{"Last-Event-ID", "10"}}, is_close);
  resumed.Join();
  const std::vector<SseEvent> rest = resumed.events();
  ASSERT_EQ(rest.size(), events.size() - 10);
  EXPECT_EQ(rest.front().id, 11);
  EXPECT_EQ(rest.back().id, events.back().id);
  // ?after= does the same for clients that cannot set the header.
  SseReader after(port, "/api/v1/events?after=20", {}, is_close);
  after.Join();
  ASSERT_FALSE(after.events().empty());
  EXPECT_EQ(after.events().front().id, 21);
}

TEST(HttpLiveTest, AClientBehindTheBufferGetsGone) {
  server::ServerOptions options = LiveOptions();
  options.live_buffer_updates = 8;
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer(options));
  for (int i = 1; i <= 20; ++i) t.server->update_hub()->Publish(Frame("s", i));
  httplib::Client c("127.0.0.1", t.server->http_port());
  httplib::Result sse = c.Get("/api/v1/events?after=3");
  ASSERT_TRUE(sse);
  EXPECT_EQ(sse->status, 410);
  EXPECT_THAT(sse->body, HasSubstr("after=3"));
  httplib::Result header = c.Get("/api/v1/events", {{"Last-Event-ID", "2"}});
  ASSERT_TRUE(header);
  EXPECT_EQ(header->status, 410);
  EXPECT_THAT(header->body, HasSubstr("Last-Event-ID"));
  httplib::Result poll = c.Get("/api/v1/updates?after=3&wait_s=0");
  ASSERT_TRUE(poll);
  EXPECT_EQ(poll->status, 410);
  // Just inside the buffer is fine: 13..20 are kept.
  httplib::Result inside = c.Get("/api/v1/updates?after=12&wait_s=0");
  ASSERT_TRUE(inside);
  EXPECT_EQ(inside->status, 200);
  const json j = json::parse(inside->body);
  ASSERT_EQ(j["updates"].size(), 8u);
  EXPECT_EQ(j["updates"][0]["seq"], 13);
  EXPECT_EQ(j["last_seq"], 20);
}

TEST(HttpLiveTest, LiveClientsBeyondTheCapGetRetryAfterWhileQueriesGoOn) {
  server::ServerOptions options = LiveOptions();
  options.http_threads = 4;
  options.http_max_live_clients = 2;
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer(options));
  const int port = t.server->http_port();
  std::atomic<bool> done{false};
  auto until_done = [&done](const SseEvent&) { return done.load(); };
  SseReader a(port, "/api/v1/events", {}, until_done);
  SseReader b(port, "/api/v1/events", {}, until_done);
  // Both are counted once their responses have started.
  for (int i = 0; i < 500; ++i) {
    httplib::Client c("127.0.0.1", port);
    httplib::Result h = c.Get("/api/v1/health");
    if (h && json::parse(h->body)["live"]["streaming_clients"] == 2) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  httplib::Client c("127.0.0.1", port);
  httplib::Result third = c.Get("/api/v1/events");
  ASSERT_TRUE(third);
  EXPECT_EQ(third->status, 503);
  EXPECT_EQ(third->get_header_value("Retry-After"), "5");
  httplib::Result poll = c.Get("/api/v1/updates?wait_s=1");
  ASSERT_TRUE(poll);
  EXPECT_EQ(poll->status, 503);
  const auto before = std::chrono::steady_clock::now();
  httplib::Result health = c.Get("/api/v1/health");
  ASSERT_TRUE(health);
  EXPECT_EQ(health->status, 200);
  EXPECT_LT(std::chrono::steady_clock::now() - before, std::chrono::seconds(1));
  // The readers end at their next event.
  done = true;
  t.server->update_hub()->Publish(Frame("s", 1));
  a.Join();
  b.Join();
}

TEST(HttpLiveTest, LongPollWaitsForTheNextUpdate) {
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer(LiveOptions()));
  http::UpdateHub* hub = t.server->update_hub();
  hub->Publish(Frame("s", 1));
  httplib::Client c("127.0.0.1", t.server->http_port());
  // Nothing new: an empty answer after wait_s.
  auto start = std::chrono::steady_clock::now();
  httplib::Result empty = c.Get("/api/v1/updates?after=1&wait_s=0.2");
  ASSERT_TRUE(empty);
  EXPECT_EQ(empty->status, 200);
  EXPECT_EQ(json::parse(empty->body)["count"], 0);
  EXPECT_GE(std::chrono::steady_clock::now() - start, std::chrono::milliseconds(190));
  // An update published while waiting ends the wait at once.
  std::thread publisher([hub] {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    hub->Publish(Frame("s", 2));
  });
  start = std::chrono::steady_clock::now();
  httplib::Result got = c.Get("/api/v1/updates?after=1&wait_s=10");
  publisher.join();
  ASSERT_TRUE(got);
  const json j = json::parse(got->body);
  ASSERT_EQ(j["count"], 1);
  EXPECT_EQ(j["updates"][0]["frame"], 2);
  EXPECT_EQ(j["updates"][0]["points"][0]["x"], 0.2);
  EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::seconds(5));
  EXPECT_THAT(j["next_url"].get<std::string>(), HasSubstr("after=2"));
}

TEST(HttpLiveTest, ShutdownEndsAnOpenSseResponsePromptly) {
  ASSERT_OK_AND_ASSIGN(TestServer t, StartServer(LiveOptions()));
  SseReader reader(t.server->http_port(), "/api/v1/events?after=0", {},
                   [](const SseEvent&) { return false; });
  t.server->update_hub()->Publish(Frame("s", 1));
  ASSERT_TRUE(reader.WaitForEvents(1, std::chrono::seconds(10)));
  const auto start = std::chrono::steady_clock::now();
  t.server->Shutdown();
  EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::seconds(5));
  reader.Join();
  const std::vector<SseEvent> events = reader.events();
  ASSERT_EQ(events.size(), 2u);
  EXPECT_EQ(events.back().event, "shutdown");
}

TEST(UpdateHubTest, WaitAfterReturnsConsecutiveUpdatesAndSaysWhenBehind) {
  http::UpdateHub hub(3);
  EXPECT_EQ(hub.Publish(Frame("s", 1)), 1);
  EXPECT_EQ(hub.Publish(Frame("s", 2)), 2);
  http::UpdateHub::Read r = hub.WaitAfter(0, absl::InfinitePast());
  ASSERT_EQ(r.updates.size(), 2u);
  EXPECT_EQ(r.updates[1].seq, 2);
  for (int i = 3; i <= 5; ++i) hub.Publish(Frame("s", i));
  EXPECT_TRUE(hub.WaitAfter(1, absl::InfinitePast()).behind) << "2 was dropped";
  r = hub.WaitAfter(2, absl::InfinitePast());
  EXPECT_FALSE(r.behind);
  ASSERT_EQ(r.updates.size(), 3u);
  EXPECT_EQ(r.updates[0].seq, 3);
  EXPECT_TRUE(hub.WaitAfter(5, absl::Now() + absl::Milliseconds(10)).updates.empty());
  hub.Close();
  EXPECT_TRUE(hub.WaitAfter(5, absl::InfiniteFuture()).closed) << "Close wakes waiters";
  EXPECT_EQ(hub.Publish(Frame("s", 6)), 0);
}

}  // namespace
}  // namespace moana::testing
