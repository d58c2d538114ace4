// Server metrics and their Prometheus text exposition, plus a tiny HTTP/1.0
// responder for GET /metrics (no HTTP library is packaged that we want to
// depend on; this serves one fixed page).
//
// Exported (all prefixed moana_):
//   streams_open, streams_attached (gauges), streams_opened_total,
//   frames_total, frames_per_second (gauge, over the last 10 s),
//   step_latency_seconds (histogram: validation + decode + Step per frame),
//   decode_cpu_seconds_total, track_cpu_seconds_total (the worker thread's
//   CPU time in decoding, or wrapping crops, and in the tracker's Step),
//   frames_reduced_total (frames decoded at reduced scale, --reduced-decode),
//   errors_total{code="..."} (rejected frames and failed RPCs, by status code).
//
//   Metrics metrics;
//   metrics.RecordFrame(0.004);
//   std::string page = metrics.RenderPrometheus(open, attached);
#ifndef MOANA_SERVER_METRICS_H_
#define MOANA_SERVER_METRICS_H_

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <thread>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace moana::server {

class Metrics {
 public:
  Metrics();
  // A frame was tracked; `step_seconds` is the server time spent on it.
  // `decode_cpu_s` and `track_cpu_s`: the thread CPU time of its decoding
  // and of its tracker step; `reduced`: decoded at reduced scale.
  void RecordFrame(double step_seconds, double decode_cpu_s = 0, double track_cpu_s = 0,
                   bool reduced = false);
  void RecordError(absl::StatusCode code);
  void RecordStreamOpened() { streams_opened_.fetch_add(1, std::memory_order_relaxed); }

  int64_t frames_total() const { return frames_.load(std::memory_order_relaxed); }
  int64_t errors_total(absl::StatusCode code) const;
  double FramesPerSecond() const;

  // The whole page; the gauges of the session registry are passed in.
  std::string RenderPrometheus(int streams_open, int streams_attached) const;

  // Histogram bucket upper bounds (seconds).
  static constexpr std::array<double, 12> kBuckets = {0.001, 0.002, 0.005, 0.01, 0.02, 0.03,
                                                       0.05,  0.1,   0.2,   0.5,  1.0,  2.0};

 private:
  using Clock = std::chrono::steady_clock;
  std::atomic<int64_t> frames_{0};
  std::atomic<int64_t> streams_opened_{0};
  mutable std::mutex mu_;
  std::array<int64_t, kBuckets.size() + 1> bucket_counts_{};
  double latency_sum_s_ = 0;
  double decode_cpu_s_ = 0;
  double track_cpu_s_ = 0;
  int64_t frames_reduced_ = 0;
  std::map<absl::StatusCode, int64_t> errors_;
  // Frames per whole second, a ring over the last kWindow seconds.
  static constexpr int kWindow = 10;
  std::array<int64_t, kWindow> per_second_{};
  std::array<int64_t, kWindow> second_of_{};
  Clock::time_point start_;
};

// Serves `render()` at GET /metrics over HTTP/1.0 on one thread; anything
// else gets 404. One request per connection.
class MetricsHttpServer {
 public:
  // Binds address:port (port 0 picks a free one). INTERNAL / UNAVAILABLE
  // naming the address when the socket cannot be bound.
  static absl::StatusOr<std::unique_ptr<MetricsHttpServer>> Start(
      const std::string& address, int port, std::function<std::string()> render);
  ~MetricsHttpServer();  // Stop()
  void Stop();
  int port() const { return port_; }

 private:
  MetricsHttpServer(int fd, int port, std::function<std::string()> render);
  void Run();
  void Serve(int client_fd);

  int fd_;
  int port_;
  std::function<std::string()> render_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace moana::server

#endif  // MOANA_SERVER_METRICS_H_
