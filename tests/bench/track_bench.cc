// End-to-end tracker benchmark and accuracy table.
//
// For each sequence (MOTChallenge folders, or synthetic presets rendered into
// a work folder), decodes every frame once into memory (decoding time is
// reported apart), then runs the tracker in each requested mode, timing the
// tracker alone, and scores the result in 2D (IoU 0.5) and on the ground
// plane (1 m) when the ground truth has world coordinates. Prints one
// markdown table of accuracy and one of speed and memory, with the machine.
//
//   track_bench --seqs ../shared/data/PETS09-S2L1,../shared/data/TUD-Stadtmitte
//               --modes full,motion,no-cross,no-reid,rpt,no-adaptive,no-spatial
//   track_bench --synth pets,tud,crowd --work /tmp/moana-bench --repeat 3
#include <sys/utsname.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "core/cli/track_command.h"
#include "core/common/args.h"
#include "core/eval/mot_metrics.h"
#include "core/synth/synth.h"
#include "opencv2/imgcodecs.hpp"

namespace {

using moana::cli::OfflineRun;
namespace core = moana::core;
namespace eval = moana::core::eval;

std::string CpuName() {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("model name", 0) == 0) return line.substr(line.find(':') + 2);
  }
  return "unknown CPU";
}

struct SeqData {
  core::Sequence seq;
  std::shared_ptr<const core::Camera> camera;
  std::string camera_how;
  std::vector<cv::Mat> frames;  // index f-1
  double decode_s = 0;
  std::vector<core::MotRow> gt;
  bool gt_has_world = false;
};

struct ModeResult {
  std::string mode;
  std::vector<eval::SequenceMetrics> m2d, m3d;
  std::vector<double> fps;          // per sequence, best of repeats
  std::vector<double> ms_per_frame;
  std::vector<int64_t> peak_targets;
  std::vector<size_t> peak_bytes;
};

int Fail(const absl::Status& s) {
  std::fprintf(stderr, "track_bench: %s\n", std::string(s.message()).c_str());
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  moana::common::Args args;
  absl::Status st = args.Parse(argc - 1, argv + 1, {"no-images", "hist"});
  if (!st.ok()) return Fail(st);
  const std::string seqs_flag = args.GetString("seqs", "");
  const std::string synth_flag = args.GetString("synth", "");
  const std::string work = args.GetString("work", "/tmp/moana-bench");
  const std::string modes_flag = args.GetString("modes", "full");
  const std::string out_dir = args.GetString("results", "");
  auto repeat_or = args.GetInt("repeat", 1);
  auto frames_or = args.GetInt("synth-frames", 0);
  if (!repeat_or.ok()) return Fail(repeat_or.status());
  if (!frames_or.ok()) return Fail(frames_or.status());
  const bool no_images = args.GetBool("no-images");
  // Tracker flags shared by every mode (the mode flag itself is per run).
  moana::core::TrackerOptions base = moana::core::TrackerOptions::Tuned();
  std::vector<std::string> mode_list = absl::StrSplit(modes_flag, ',');
  st = moana::cli::ApplyTrackerFlags(args, base);
  if (!st.ok()) return Fail(st);
  st = args.CheckAllUsed();
  if (!st.ok()) return Fail(st);

  std::vector<std::string> dirs;
  if (!seqs_flag.empty()) {
    for (absl::string_view d : absl::StrSplit(seqs_flag, ',')) dirs.emplace_back(d);
  }
  if (!synth_flag.empty()) {
    for (absl::string_view p : absl::StrSplit(synth_flag, ',')) {
      auto opts = core::SynthPreset(p);
      if (!opts.ok()) return Fail(opts.status());
      if (*frames_or > 0) opts->frames = static_cast<int>(*frames_or);
      const std::string dir = absl::StrCat(work, "/synth-", std::string(p));
      if (!std::filesystem::exists(dir + "/seqinfo.ini")) {
        std::fprintf(stderr, "rendering preset %s into %s\n", std::string(p).c_str(), dir.c_str());
        st = core::GenerateSequence(*opts, dir);
        if (!st.ok()) return Fail(st);
      }
      dirs.push_back(dir);
    }
  }
  if (dirs.empty()) {
    std::fprintf(stderr, "usage: track_bench --seqs DIR,... | --synth PRESET,... [--modes M,...] "
                         "[--repeat N] [--results DIR] [tracker flags]\n");
    return 2;
  }

  std::vector<SeqData> data;
  for (const std::string& dir : dirs) {
    SeqData d;
    auto seq = core::LoadSequence(dir);
    if (!seq.ok()) return Fail(seq.status());
    d.seq = *std::move(seq);
    auto cam = moana::cli::ChooseCamera(d.seq, "", &d.camera_how);
    if (!cam.ok()) return Fail(cam.status());
    d.camera = *cam;
    if (d.seq.ground_truth_path.empty()) {
      return Fail(absl::InvalidArgumentError(absl::StrCat(dir, " has no gt/gt.txt")));
    }
    auto gt = core::ReadMotFile(d.seq.ground_truth_path, core::MotFileKind::kGroundTruth);
    if (!gt.ok()) return Fail(gt.status());
    d.gt = *std::move(gt);
    d.gt_has_world = !d.gt.empty() && d.gt.front().world_x.has_value() && d.camera != nullptr;
    if (!no_images && d.seq.has_images) {
      const auto t0 = std::chrono::steady_clock::now();
      for (int f = 1; f <= d.seq.info.seq_length; ++f) {
        cv::Mat m = cv::imread(core::FramePath(d.seq, f), cv::IMREAD_COLOR);
        if (m.empty()) {
          return Fail(absl::NotFoundError(core::FramePath(d.seq, f) + ": missing or unreadable"));
        }
        d.frames.push_back(std::move(m));
      }
      d.decode_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    }
    std::fprintf(stderr, "%s: %d frames %dx%d @ %g fps, camera: %s, decode %.1f ms/frame\n",
                 d.seq.info.name.c_str(), d.seq.info.seq_length, d.seq.info.im_width,
                 d.seq.info.im_height, d.seq.info.frame_rate, d.camera_how.c_str(),
                 d.frames.empty() ? 0.0 : 1000 * d.decode_s / d.frames.size());
    data.push_back(std::move(d));
  }

  std::vector<ModeResult> results;
  for (const std::string& mode : mode_list) {
    ModeResult mr;
    mr.mode = mode;
    for (SeqData& d : data) {
      core::TrackerOptions o = base;
      moana::common::Args mode_args;
      const std::string flag = "--mode=" + mode;
      const char* mode_argv[] = {flag.c_str()};
      st = mode_args.Parse(1, mode_argv);
      if (st.ok()) st = moana::cli::ApplyTrackerFlags(mode_args, o);
      if (!st.ok()) return Fail(st);
      o.frame_rate_hz = d.seq.info.frame_rate;
      moana::cli::FrameSource source;
      if (!d.frames.empty() && o.use_appearance) {
        source = [&d](int f, int) -> absl::StatusOr<const cv::Mat*> { return &d.frames[f - 1]; };
      } else {
        o.use_appearance = false;
      }
      OfflineRun best;
      double best_s = 1e300;
      for (int r = 0; r < std::max<int64_t>(1, *repeat_or); ++r) {
        auto run = moana::cli::TrackFrames(d.seq, o, d.camera, source, false);
        if (!run.ok()) return Fail(run.status());
        if (run->track_seconds < best_s) {
          best_s = run->track_seconds;
          best = *std::move(run);
        }
      }
      if (!out_dir.empty()) {
        std::filesystem::create_directories(absl::StrCat(out_dir, "/", mode));
        st = core::WriteMotFile(absl::StrCat(out_dir, "/", mode, "/", d.seq.info.name, ".txt"),
                                best.rows);
        if (!st.ok()) return Fail(st);
      }
      eval::EvalOptions e2;
      e2.seq_length = d.seq.info.seq_length;
      auto m2 = eval::EvaluateSequence(d.gt, best.rows, e2);
      if (!m2.ok()) return Fail(m2.status());
      mr.m2d.push_back(*m2);
      if (d.gt_has_world) {
        eval::EvalOptions e3 = e2;
        e3.ground_plane = true;
        auto m3 = eval::EvaluateSequence(d.gt, best.rows, e3);
        if (!m3.ok()) return Fail(m3.status());
        mr.m3d.push_back(*m3);
      }
      mr.fps.push_back(best.frames / std::max(best.track_seconds, 1e-9));
      mr.ms_per_frame.push_back(1000 * best.track_seconds / std::max(1, best.frames));
      mr.peak_targets.push_back(best.peak_targets);
      mr.peak_bytes.push_back(best.peak_appearance_bytes);
      std::fprintf(stderr, "  %-12s %-16s MOTA %.1f IDF1 %.1f HOTA %.1f IDSW %lld  %.0f fps\n",
                   mode.c_str(), d.seq.info.name.c_str(), 100 * m2->mota, 100 * m2->idf1,
                   100 * m2->hota, static_cast<long long>(m2->idsw), mr.fps.back());
    }
    results.push_back(std::move(mr));
  }

  utsname u{};
  uname(&u);
  std::printf("Machine: %s, %ld cores online, %s %s\n\n", CpuName().c_str(),
              sysconf(_SC_NPROCESSORS_ONLN), u.sysname, u.release);
  auto row = [](const std::string& mode, const std::string& seq, const eval::SequenceMetrics& m) {
    std::printf("| %s | %s | %.1f | %.1f | %.1f | %.1f | %.1f | %.1f | %.1f | %lld | %lld | %lld | "
                "%lld |\n",
                mode.c_str(), seq.c_str(), 100 * m.mota, 100 * m.motp, 100 * m.idf1,
                100 * m.hota, 100 * m.mtr, 100 * m.mlr, 100 * m.recall,
                static_cast<long long>(m.clr_fp), static_cast<long long>(m.clr_fn),
                static_cast<long long>(m.idsw), static_cast<long long>(m.frag));
  };
  for (int ground = 0; ground < 2; ++ground) {
    if (ground == 1 && (results.empty() || results[0].m3d.empty())) break;
    std::printf("%s\n\n", ground ? "Ground plane (1 m)" : "2D (IoU 0.5)");
    std::printf("| mode | sequence | MOTA | MOTP | IDF1 | HOTA | MT%% | ML%% | Rcll | FP | FN | "
                "IDSW | Frag |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for (const ModeResult& mr : results) {
      const auto& ms = ground ? mr.m3d : mr.m2d;
      std::vector<eval::SequenceMetrics> scored;
      for (size_t i = 0; i < ms.size(); ++i) {
        row(mr.mode, data[i].seq.info.name, ms[i]);
        scored.push_back(ms[i]);
      }
      if (scored.size() > 1) row(mr.mode, "**combined**", eval::Combine(scored));
    }
    std::printf("\n");
  }
  std::printf("Speed (tracker only, one thread, best of %lld) and memory\n\n",
              static_cast<long long>(std::max<int64_t>(1, *repeat_or)));
  std::printf("| mode | sequence | frames/s | ms/frame | decode ms/frame | peak targets | "
              "peak appearance KiB | KiB/target |\n|---|---|---|---|---|---|---|---|\n");
  for (const ModeResult& mr : results) {
    for (size_t i = 0; i < data.size(); ++i) {
      const double per_target =
          mr.peak_targets[i] > 0 ? mr.peak_bytes[i] / 1024.0 / mr.peak_targets[i] : 0;
      std::printf("| %s | %s | %.0f | %.3f | %.2f | %lld | %.0f | %.0f |\n", mr.mode.c_str(),
                  data[i].seq.info.name.c_str(), mr.fps[i], mr.ms_per_frame[i],
                  data[i].frames.empty() ? 0.0 : 1000 * data[i].decode_s / data[i].frames.size(),
                  static_cast<long long>(mr.peak_targets[i]), mr.peak_bytes[i] / 1024.0,
                  per_target);
    }
  }
  return 0;
}
