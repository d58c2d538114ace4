#include "server/metrics.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "server/status_util.h"

namespace moana::server {

Metrics::Metrics() : start_(Clock::now()) { second_of_.fill(-1); }

void Metrics::RecordFrame(double step_seconds, double decode_cpu_s, double track_cpu_s,
                          bool reduced) {
  frames_.fetch_add(1, std::memory_order_relaxed);
  const int64_t sec =
      std::chrono::duration_cast<std::chrono::seconds>(Clock::now() - start_).count();
  std::lock_guard<std::mutex> lock(mu_);
  size_t b = 0;
  while (b < kBuckets.size() && step_seconds > kBuckets[b]) ++b;
  ++bucket_counts_[b];
  latency_sum_s_ += step_seconds;
  decode_cpu_s_ += decode_cpu_s;
  track_cpu_s_ += track_cpu_s;
  frames_reduced_ += reduced ? 1 : 0;
  const int slot = static_cast<int>(sec % kWindow);
  if (second_of_[slot] != sec) {
    second_of_[slot] = sec;
    per_second_[slot] = 0;
  }
  ++per_second_[slot];
}

void Metrics::RecordError(absl::StatusCode code) {
  std::lock_guard<std::mutex> lock(mu_);
  ++errors_[code];
}

int64_t Metrics::errors_total(absl::StatusCode code) const {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = errors_.find(code);
  return it == errors_.end() ? 0 : it->second;
}

double Metrics::FramesPerSecond() const {
  const int64_t now =
      std::chrono::duration_cast<std::chrono::seconds>(Clock::now() - start_).count();
  std::lock_guard<std::mutex> lock(mu_);
  // Whole seconds [now - kWindow + 1, now - 1]: the current second is partial.
  int64_t frames = 0;
  int seconds = 0;
  for (int64_t s = now - kWindow + 1; s < now; ++s) {
    if (s < 0) continue;
    ++seconds;
    const int slot = static_cast<int>(s % kWindow);
    if (second_of_[slot] == s) frames += per_second_[slot];
  }
  return seconds > 0 ? static_cast<double>(frames) / seconds : 0.0;
}

std::string Metrics::RenderPrometheus(int streams_open, int streams_attached) const {
  std::string out;
  absl::StrAppend(&out, "# HELP moana_streams_open Stream sessions alive.\n",
                  "# TYPE moana_streams_open gauge\nmoana_streams_open ", streams_open, "\n");
  absl::StrAppend(&out, "# HELP moana_streams_attached Sessions with a Track call attached.\n",
                  "# TYPE moana_streams_attached gauge\nmoana_streams_attached ",
                  streams_attached, "\n");
  absl::StrAppend(&out, "# HELP moana_streams_opened_total Sessions created.\n",
                  "# TYPE moana_streams_opened_total counter\nmoana_streams_opened_total ",
                  streams_opened_.load(), "\n");
  absl::StrAppend(&out, "# HELP moana_frames_total Frames tracked.\n",
                  "# TYPE moana_frames_total counter\nmoana_frames_total ", frames_.load(), "\n");
  absl::StrAppend(&out, "# HELP moana_frames_per_second Frames tracked per second, last 10 s.\n",
                  "# TYPE moana_frames_per_second gauge\n",
                  absl::StrFormat("moana_frames_per_second %.3f\n", FramesPerSecond()));
  std::lock_guard<std::mutex> lock(mu_);
  absl::StrAppend(&out,
                  "# HELP moana_step_latency_seconds Server time per frame (decode + track).\n",
                  "# TYPE moana_step_latency_seconds histogram\n");
  int64_t cumulative = 0;
  for (size_t b = 0; b < kBuckets.size(); ++b) {
    cumulative += bucket_counts_[b];
    absl::StrAppend(&out, absl::StrFormat("moana_step_latency_seconds_bucket{le=\"%g\"} %d\n",
                                          kBuckets[b], cumulative));
  }
  cumulative += bucket_counts_[kBuckets.size()];
  absl::StrAppend(&out, "moana_step_latency_seconds_bucket{le=\"+Inf\"} ", cumulative, "\n",
                  absl::StrFormat("moana_step_latency_seconds_sum %.6f\n", latency_sum_s_),
                  "moana_step_latency_seconds_count ", cumulative, "\n");
  absl::StrAppend(
      &out, "# HELP moana_decode_cpu_seconds_total Worker CPU time decoding frames (or crops).\n",
      "# TYPE moana_decode_cpu_seconds_total counter\n",
      absl::StrFormat("moana_decode_cpu_seconds_total %.6f\n", decode_cpu_s_),
      "# HELP moana_track_cpu_seconds_total Worker CPU time in the tracker's steps.\n",
      "# TYPE moana_track_cpu_seconds_total counter\n",
      absl::StrFormat("moana_track_cpu_seconds_total %.6f\n", track_cpu_s_),
      "# HELP moana_frames_reduced_total Frames decoded at reduced scale (--reduced-decode).\n",
      "# TYPE moana_frames_reduced_total counter\nmoana_frames_reduced_total ", frames_reduced_,
      "\n");
  absl::StrAppend(&out, "# HELP moana_errors_total Rejected frames and failed RPCs by code.\n",
                  "# TYPE moana_errors_total counter\n");
  for (const auto& [code, n] : errors_) {
    absl::StrAppend(&out, "moana_errors_total{code=\"", CodeName(code), "\"} ", n, "\n");
  }
  return out;
}

// ------------------------------------------------------------------- HTTP

absl::StatusOr<std::unique_ptr<MetricsHttpServer>> MetricsHttpServer::Start(
    const std::string& address, int port, std::function<std::string()> render) {
  const std::string where = absl::StrCat("metrics address ", address, ":", port);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  if (inet_pton(AF_INET, address.c_str(), &addr.sin_addr) != 1) {
    return absl::InvalidArgumentError(absl::StrCat(where, ": not an IPv4 address"));
  }
  const int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return absl::InternalError(absl::StrCat(where, ": socket: ", strerror(errno)));
  const int one = 1;
  setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
  if (bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 || listen(fd, 16) != 0) {
    const std::string err = strerror(errno);
    close(fd);
    return absl::UnavailableError(absl::StrCat(where, ": cannot listen: ", err));
  }
  socklen_t len = sizeof(addr);
  getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  return std::unique_ptr<MetricsHttpServer>(
      new MetricsHttpServer(fd, ntohs(addr.sin_port), std::move(render)));
}

MetricsHttpServer::MetricsHttpServer(int fd, int port, std::function<std::string()> render)
    : fd_(fd), port_(port), render_(std::move(render)) {
  thread_ = std::thread([this] { Run(); });
}

MetricsHttpServer::~MetricsHttpServer() { Stop(); }

void MetricsHttpServer::Stop() {
  if (stop_.exchange(true)) return;
  thread_.join();
  close(fd_);
}

void MetricsHttpServer::Run() {
  while (!stop_.load()) {
    pollfd p{fd_, POLLIN, 0};
    if (poll(&p, 1, 100) <= 0) continue;
    const int client = accept4(fd_, nullptr, nullptr, SOCK_CLOEXEC);
    if (client < 0) continue;
    Serve(client);
    close(client);
  }
}

void MetricsHttpServer::Serve(int client_fd) {
  // Read the request head (up to 8 KiB or 2 s).
  std::string request;
  char buf[2048];
  while (request.find("\r\n\r\n") == std::string::npos &&
         request.find("\n\n") == std::string::npos && request.size() < 8192) {
    pollfd p{client_fd, POLLIN, 0};
    if (poll(&p, 1, 2000) <= 0) break;
    const ssize_t n = read(client_fd, buf, sizeof(buf));
    if (n <= 0) break;
    request.append(buf, static_cast<size_t>(n));
  }
  std::string status = "404 Not Found";
  std::string body = "not found: try GET /metrics\n";
  const bool get_metrics = request.rfind("GET /metrics ", 0) == 0 ||
                           request.rfind("GET /metrics\r", 0) == 0 ||
                           request.rfind("GET /metrics?", 0) == 0;
  if (get_metrics) {
    status = "200 OK";
    body = render_();
  }
  const std::string response =
      absl::StrCat("HTTP/1.0 ", status, "\r\nContent-Type: text/plain; version=0.0.4\r\n",
                   "Content-Length: ", body.size(), "\r\nConnection: close\r\n\r\n", body);
  size_t sent = 0;
  while (sent < response.size()) {
    const ssize_t n = send(client_fd, response.data() + sent, response.size() - sent, MSG_NOSIGNAL);
    if (n <= 0) break;
    sent += static_cast<size_t>(n);
  }
}

}  // namespace moana::server
