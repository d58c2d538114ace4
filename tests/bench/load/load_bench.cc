// Load benchmark of the tracking service: N concurrent replays of one
// generated sequence against an in-process server on 127.0.0.1:0, or against
// a moana-server in another process (--server ADDR --server-pid PID); prints
// frames per second (total and per stream), reply latency p50/p99, bytes
// sent per frame, the server's CPU time per frame split into decode, track,
// the rest of the tracking workers' time (validation, conversion), the
// store's writer thread and the rest (gRPC, RPC handling), and the server's
// memory (VmRSS, and its growth over the idle server per stream). In process
// the client's CPU time and memory count as the server's.
//
//   load_bench [--streams 1,4,16,64] [--frames 100] [--width 768 --height 576]
//              [--fps 25] [--fast] [--sync] [--no-images | --crops] [--workers N]
//              [--dir DIR] [--server HOST:PORT --server-pid PID]
// --fast sends as fast as the server answers (throughput); the default paces
// every stream at --fps (the service's real-time load), the streams' start
// times spread over one frame period (--sync: all at once). --crops sends
// each detection's 64x64 template patch instead of the frame (crops mode).
#include <sys/utsname.h>
#include <unistd.h>

#include <dirent.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "client/tracker_client.h"
#include "core/appearance/crops.h"
#include "core/common/args.h"
#include "core/synth/synth.h"
#include "opencv2/imgcodecs.hpp"
#include "server/moana_server.h"

namespace {

using namespace moana;  // NOLINT: a small main

long VmRssKb(const std::string& pid) {
  std::ifstream in("/proc/" + pid + "/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("VmRSS:", 0) == 0) return std::stol(line.substr(6));
  }
  return -1;
}

// CPU seconds (user + system) of a process, and of its live threads by
// name: "moana-worker" (tracking), "moana-writer" (the store), the rest.
struct CpuSample {
  double total = 0, worker = 0, writer = 0;
};

double StatCpuSeconds(const std::string& stat_path) {
  std::ifstream in(stat_path);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const size_t close = text.rfind(')');
  if (close == std::string::npos) return 0;
  std::vector<std::string> f = absl::StrSplit(text.substr(close + 2), ' ');
  // Fields after the name: state is [0]; utime [11], stime [12].
  if (f.size() < 13) return 0;
  return (std::stod(f[11]) + std::stod(f[12])) / static_cast<double>(sysconf(_SC_CLK_TCK));
}

CpuSample SampleCpu(const std::string& pid) {
  CpuSample c;
  c.total = StatCpuSeconds("/proc/" + pid + "/stat");
  const std::string task_dir = "/proc/" + pid + "/task";
  DIR* d = opendir(task_dir.c_str());
  if (d == nullptr) return c;
  while (dirent* e = readdir(d)) {
    if (e->d_name[0] == '.') continue;
    const std::string t = task_dir + "/" + e->d_name;
    std::ifstream comm(t + "/comm");
    std::string name;
    std::getline(comm, name);
    if (name == "moana-worker") c.worker += StatCpuSeconds(t + "/stat");
    if (name == "moana-writer") c.writer += StatCpuSeconds(t + "/stat");
  }
  closedir(d);
  return c;
}

// A counter's value in a Prometheus page (0 when absent).
double Counter(const std::string& page, const std::string& name) {
  for (absl::string_view line : absl::StrSplit(page, '\n')) {
    if (absl::StartsWith(line, name + " ")) {
      double v = 0;
      if (absl::SimpleAtod(line.substr(name.size() + 1), &v)) return v;
    }
  }
  return 0;
}

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(q * v.size()))];
}

int Main(int argc, char** argv) {
  common::Args args;
  absl::Status st = args.Parse(argc - 1, argv + 1, {"fast", "no-images", "sync", "crops"});
  if (!st.ok()) {
    std::fprintf(stderr, "load_bench: %s\n", std::string(st.message()).c_str());
    return 2;
  }
  std::vector<int> ns;
  for (absl::string_view s : absl::StrSplit(args.GetString("streams", "1,4,16,64"), ',')) {
    int n = 0;
    if (absl::SimpleAtoi(s, &n) && n > 0) ns.push_back(n);
  }
  const bool fast = args.GetBool("fast");
  const bool no_images = args.GetBool("no-images");
  const bool sync = args.GetBool("sync");
  const bool crops = args.GetBool("crops");
  const std::string external = args.GetString("server", "");
  const std::string server_pid = args.GetString("server-pid", external.empty() ? "self" : "");
  if (!external.empty() && server_pid.empty()) {
    std::fprintf(stderr, "load_bench: --server needs --server-pid (CPU and memory are read "
                         "from /proc/PID)\n");
    return 2;
  }
  absl::StatusOr<core::SynthOptions> synth = core::SynthPreset("pets");
  if (!synth.ok()) return 1;
  synth->name = "LOAD";
  synth->frames = static_cast<int>(args.GetInt("frames", 100).value_or(100));
  synth->width = static_cast<int>(args.GetInt("width", 768).value_or(768));
  synth->height = static_cast<int>(args.GetInt("height", 576).value_or(576));
  synth->fps = args.GetDouble("fps", 25).value_or(25);
  synth->overwrite = true;
  const int workers = static_cast<int>(args.GetInt("workers", 0).value_or(0));
  const std::string dir = args.GetString(
      "dir", absl::StrCat("/tmp/moana-load-", synth->width, "x", synth->height, "-",
                          synth->frames));
  if (!args.CheckAllUsed().ok()) {
    std::fprintf(stderr, "load_bench: %s\n", std::string(args.CheckAllUsed().message()).c_str());
    return 2;
  }
  std::ifstream probe(dir + "/seqinfo.ini");
  if (!probe) {
    st = core::GenerateSequence(*synth, dir);
    if (!st.ok()) {
      std::fprintf(stderr, "load_bench: %s\n", std::string(st.message()).c_str());
      return 1;
    }
  }
  absl::StatusOr<core::Sequence> seq = core::LoadSequence(dir);
  if (!seq.ok()) return 1;

  server::ServerOptions options;
  options.listen_address = "127.0.0.1:0";
  options.worker_threads = workers;
  options.max_streams = 1024;
  std::unique_ptr<server::MoanaServer> srv;
  client::ClientOptions conn;
  if (external.empty()) {
    absl::StatusOr<std::unique_ptr<server::MoanaServer>> started =
        server::MoanaServer::Start(options, std::make_shared<server::NullResultSink>());
    if (!started.ok()) {
      std::fprintf(stderr, "load_bench: %s\n", std::string(started.status().message()).c_str());
      return 1;
    }
    srv = *std::move(started);
    conn.address = absl::StrCat("127.0.0.1:", srv->port());
  } else {
    conn.address = external;
  }
  absl::StatusOr<std::unique_ptr<client::TrackerClient>> c = client::TrackerClient::Connect(conn);
  if (!c.ok()) return 1;

  utsname u{};
  uname(&u);
  std::printf("load_bench: %s %dx%d, %d frames at %g fps, %s, %s; server %s; %u cores "
              "(%s %s)\n",
              dir.c_str(), seq->info.im_width, seq->info.im_height, seq->info.seq_length,
              seq->info.frame_rate,
              no_images ? "motion-only" : (crops ? "appearance (crops sent)" : "appearance (JPEG sent)"),
              fast ? "as fast as possible"
                   : (sync ? "paced at the frame rate, synchronised starts"
                           : "paced at the frame rate, staggered starts"),
              external.empty()
                  ? absl::StrCat("in process, workers ", options.ResolvedWorkerThreads()).c_str()
                  : absl::StrCat(external, " pid ", server_pid).c_str(),
              std::thread::hardware_concurrency(), u.sysname, u.machine);
  const long idle_rss_kb = VmRssKb(server_pid);
  // Crops mode: each frame's crops made once (core::MakeCrops, as the
  // replay would), so that the load generator does not decode every frame
  // once per stream on the cores the server uses.
  std::vector<std::vector<std::string>> crop_cache;
  if (crops) {
    const core::FeatureExtractor extractor(core::TrackerOptions::Tuned().appearance);
    const std::map<int, std::vector<core::MotRow>> by_frame = core::GroupByFrame(seq->detections);
    for (int f = 1; f <= seq->info.seq_length; ++f) {
      std::vector<core::Detection> dets;
      auto it = by_frame.find(f);
      if (it != by_frame.end()) {
        for (const core::MotRow& r : it->second) dets.push_back({r.box, r.conf, r.class_id});
      }
      const cv::Mat image = cv::imread(core::FramePath(*seq, f), cv::IMREAD_COLOR);
      absl::StatusOr<std::vector<cv::Mat>> made = core::MakeCrops(extractor, image, dets);
      if (!made.ok()) {
        std::fprintf(stderr, "load_bench: %s\n", std::string(made.status().message()).c_str());
        return 1;
      }
      std::vector<std::string> bytes;
      for (const cv::Mat& m : *made) bytes.push_back(core::CropBytes(m));
      crop_cache.push_back(std::move(bytes));
    }
  }
  std::printf("%8s %12s %14s %8s %8s %8s %6s %9s | %s %s %s %s %s %s | %8s %9s\n", "streams",
              "total_fps", "fps/stream", "p50_ms", "p99_ms", "max_ms", "errors", "B/frame",
              "cpu_ms/frame", "decode", "track", "worker_rest", "store", "rpc_rest", "VmRSS_MB",
              "MB/stream");
  int run = 0;
  for (int n : ns) {
    std::vector<absl::StatusOr<client::ReplayResult>> results(n, absl::UnknownError("not run"));
    std::vector<std::thread> threads;
    long peak_rss = 0;
    const CpuSample cpu0 = SampleCpu(server_pid);
    absl::StatusOr<std::string> metrics0 = (*c)->GetMetrics();
    std::atomic<bool> done{false};
    std::thread sampler([&] {
      while (!done.load()) {
        peak_rss = std::max(peak_rss, VmRssKb(server_pid));
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
      }
    });
    const auto t0 = std::chrono::steady_clock::now();
    for (int i = 0; i < n; ++i) {
      threads.emplace_back([&, i, n] {
        // Cameras are not synchronised: paced streams start spread over one
        // frame period (--sync starts them together: bursts of n frames).
        if (!fast && !sync) {
          std::this_thread::sleep_for(std::chrono::duration<double>(i / (n * seq->info.frame_rate)));
        }
        client::ReplayOptions replay;
        replay.stream_id = absl::StrCat("load-", getpid(), "-", run, "-", i);
        replay.realtime = !fast;
        replay.send_images = !no_images;
        replay.send_crops = crops;
        replay.precomputed_crops = crops ? &crop_cache : nullptr;
        results[i] = client::ReplaySequence(**c, *seq, replay);
      });
    }
    for (std::thread& t : threads) t.join();
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    done = true;
    sampler.join();
    const CpuSample cpu1 = SampleCpu(server_pid);
    absl::StatusOr<std::string> metrics1 = (*c)->GetMetrics();
    auto counter_delta = [&](const std::string& name) {
      return metrics0.ok() && metrics1.ok() ? Counter(*metrics1, name) - Counter(*metrics0, name)
                                            : 0.0;
    };
    const double decode_s = counter_delta("moana_decode_cpu_seconds_total");
    const double track_s = counter_delta("moana_track_cpu_seconds_total");
    const double total_s = cpu1.total - cpu0.total;
    const double worker_s = cpu1.worker - cpu0.worker;
    const double writer_s = cpu1.writer - cpu0.writer;
    std::vector<double> lat;
    int64_t frames = 0, errors = 0, bytes = 0;
    double min_stream_fps = 1e300;
    for (const auto& r : results) {
      if (!r.ok()) {
        std::fprintf(stderr, "load_bench: replay failed: %s\n",
                     std::string(r.status().message()).c_str());
        ++errors;
        continue;
      }
      frames += r->frames_sent;
      bytes += r->frame_bytes_sent;
      errors += r->frames_rejected;
      lat.insert(lat.end(), r->reply_latency_s.begin(), r->reply_latency_s.end());
      min_stream_fps = std::min(min_stream_fps, r->frames_sent / std::max(r->seconds, 1e-9));
    }
    const double per_frame_ms = 1e3 / std::max<int64_t>(frames, 1);
    std::printf("%8d %12.1f %6.1f (min %5.1f) %8.1f %8.1f %8.1f %6lld %9.0f | %12.3f %6.3f %5.3f "
                "%11.3f %5.3f %8.3f | %8.1f %9.2f\n",
                n, frames / seconds, frames / seconds / n, min_stream_fps,
                Percentile(lat, 0.5) * 1e3, Percentile(lat, 0.99) * 1e3,
                Percentile(lat, 1.0) * 1e3, static_cast<long long>(errors),
                static_cast<double>(bytes) / std::max<int64_t>(frames, 1), total_s * per_frame_ms,
                decode_s * per_frame_ms, track_s * per_frame_ms,
                (worker_s - decode_s - track_s) * per_frame_ms, writer_s * per_frame_ms,
                (total_s - worker_s - writer_s) * per_frame_ms, peak_rss / 1024.0,
                (peak_rss - idle_rss_kb) / 1024.0 / n);
    std::fflush(stdout);
    ++run;
  }
  if (srv) srv->Shutdown();
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return Main(argc, argv); }
