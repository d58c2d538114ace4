// Option sweep over many sequences and detectors at once: the tool the
// defaults are tuned with, so that they are tuned on everything together and
// checked by leaving one sequence or detector out.
//
// Every sequence is loaded, and its frames decoded, once; then each
// configuration (a name and tracker flags, one per line of --configs) runs on
// each of them, on --jobs threads, and is scored in 2D (IoU 0.5). One
// tab-separated line per (configuration, sequence) goes to stdout, then a
// summary per configuration (mean MOTA, IDF1 and HOTA over the sequences).
//
//   sweep_bench --data ../shared/data/PETS09-S2L1:det/det.txt,(no space)
//                      ../shared/data/PETS09-S2L1:det-frcnn/det.txt
//               --synth pets-prob,tud-margin --work /tmp/moana-sweep
//               --configs configs.txt --jobs 2
//
// configs.txt:
//   base
//   q10-30   --min-score-q 0.1 --birth-score-q 0.3
//
// A --data entry is SEQ_DIR or SEQ_DIR:DET_FILE (relative to SEQ_DIR): the
// detections to track instead of det/det.txt. The camera is chosen as
// `moana track` chooses it, from the detections given (so a detector without
// world columns gets what a user would get).
#include <sys/utsname.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "core/cli/track_command.h"
#include "core/common/args.h"
#include "core/eval/mot_metrics.h"
#include "core/synth/synth.h"
#include "opencv2/imgcodecs.hpp"

namespace {

namespace core = moana::core;
namespace eval = moana::core::eval;

struct SeqData {
  std::string label;  // name[/detector]
  core::Sequence seq;
  std::shared_ptr<const core::Camera> camera;
  std::string camera_how;
  std::vector<cv::Mat> frames;
  std::vector<core::MotRow> gt;
};

struct Config {
  std::string name;
  std::vector<std::string> flags;
};

struct Result {
  eval::SequenceMetrics m;
  size_t rows = 0;
  std::string camera;
  bool done = false;
};

int Fail(const absl::Status& s) {
  std::fprintf(stderr, "sweep_bench: %s\n", std::string(s.message()).c_str());
  return 2;
}

absl::Status LoadData(const std::string& dir, const std::string& det_rel, bool images,
                      const std::string& calib, SeqData& d) {
  auto seq = core::LoadSequence(dir);
  if (!seq.ok()) return seq.status();
  d.seq = *std::move(seq);
  d.label = d.seq.info.name;
  if (!det_rel.empty()) {
    auto dets = core::ReadMotFile(dir + "/" + det_rel, core::MotFileKind::kDetections,
                                  d.seq.info.seq_length);
    if (!dets.ok()) return dets.status();
    d.seq.detections = *std::move(dets);
    std::string tag = std::filesystem::path(det_rel).parent_path().string();
    if (tag.empty()) tag = det_rel;
    d.label = absl::StrCat(d.label, "/", tag);
  }
  auto cam = moana::cli::ChooseCamera(d.seq, calib, &d.camera_how);
  if (!cam.ok()) return cam.status();
  d.camera = *cam;
  if (d.seq.ground_truth_path.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(dir, " has no gt/gt.txt"));
  }
  auto gt = core::ReadMotFile(d.seq.ground_truth_path, core::MotFileKind::kGroundTruth);
  if (!gt.ok()) return gt.status();
  d.gt = *std::move(gt);
  if (images && d.seq.has_images) {
    for (int f = 1; f <= d.seq.info.seq_length; ++f) {
      cv::Mat m = cv::imread(core::FramePath(d.seq, f), cv::IMREAD_COLOR);
      if (m.empty()) return absl::NotFoundError(core::FramePath(d.seq, f) + ": unreadable");
      d.frames.push_back(std::move(m));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<std::vector<Config>> ReadConfigs(const std::string& path) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat("--configs ", path, ": cannot open"));
  std::vector<Config> out;
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream words(line);
    Config c;
    words >> c.name;
    if (c.name.empty()) continue;
    for (std::string w; words >> w;) c.flags.push_back(w);
    out.push_back(std::move(c));
  }
  if (out.empty()) return absl::InvalidArgumentError(absl::StrCat(path, ": no configuration"));
  return out;
}

absl::StatusOr<core::TrackerOptions> OptionsOf(const Config& c) {
  core::TrackerOptions o = core::TrackerOptions::Tuned();
  std::vector<const char*> argv;
  for (const std::string& f : c.flags) argv.push_back(f.c_str());
  moana::common::Args args;
  absl::Status st = args.Parse(static_cast<int>(argv.size()), argv.data(), {"hist"});
  if (st.ok()) st = moana::cli::ApplyTrackerFlags(args, o);
  if (st.ok()) st = args.CheckAllUsed();
  if (!st.ok()) return absl::InvalidArgumentError(absl::StrCat(c.name, ": ", st.message()));
  return o;
}

}  // namespace

int main(int argc, char** argv) {
  moana::common::Args args;
  absl::Status st = args.Parse(argc - 1, argv + 1, {"no-images"});
  if (!st.ok()) return Fail(st);
  const std::string data_flag = args.GetString("data", "");
  const std::string synth_flag = args.GetString("synth", "");
  const std::string work = args.GetString("work", "/tmp/moana-sweep");
  const std::string configs_flag = args.GetString("configs", "");
  const bool no_images = args.GetBool("no-images");
  const std::string calib = args.GetString("calib", "");
  auto jobs_or = args.GetInt("jobs", 2);
  if (!jobs_or.ok()) return Fail(jobs_or.status());
  st = args.CheckAllUsed();
  if (!st.ok()) return Fail(st);
  if (configs_flag.empty() || (data_flag.empty() && synth_flag.empty())) {
    std::fprintf(stderr,
                 "usage: sweep_bench --configs FILE (--data DIR[:DET],... | --synth P,...) "
                 "[--work DIR] [--jobs N] [--no-images]\n");
    return 2;
  }
  auto configs = ReadConfigs(configs_flag);
  if (!configs.ok()) return Fail(configs.status());
  std::vector<core::TrackerOptions> options;
  for (const Config& c : *configs) {
    auto o = OptionsOf(c);
    if (!o.ok()) return Fail(o.status());
    options.push_back(*o);
  }

  std::vector<SeqData> data;
  for (absl::string_view entry : absl::StrSplit(data_flag, ',', absl::SkipEmpty())) {
    std::vector<std::string> parts = absl::StrSplit(entry, absl::MaxSplits(':', 1));
    SeqData d;
    st = LoadData(parts[0], parts.size() > 1 ? parts[1] : "", !no_images, calib, d);
    if (!st.ok()) return Fail(st);
    data.push_back(std::move(d));
  }
  for (absl::string_view p : absl::StrSplit(synth_flag, ',', absl::SkipEmpty())) {
    auto opts = core::SynthPreset(p);
    if (!opts.ok()) return Fail(opts.status());
    const std::string dir = absl::StrCat(work, "/synth-", std::string(p));
    if (!std::filesystem::exists(dir + "/seqinfo.ini")) {
      std::fprintf(stderr, "rendering preset %s into %s\n", std::string(p).c_str(), dir.c_str());
      st = core::GenerateSequence(*opts, dir);
      if (!st.ok()) return Fail(st);
    }
    SeqData d;
    st = LoadData(dir, "", !no_images, calib, d);
    if (!st.ok()) return Fail(st);
    d.label = absl::StrCat("synth-", std::string(p));
    data.push_back(std::move(d));
  }
  for (const SeqData& d : data) {
    std::fprintf(stderr, "%s: %d frames @ %g fps, %zu detections, camera: %s\n", d.label.c_str(),
                 d.seq.info.seq_length, d.seq.info.frame_rate, d.seq.detections.size(),
                 d.camera_how.c_str());
  }

  const size_t total = configs->size() * data.size();
  std::vector<Result> results(total);
  std::atomic<size_t> next{0};
  std::mutex mu;
  absl::Status first_error;
  auto worker = [&] {
    for (size_t k; (k = next.fetch_add(1)) < total;) {
      const size_t c = k / data.size(), s = k % data.size();
      SeqData& d = data[s];
      core::TrackerOptions o = options[c];
      o.frame_rate_hz = d.seq.info.frame_rate;
      moana::cli::FrameSource source;
      if (!d.frames.empty() && o.use_appearance) {
        source = [&d](int f, int) -> absl::StatusOr<const cv::Mat*> { return &d.frames[f - 1]; };
      } else {
        o.use_appearance = false;
      }
      auto run = moana::cli::TrackFrames(d.seq, o, d.camera, source, false);
      absl::StatusOr<eval::SequenceMetrics> m = absl::UnknownError("not run");
      if (run.ok()) {
        eval::EvalOptions e;
        e.seq_length = d.seq.info.seq_length;
        m = eval::EvaluateSequence(d.gt, run->rows, e);
      } else {
        m = run.status();
      }
      std::lock_guard<std::mutex> lock(mu);
      if (!m.ok()) {
        if (first_error.ok()) first_error = m.status();
        continue;
      }
      Result& r = results[k];
      r.m = *m;
      r.rows = run->rows.size();
      r.camera = core::CameraStateName(run->camera.state);
      r.done = true;
      std::printf("%s\t%s\t%.2f\t%.2f\t%.2f\t%lld\t%lld\t%lld\t%zu\t%s\n",
                  (*configs)[c].name.c_str(), d.label.c_str(), 100 * m->mota, 100 * m->idf1,
                  100 * m->hota, static_cast<long long>(m->idsw),
                  static_cast<long long>(m->clr_fp), static_cast<long long>(m->clr_fn), r.rows,
                  r.camera.c_str());
      std::fflush(stdout);
    }
  };
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<std::thread> threads;
  for (int64_t j = 0; j < std::max<int64_t>(1, *jobs_or); ++j) threads.emplace_back(worker);
  for (std::thread& t : threads) t.join();
  if (!first_error.ok()) return Fail(first_error);
  const double secs =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  std::printf("# summary: config, mean MOTA, mean IDF1, mean HOTA over %zu sequences (%.0f s)\n",
              data.size(), secs);
  for (size_t c = 0; c < configs->size(); ++c) {
    double mota = 0, idf1 = 0, hota = 0;
    for (size_t s = 0; s < data.size(); ++s) {
      const Result& r = results[c * data.size() + s];
      mota += r.m.mota;
      idf1 += r.m.idf1;
      hota += r.m.hota;
    }
    const double n = static_cast<double>(data.size());
    std::printf("#\t%s\t%.2f\t%.2f\t%.2f\n", (*configs)[c].name.c_str(), 100 * mota / n,
                100 * idf1 / n, 100 * hota / n);
  }
  // Leave one out: the configuration that is best on all the other
  // sequences (by the mean of MOTA, IDF1 and HOTA), scored on the one left
  // out, beside the configuration that is best on all of them.
  auto objective = [&](size_t c, size_t skip) {
    double sum = 0;
    for (size_t s = 0; s < data.size(); ++s) {
      if (s == skip) continue;
      const eval::SequenceMetrics& m = results[c * data.size() + s].m;
      sum += (m.mota + m.idf1 + m.hota) / 3;
    }
    return sum;
  };
  auto best_without = [&](size_t skip) {
    size_t best = 0;
    for (size_t c = 1; c < configs->size(); ++c) {
      if (objective(c, skip) > objective(best, skip)) best = c;
    }
    return best;
  };
  const size_t overall = best_without(data.size());
  std::printf("# best on all: %s\n# leave-one-out: left out, chosen without it, its MOTA IDF1 "
              "HOTA there, those of the best on all\n",
              (*configs)[overall].name.c_str());
  for (size_t s = 0; s < data.size() && data.size() > 1; ++s) {
    const size_t c = best_without(s);
    const eval::SequenceMetrics& m = results[c * data.size() + s].m;
    const eval::SequenceMetrics& o = results[overall * data.size() + s].m;
    std::printf("#loo\t%s\t%s\t%.2f\t%.2f\t%.2f\t%.2f\t%.2f\t%.2f\n", data[s].label.c_str(),
                (*configs)[c].name.c_str(), 100 * m.mota, 100 * m.idf1, 100 * m.hota,
                100 * o.mota, 100 * o.idf1, 100 * o.hota);
  }
  return 0;
}
