// Soak benchmark of the tracking service (issue 13): a real `moana-server`
// child process with a SQLite database (--db) holds N streams of generated
// detections, each sent as fast as the server answers (faster than real
// time), until every stream has covered --stream-hours of stream time (its
// frames' timestamps) or --max-wall-s has passed. While they run it samples
// the server's memory (VmRSS, VmHWM from /proc/PID/status), its open file
// descriptors (/proc/PID/fd), its threads, the database's size on disk
// (the file and its -wal) and the store's write queue (GetServerStatus),
// and prints one table row per sample; at the end the database's growth per
// stream-hour.
//
//   soak_bench [--streams 32] [--stream-hours 2] [--max-wall-s 1800]
//              [--samples 24] [--preset pets] [--loop-frames 2000]
//              [--crops] [--workers 2] [--snapshot-every 50]
//              [--dir /tmp/moana-soak] [--server-binary PATH]
//
// Each stream's detections are core::SimulateSequence of the preset (seed
// 1000 + stream), --loop-frames long, repeated with timestamps going on
// (frame f at (f - 1) / fps), and the preset's camera as its calibration.
// Motion-only by default: no galleries are kept (there is no appearance
// model). --crops sends every detection a 64x64 patch of its own (one fixed
// colour pattern per simulated person, grey noise for false positives), so
// that the tracker keeps appearance models and the server stores galleries.
#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <dirent.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "client/tracker_client.h"
#include "core/common/args.h"
#include "core/synth/synth.h"

namespace {

using namespace moana;  // NOLINT: a small main
using Clock = std::chrono::steady_clock;

std::string ReadText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// A "Key:   N kB" line of /proc/PID/status, in kB; -1 when absent.
long StatusKb(pid_t pid, const std::string& key) {
  std::ifstream in(absl::StrCat("/proc/", pid, "/status"));
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind(key + ":", 0) == 0) return std::stol(line.substr(key.size() + 1));
  }
  return -1;
}

int CountEntries(const std::string& dir) {
  DIR* d = opendir(dir.c_str());
  if (d == nullptr) return -1;
  int n = 0;
  while (dirent* e = readdir(d)) n += e->d_name[0] != '.';
  closedir(d);
  return n;
}

int64_t FileBytes(const std::string& path) {
  struct stat st {};
  return stat(path.c_str(), &st) == 0 ? static_cast<int64_t>(st.st_size) : 0;
}

// The server child: `binary --listen 127.0.0.1:0 --http-listen off args`,
// output to `log`; its port from the startup line, -1 on failure.
pid_t StartServer(const std::string& binary, const std::vector<std::string>& args,
                  const std::string& log, int* port) {
  std::vector<std::string> argv_s = {binary, "--listen", "127.0.0.1:0", "--http-listen", "off"};
  argv_s.insert(argv_s.end(), args.begin(), args.end());
  // Not an earlier run's startup line: the child's truncation may come after
  // the first read below.
  std::filesystem::remove(log);
  const pid_t pid = fork();
  if (pid < 0) return -1;
  if (pid == 0) {
    const int fd = open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd >= 0) {
      dup2(fd, STDOUT_FILENO);
      dup2(fd, STDERR_FILENO);
    }
    std::vector<char*> argv;
    for (const std::string& a : argv_s) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(binary.c_str(), argv.data());
    _exit(127);
  }
  const std::string marker = "listening on port ";
  const auto deadline = Clock::now() + std::chrono::seconds(60);
  while (Clock::now() < deadline) {
    const std::string text = ReadText(log);
    const size_t at = text.find(marker);
    if (at != std::string::npos && std::sscanf(text.c_str() + at + marker.size(), "%d", port) == 1) {
      return pid;
    }
    int wstatus = 0;
    if (waitpid(pid, &wstatus, WNOHANG) == pid) return -1;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  kill(pid, SIGKILL);
  waitpid(pid, nullptr, 0);
  return -1;
}

// One stream's generated input: per loop frame, its detections (with crops
// in --crops mode); sent as frame f = loop * length + i.
struct StreamInput {
  std::vector<v1::Frame> frames;  // frame_index / timestamp_us set when sent
};

// A 64x64x3 patch for person `id` of stream `stream`: a two-colour pattern
// (shirt over trousers) fixed per person; noise for false positives.
std::string Patch(int stream, int id, int w, int h, std::mt19937* noise) {
  std::string bytes(static_cast<size_t>(w) * h * 3, '\0');
  if (id < 0) {
    for (char& c : bytes) c = static_cast<char>((*noise)() & 0xff);
    return bytes;
  }
  std::mt19937 colour(static_cast<unsigned>(stream * 7919 + id));
  unsigned char top[3], bottom[3];
  for (int k = 0; k < 3; ++k) {
    top[k] = static_cast<unsigned char>(colour() & 0xff);
    bottom[k] = static_cast<unsigned char>(colour() & 0xff);
  }
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const unsigned char* c = y < h / 2 ? top : bottom;
      for (int k = 0; k < 3; ++k) {
        const int v = c[k] + static_cast<int>((*noise)() % 9) - 4;
        bytes[(static_cast<size_t>(y) * w + x) * 3 + k] =
            static_cast<char>(std::clamp(v, 0, 255));
      }
    }
  }
  return bytes;
}

absl::StatusOr<StreamInput> MakeInput(const core::SynthOptions& synth, int stream, bool crops,
                                      int template_w, int template_h) {
  core::SynthOptions o = synth;
  o.seed = 1000 + static_cast<uint64_t>(stream);
  absl::StatusOr<core::SynthSummary> sim = core::SimulateSequence(o);
  if (!sim.ok()) return sim.status();
  StreamInput in;
  in.frames.resize(o.frames);
  std::mt19937 noise(static_cast<unsigned>(stream));
  std::map<int, std::string> patches;  // per person
  for (const core::SynthDetection& d : sim->detections) {
    if (d.frame < 1 || d.frame > o.frames) continue;
    v1::Detection* det = in.frames[d.frame - 1].add_detections();
    det->mutable_box()->set_left(d.box.left);
    det->mutable_box()->set_top(d.box.top);
    det->mutable_box()->set_width(d.box.width);
    det->mutable_box()->set_height(d.box.height);
    det->set_score(d.score);
    if (crops) {
      if (d.truth_id < 0) {
        det->set_crop(Patch(stream, -1, template_w, template_h, &noise));
      } else {
        auto it = patches.find(d.truth_id);
        if (it == patches.end()) {
          it = patches.emplace(d.truth_id, Patch(stream, d.truth_id, template_w, template_h, &noise))
                   .first;
        }
        det->set_crop(it->second);
      }
    }
  }
  return in;
}

struct StreamCounters {
  std::atomic<int64_t> frames{0};
  std::atomic<int64_t> points{0};
  std::atomic<int64_t> rejected{0};
  std::string failure;  // set by the stream's thread before it ends
};

int Main(int argc, char** argv) {
  common::Args args;
  absl::Status st = args.Parse(argc - 1, argv + 1, {"crops"});
  auto fail = [](const absl::Status& s) {
    std::fprintf(stderr, "soak_bench: %s\n", std::string(s.message()).c_str());
    return 2;
  };
  if (!st.ok()) return fail(st);
  const int streams = static_cast<int>(args.GetInt("streams", 32).value_or(32));
  const double stream_hours = args.GetDouble("stream-hours", 2).value_or(2);
  const double max_wall_s = args.GetDouble("max-wall-s", 1800).value_or(1800);
  const int samples = static_cast<int>(args.GetInt("samples", 24).value_or(24));
  const std::string preset = args.GetString("preset", "pets");
  const int loop_frames = static_cast<int>(args.GetInt("loop-frames", 2000).value_or(2000));
  const bool crops = args.GetBool("crops");
  const int workers = static_cast<int>(args.GetInt("workers", 2).value_or(2));
  const int snapshot_every = static_cast<int>(args.GetInt("snapshot-every", 50).value_or(50));
  const std::string dir = args.GetString("dir", "/tmp/moana-soak");
  const std::string binary =
      args.GetString("server-binary", absl::StrCat(MOANA_BINARY_DIR, "/server/moana-server"));
  if (!(st = args.CheckAllUsed()).ok()) return fail(st);
  if (streams < 1 || !(stream_hours > 0) || !(max_wall_s > 0) || samples < 2 || loop_frames < 10) {
    return fail(absl::InvalidArgumentError(
        "--streams >= 1, --stream-hours > 0, --max-wall-s > 0, --samples >= 2, "
        "--loop-frames >= 10"));
  }

  absl::StatusOr<core::SynthOptions> synth = core::SynthPreset(preset);
  if (!synth.ok()) return fail(synth.status());
  synth->frames = loop_frames;
  // The preset's camera: a one-frame rendering writes calib/camera.txt.
  std::filesystem::create_directories(dir);
  const std::string calib_dir = absl::StrCat(dir, "/calib-", preset);
  {
    core::SynthOptions one = *synth;
    one.frames = 1;
    one.overwrite = true;
    if (!(st = core::GenerateSequence(one, calib_dir)).ok()) return fail(st);
  }
  const std::string calibration = ReadText(calib_dir + "/calib/camera.txt");
  core::TrackerOptions tracker = core::TrackerOptions::Tuned();
  tracker.frame_rate_hz = synth->fps;
  tracker.use_appearance = crops;
  const int tw = tracker.appearance.template_width;
  const int th = tracker.appearance.template_height;
  const int64_t target_frames = static_cast<int64_t>(std::ceil(stream_hours * 3600 * synth->fps));

  std::vector<StreamInput> inputs;
  for (int i = 0; i < streams; ++i) {
    absl::StatusOr<StreamInput> in = MakeInput(*synth, i, crops, tw, th);
    if (!in.ok()) return fail(in.status());
    inputs.push_back(*std::move(in));
  }

  const std::string db = absl::StrCat(dir, "/soak.db");
  for (const char* suffix : {"", "-wal", "-shm"}) std::filesystem::remove(db + suffix);
  int port = -1;
  const pid_t pid = StartServer(
      binary,
      {"--db", db, "--workers", absl::StrCat(workers), "--max-streams", absl::StrCat(streams + 8),
       "--snapshot-every", absl::StrCat(snapshot_every)},
      dir + "/server.log", &port);
  if (pid <= 0) {
    std::fprintf(stderr, "soak_bench: %s did not start; its log:\n%s\n", binary.c_str(),
                 ReadText(dir + "/server.log").c_str());
    return 1;
  }
  client::ClientOptions conn;
  conn.address = absl::StrCat("127.0.0.1:", port);
  absl::StatusOr<std::unique_ptr<client::TrackerClient>> c = client::TrackerClient::Connect(conn);
  if (!c.ok()) return fail(c.status());

  std::printf("soak_bench: %d streams of %s detections (%d-frame loop, %g fps, %s), target "
              "%g stream-hours each (%lld frames), at most %g s; moana-server pid %d, --db %s, "
              "%d workers, snapshot every %d; %u cores; load average %s\n",
              streams, preset.c_str(), loop_frames, synth->fps,
              crops ? "crops: appearance and galleries" : "motion-only", stream_hours,
              static_cast<long long>(target_frames), max_wall_s, static_cast<int>(pid), db.c_str(),
              workers, snapshot_every, std::thread::hardware_concurrency(),
              ReadText("/proc/loadavg").substr(0, 14).c_str());
  std::fflush(stdout);

  struct Sample {
    double wall_s, stream_hours;
    int64_t frames, points, db_bytes, wal_bytes;
    long rss_kb, hwm_kb;
    int fds, threads;
    int64_t queued_items, queued_points;  // the store's write queue (GetServerStatus)
    int64_t queued_bytes;                 // its approximate memory
    int64_t sink_write_errors;            // writes the server could not queue
  };
  std::vector<Sample> table;
  std::vector<StreamCounters> counters(streams);
  auto sample = [&](double wall_s) {
    Sample s{};
    s.wall_s = wall_s;
    for (const StreamCounters& k : counters) {
      s.frames += k.frames.load();
      s.points += k.points.load();
    }
    s.stream_hours = s.frames / synth->fps / 3600.0;
    s.db_bytes = FileBytes(db);
    s.wal_bytes = FileBytes(db + "-wal");
    s.rss_kb = StatusKb(pid, "VmRSS");
    s.hwm_kb = StatusKb(pid, "VmHWM");
    s.fds = CountEntries(absl::StrCat("/proc/", pid, "/fd"));
    s.threads = CountEntries(absl::StrCat("/proc/", pid, "/task"));
    absl::StatusOr<v1::ServerStatus> status = (*c)->GetServerStatus();
    s.queued_items = status.ok() ? status->store().queued_items() : -1;
    s.queued_points = status.ok() ? status->store().queued_points() : -1;
    s.queued_bytes = status.ok() ? status->store().queued_bytes() : -1;
    s.sink_write_errors = status.ok() ? status->store().sink_write_errors() : -1;
    return s;
  };
  auto print_header = [] {
    std::printf("| wall s | stream-h (per stream) | frames/s | x real time | points | VmRSS MB | "
                "VmHWM MB | fds | threads | db MB | wal MB | store queue: items (points, MB) |\n");
    std::printf("|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  };
  auto print_row = [&](const Sample& s, const Sample* prev) {
    const double dt = prev ? s.wall_s - prev->wall_s : s.wall_s;
    const double fps = dt > 0 ? (s.frames - (prev ? prev->frames : 0)) / dt : 0;
    std::printf("| %.0f | %.2f (%.3f) | %.0f | %.0f | %lld | %.1f | %.1f | %d | %d | %.1f | %.1f | "
                "%lld (%lld, %.1f) |\n",
                s.wall_s, s.stream_hours, s.stream_hours / streams, fps,
                s.wall_s > 0 ? s.stream_hours * 3600 / s.wall_s : 0.0,
                static_cast<long long>(s.points), s.rss_kb / 1024.0, s.hwm_kb / 1024.0, s.fds,
                s.threads, s.db_bytes / 1048576.0, s.wal_bytes / 1048576.0,
                static_cast<long long>(s.queued_items), static_cast<long long>(s.queued_points),
                s.queued_bytes / 1048576.0);
    std::fflush(stdout);
  };

  std::atomic<bool> stop{false};
  const auto t0 = Clock::now();
  table.push_back(sample(0));
  print_header();
  print_row(table.back(), nullptr);
  std::vector<std::thread> threads;
  for (int i = 0; i < streams; ++i) {
    threads.emplace_back([&, i] {
      StreamCounters& k = counters[i];
      v1::OpenStream open;
      open.set_stream_id(absl::StrCat("soak-", i));
      open.set_camera_id(absl::StrCat("soak-cam-", i));
      open.set_frame_rate_hz(synth->fps);
      open.set_image_width(synth->width);
      open.set_image_height(synth->height);
      open.set_calibration(calibration);
      *open.mutable_options() = client::TrackerOptionsToProto(tracker);
      absl::StatusOr<std::unique_ptr<client::TrackStream>> s = (*c)->OpenStream(open);
      if (!s.ok()) {
        k.failure = std::string(s.status().message());
        return;
      }
      const std::vector<v1::Frame>& loop = inputs[i].frames;
      for (int64_t f = 1; f <= target_frames && !stop.load(); ++f) {
        v1::Frame frame = loop[(f - 1) % loop.size()];
        frame.set_frame_index(f);
        frame.set_timestamp_us(static_cast<int64_t>(std::llround((f - 1) * 1e6 / synth->fps)));
        absl::StatusOr<v1::FrameResult> r = (*s)->Send(frame);
        if (!r.ok()) {
          k.failure = absl::StrCat("frame ", f, ": ", r.status().message());
          return;
        }
        if (r->has_error()) ++k.rejected;
        k.points += r->points_size();
        ++k.frames;
      }
      absl::Status done = (*s)->Finish();
      if (done.ok()) done = (*c)->CloseStream(open.stream_id()).status();
      if (!done.ok()) k.failure = std::string(done.message());
    });
  }
  // Samples at even steps of the wall-time limit; stops early when every
  // stream is done.
  std::atomic<int> running{streams};
  std::thread watcher([&] {
    for (std::thread& t : threads) t.join();
    running = 0;
  });
  const double step_s = max_wall_s / samples;
  for (int n = 1; running.load() > 0; ++n) {
    const auto due = t0 + std::chrono::duration_cast<Clock::duration>(
                              std::chrono::duration<double>(n * step_s));
    while (Clock::now() < due && running.load() > 0) {
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    if (Clock::now() - t0 >= std::chrono::duration<double>(max_wall_s)) stop = true;
    table.push_back(sample(std::chrono::duration<double>(Clock::now() - t0).count()));
    print_row(table.back(), &table[table.size() - 2]);
  }
  watcher.join();
  const double wall_s = std::chrono::duration<double>(Clock::now() - t0).count();
  int failed = 0;
  int64_t rejected = 0;
  for (int i = 0; i < streams; ++i) {
    rejected += counters[i].rejected.load();
    if (!counters[i].failure.empty()) {
      ++failed;
      std::fprintf(stderr, "soak_bench: stream soak-%d: %s\n", i, counters[i].failure.c_str());
    }
  }
  // Streams closed: let the store commit, then a graceful stop (checkpoints
  // the WAL into the file).
  std::this_thread::sleep_for(std::chrono::seconds(2));
  const Sample last = sample(wall_s);
  std::printf("after the streams closed: VmRSS %.1f MB, fds %d, threads %d, db %.1f MB + wal %.1f "
              "MB\n",
              last.rss_kb / 1024.0, last.fds, last.threads, last.db_bytes / 1048576.0,
              last.wal_bytes / 1048576.0);
  kill(pid, SIGTERM);
  int wstatus = 0;
  waitpid(pid, &wstatus, 0);
  const int64_t final_db = FileBytes(db) + FileBytes(db + "-wal");
  const double hours = last.stream_hours;
  std::printf("done: %.1f s wall, %.3f stream-hours (%.3f per stream, %.0fx real time), %lld "
              "points, %lld frames rejected, %d streams failed; server exit %s %d\n",
              wall_s, hours, hours / streams, hours * 3600 / std::max(wall_s, 1e-9),
              static_cast<long long>(last.points), static_cast<long long>(rejected), failed,
              WIFEXITED(wstatus) ? "status" : "signal",
              WIFEXITED(wstatus) ? WEXITSTATUS(wstatus) : WTERMSIG(wstatus));
  // Growth per stream-hour: the whole run (database after the stop against
  // the empty one), and the second half of the samples (steady state).
  const Sample& mid = table[table.size() / 2];
  const double half_h = last.stream_hours - mid.stream_hours;
  std::printf("database: %.1f MB after the stop = %.2f MB per stream-hour (%.1f B per point); "
              "second half of the run: %.2f MB per stream-hour (db + wal)\n",
              final_db / 1048576.0, final_db / 1048576.0 / std::max(hours, 1e-9),
              static_cast<double>(final_db) / std::max<int64_t>(last.points, 1),
              half_h > 0 ? ((last.db_bytes + last.wal_bytes) - (mid.db_bytes + mid.wal_bytes)) /
                               1048576.0 / half_h
                         : 0.0);
  std::printf("store: %lld writes refused (queue bounds: items, points, --db-max-queue-mb)\n",
              static_cast<long long>(last.sink_write_errors));
  std::printf("memory: VmRSS %.1f MB at the midpoint, %.1f MB at the end of the load; fds %d -> %d\n",
              mid.rss_kb / 1024.0, table.back().rss_kb / 1024.0, mid.fds, table.back().fds);
  std::printf("per table: sqlite3 %s \"SELECT name, sum(pgsize) FROM dbstat GROUP BY name "
              "ORDER BY 2 DESC\"\n",
              db.c_str());
  return failed == 0 ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) { return Main(argc, argv); }
