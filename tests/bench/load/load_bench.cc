// Load benchmark of the tracking service: N concurrent replays of one
// generated sequence against an in-process server on 127.0.0.1:0; prints
// frames per second (total and per stream), reply latency p50/p99 and the
// process's memory (VmRSS; client and server share the process).
//
//   load_bench [--streams 1,4,16,64] [--frames 100] [--width 768 --height 576]
//              [--fps 25] [--fast] [--sync] [--no-images] [--workers N] [--dir DIR]
// --fast sends as fast as the server answers (throughput); the default paces
// every stream at --fps (the service's real-time load), the streams' start
// times spread over one frame period (--sync: all at once).
#include <sys/utsname.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "client/tracker_client.h"
#include "core/common/args.h"
#include "core/synth/synth.h"
#include "server/moana_server.h"

namespace {

using namespace moana;  // NOLINT: a small main

long VmRssKb() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("VmRSS:", 0) == 0) return std::stol(line.substr(6));
  }
  return -1;
}

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(q * v.size()))];
}

int Main(int argc, char** argv) {
  common::Args args;
  absl::Status st = args.Parse(argc - 1, argv + 1, {"fast", "no-images", "sync"});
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
  absl::StatusOr<std::unique_ptr<server::MoanaServer>> srv =
      server::MoanaServer::Start(options, std::make_shared<server::NullResultSink>());
  if (!srv.ok()) {
    std::fprintf(stderr, "load_bench: %s\n", std::string(srv.status().message()).c_str());
    return 1;
  }
  client::ClientOptions conn;
  conn.address = absl::StrCat("127.0.0.1:", (*srv)->port());
  absl::StatusOr<std::unique_ptr<client::TrackerClient>> c = client::TrackerClient::Connect(conn);
  if (!c.ok()) return 1;

  utsname u{};
  uname(&u);
  std::printf("load_bench: %s %dx%d, %d frames at %g fps, %s, %s; server workers %d; %u cores "
              "(%s %s)\n",
              dir.c_str(), seq->info.im_width, seq->info.im_height, seq->info.seq_length,
              seq->info.frame_rate, no_images ? "motion-only" : "appearance (JPEG sent)",
              fast ? "as fast as possible"
                   : (sync ? "paced at the frame rate, synchronised starts"
                           : "paced at the frame rate, staggered starts"),
              options.ResolvedWorkerThreads(), std::thread::hardware_concurrency(), u.sysname,
              u.machine);
  std::printf("%8s %12s %14s %10s %10s %10s %8s %10s\n", "streams", "total_fps", "fps/stream",
              "p50_ms", "p99_ms", "max_ms", "errors", "VmRSS_MB");
  int run = 0;
  for (int n : ns) {
    std::vector<absl::StatusOr<client::ReplayResult>> results(n, absl::UnknownError("not run"));
    std::vector<std::thread> threads;
    long peak_rss = 0;
    std::atomic<bool> done{false};
    std::thread sampler([&] {
      while (!done.load()) {
        peak_rss = std::max(peak_rss, VmRssKb());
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
        replay.stream_id = absl::StrCat("load-", run, "-", i);
        replay.realtime = !fast;
        replay.send_images = !no_images;
        results[i] = client::ReplaySequence(**c, *seq, replay);
      });
    }
    for (std::thread& t : threads) t.join();
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    done = true;
    sampler.join();
    std::vector<double> lat;
    int64_t frames = 0, errors = 0;
    double min_stream_fps = 1e300;
    for (const auto& r : results) {
      if (!r.ok()) {
        std::fprintf(stderr, "load_bench: replay failed: %s\n",
                     std::string(r.status().message()).c_str());
        ++errors;
        continue;
      }
      frames += r->frames_sent;
      errors += r->frames_rejected;
      lat.insert(lat.end(), r->reply_latency_s.begin(), r->reply_latency_s.end());
      min_stream_fps = std::min(min_stream_fps, r->frames_sent / std::max(r->seconds, 1e-9));
    }
    std::printf("%8d %12.1f %8.1f (min %5.1f) %6.1f %10.1f %10.1f %8lld %10.1f\n", n,
                frames / seconds, frames / seconds / n, min_stream_fps,
                Percentile(lat, 0.5) * 1e3, Percentile(lat, 0.99) * 1e3,
                Percentile(lat, 1.0) * 1e3, static_cast<long long>(errors), peak_rss / 1024.0);
    std::fflush(stdout);
    ++run;
  }
  (*srv)->Shutdown();
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return Main(argc, argv); }
