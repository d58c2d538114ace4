// Self-calibration against a known camera: what issue 10 asks to be shown.
//
// Collects poles (core/geometry/pole_collector.h) from a sequence's first
// --seconds of frames and detections, self-calibrates, and compares the
// camera with the truth: focal length, tilt, roll and camera height (both
// cameras reduced to their best pinhole, core/eval/calibration_metrics.h),
// the same-frame distance error between people, and the ground error of the
// ground-truth foot points after the best rigid alignment (no scale).
//
//   calib_bench --data ../shared/data/PETS09-S2L1            (frames + det/det.txt)
//   calib_bench --data ../shared/data/PETS09-S2L1:det-frcnn/det.txt --no-frames
//   calib_bench --synth pets --work /tmp/moana-calib          (a generated sequence)
//
// The truth: --truth FILE, else the one file in SEQ/calib/, else a ground
// homography fitted to gt.txt's world columns (TUD-Stadtmitte). The figures
// go to stdout (--tsv: one tab-separated line). --write CAMERA.txt saves the
// camera; --align RESULT.txt moves the world columns of a result tracked
// with it into the true ground frame (the rigid fit of the ground error) and
// writes RESULT.txt.aligned (or --aligned OUT), for `moana eval --ground`.
// --oracle reports, in place of the self-calibrated camera, the camera of
// the same model (square pixels, principal point at the image centre, no
// distortion) fitted to the true ground positions of the gt foot points: the
// best a self-calibration of this model can reach (on PETS09-S2L1, whose
// principal point is 60 px off centre, it is not the Tsai camera).
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/args.h"
#include "core/eval/calibration_metrics.h"
#include "core/geometry/camera.h"
#include "core/geometry/pole_collector.h"
#include "core/geometry/self_calibration.h"
#include "core/mot/mot_io.h"
#include "core/synth/synth.h"
#include "opencv2/imgcodecs.hpp"

namespace fs = std::filesystem;
namespace moana {
namespace {

constexpr double kDeg = 180 / 3.14159265358979323846;

int Fail(const absl::Status& st) {
  std::fprintf(stderr, "calib_bench: %s\n", std::string(st.message()).c_str());
  return 1;
}

absl::StatusOr<std::unique_ptr<core::Camera>> Truth(const core::Sequence& seq,
                                                    const std::vector<core::MotRow>& gt,
                                                    const std::string& flag) {
  std::string path = flag;
  if (path.empty()) {
    std::error_code ec;
    std::vector<std::string> files;
    for (const auto& e : fs::directory_iterator(fs::path(seq.dir) / "calib", ec)) {
      if (e.is_regular_file()) files.push_back(e.path().string());
    }
    if (files.size() == 1) path = files[0];
  }
  if (!path.empty()) return core::LoadCamera(path);
  std::vector<Eigen::Vector2d> px, world;
  for (const core::MotRow& r : gt) {
    if (r.conf != 0 && r.world_x && r.world_y) {
      px.emplace_back(r.box.foot_x(), r.box.foot_y());
      world.emplace_back(*r.world_x, *r.world_y);
    }
  }
  return core::FitCameraFromGroundPoints(px, world, seq.info.im_width, seq.info.im_height);
}

int Run(int argc, char** argv) {
  common::Args args;
  absl::Status st = args.Parse(argc - 1, argv + 1, {"no-frames", "tsv", "oracle"});
  if (!st.ok()) return Fail(st);
  std::string data = args.GetString("data", "");
  const std::string synth = args.GetString("synth", "");
  const std::string work = args.GetString("work", "/tmp/moana-calib-bench");
  const std::string truth_flag = args.GetString("truth", "");
  const std::string write = args.GetString("write", "");
  const std::string dump = args.GetString("dump", "");
  const std::string align = args.GetString("align", "");
  const std::string aligned = args.GetString("aligned", "");
  const bool no_frames = args.GetBool("no-frames");
  const bool tsv = args.GetBool("tsv");
  const bool oracle = args.GetBool("oracle");
  auto seconds = args.GetDouble("seconds", 30);
  auto focal = args.GetDouble("focal-px", 0);
  auto seed = args.GetInt("seed", 1);
  auto depth = args.GetDouble("depth-m", core::SelfCalibrationOptions{}.person_depth_m);
  if (!depth.ok()) return Fail(depth.status());
  if (!seconds.ok()) return Fail(seconds.status());
  if (!focal.ok()) return Fail(focal.status());
  if (!seed.ok()) return Fail(seed.status());
  st = args.CheckAllUsed();
  if (!st.ok()) return Fail(st);
  if (data.empty() == synth.empty()) {
    std::fprintf(stderr,
                 "usage: calib_bench (--data SEQ_DIR[:DET_FILE] | --synth PRESET [--work DIR] "
                 "[--seed N]) [--seconds S] [--no-frames] [--focal-px F] [--depth-m D] [--truth CAMERA] "
                 "[--write CAMERA.txt] [--dump POLES.csv] [--align RESULT.txt [--aligned OUT.txt]] [--oracle] "
                 "[--tsv]\n");
    return 2;
  }
  if (!synth.empty()) {
    auto preset = core::SynthPreset(synth);
    if (!preset.ok()) return Fail(preset.status());
    preset->seed = static_cast<uint64_t>(*seed);
    preset->overwrite = true;
    data = absl::StrCat(work, "/", synth, "-", *seed);
    st = core::GenerateSequence(*preset, data);
    if (!st.ok()) return Fail(st);
  }
  std::string det_file;
  if (const size_t colon = data.find(':'); colon != std::string::npos) {
    det_file = data.substr(colon + 1);
    data = data.substr(0, colon);
  }
  auto seq = core::LoadSequence(data);
  if (!seq.ok()) return Fail(seq.status());
  std::vector<core::MotRow> dets = seq->detections;
  if (!det_file.empty()) {
    auto d = core::ReadMotFile((fs::path(data) / det_file).string(), core::MotFileKind::kDetections);
    if (!d.ok()) return Fail(d.status());
    dets = *d;
  }
  if (seq->ground_truth_path.empty()) return Fail(absl::FailedPreconditionError("no gt/gt.txt"));
  auto gt = core::ReadMotFile(seq->ground_truth_path, core::MotFileKind::kGroundTruth);
  if (!gt.ok()) return Fail(gt.status());
  auto truth = Truth(*seq, *gt, truth_flag);
  if (!truth.ok()) return Fail(truth.status());

  const int w = seq->info.im_width, h = seq->info.im_height;
  const int last_frame =
      *seconds > 0 ? std::min(seq->info.seq_length, static_cast<int>(std::lround(*seconds * seq->info.frame_rate)))
                   : seq->info.seq_length;
  core::PoleCollector collector(w, h, core::PoleCollectorOptions{});
  const auto by_frame = core::GroupByFrame(dets);
  for (int f = 1; f <= last_frame; ++f) {
    std::vector<core::Detection> frame_dets;
    if (auto it = by_frame.find(f); it != by_frame.end()) {
      for (const core::MotRow& r : it->second) frame_dets.push_back({r.box, r.conf, -1});
    }
    cv::Mat image;
    if (!no_frames && seq->has_images) image = cv::imread(core::FramePath(*seq, f), cv::IMREAD_COLOR);
    collector.Add(f, image.empty() ? nullptr : &image, frame_dets, {});
  }
  if (!dump.empty()) {
    std::FILE* f = std::fopen(dump.c_str(), "w");
    if (f == nullptr) return Fail(absl::UnavailableError(absl::StrCat("cannot write ", dump)));
    for (const core::PoleSample& s : collector.samples()) {
      // Where the true camera puts the head of a 1.7 m pole on this foot.
      Eigen::Vector2d head_true(NAN, NAN);
      if (auto g = (*truth)->BackProjectToPlane(s.foot, 0)) {
        if (auto p = (*truth)->Project(*g + Eigen::Vector3d(0, 0, 1.7))) head_true = *p;
      }
      std::fprintf(f, "%lld,%lld,%.2f,%.2f,%.2f,%.2f,%.2f,%d,%.1f,%.1f,%.1f,%.1f,%.2f,%.2f\n",
                   static_cast<long long>(s.frame_index), static_cast<long long>(s.track_id),
                   s.head.x(), s.head.y(), s.foot.x(), s.foot.y(), s.score, s.from_foreground ? 1 : 0,
                   s.box.left, s.box.top, s.box.width, s.box.height, head_true.x(), head_true.y());
    }
    std::fclose(f);
  }
  int foreground = 0;
  for (const core::PoleSample& s : collector.samples()) foreground += s.from_foreground;
  core::SelfCalibrationOptions options;
  options.focal_px = *focal;
  options.person_depth_m = *depth;
  auto cal = core::SelfCalibrateFromPoles(collector.samples(), w, h, options);
  const std::string name = fs::path(data).filename().string() + (det_file.empty() ? "" : ":" + det_file);
  if (!cal.ok()) {
    std::printf("%s frames=%d poles=%zu foreground=%d REFUSED: %s\n", name.c_str(), last_frame,
                collector.samples().size(), foreground, std::string(cal.status().message()).c_str());
    return 0;
  }
  if (!write.empty()) {
    std::FILE* f = std::fopen(write.c_str(), "w");
    if (f == nullptr) return Fail(absl::UnavailableError(absl::StrCat("cannot write ", write)));
    std::fputs(cal->camera->Serialize().c_str(), f);
    std::fclose(f);
  }
  if (oracle) {
    // The reference: the camera of our model (square pixels, principal point
    // at the image centre, no distortion) fitted to the true ground positions
    // of the gt foot points; what a perfect self-calibration could reach.
    std::vector<Eigen::Vector2d> px, world;
    for (const core::MotRow& r : *gt) {
      if (r.conf == 0) continue;
      const Eigen::Vector2d foot(r.box.foot_x(), r.box.foot_y());
      if (auto g = (*truth)->BackProjectToPlane(foot, 0)) {
        px.push_back(foot);
        world.emplace_back(g->x(), g->y());
      }
    }
    auto fitted = core::FitCameraFromGroundPoints(px, world, w, h);
    if (!fitted.ok()) return Fail(fitted.status());
    cal->camera = std::move(*fitted);
  }
  auto pt = core::eval::ApproximatePinhole(**truth);
  auto pe = core::eval::ApproximatePinhole(*cal->camera);
  if (!pt.ok()) return Fail(pt.status());
  if (!pe.ok()) return Fail(pe.status());
  auto g = core::eval::CompareOnGround(*cal->camera, **truth, *gt);
  if (!g.ok()) return Fail(g.status());
  if (!align.empty()) {
    // A result tracked with this camera, moved into the true ground frame
    // for scoring only (as the paper evaluated its self-calibrated runs).
    auto rows = core::ReadMotFile(align, core::MotFileKind::kResult);
    if (!rows.ok()) return Fail(rows.status());
    for (core::MotRow& r : *rows) {
      if (!r.world_x || !r.world_y) continue;
      const Eigen::Vector2d p = g->rotation * Eigen::Vector2d(*r.world_x, *r.world_y) + g->translation;
      r.world_x = p.x();
      r.world_y = p.y();
    }
    st = core::WriteMotFile(aligned.empty() ? align + ".aligned" : aligned, *rows);
    if (!st.ok()) return Fail(st);
  }
  const double focal_err = 100 * (pe->focal_px / pt->focal_px - 1);
  const double height_err = 100 * (pe->camera_height_m / pt->camera_height_m - 1);
  if (tsv) {
    std::printf("%s\t%d\t%zu\t%d\t%d\t%.0f\t%.0f\t%.1f\t%.2f\t%.2f\t%.2f\t%.2f\t%.2f\t%.2f\t%.1f\t%.3f\t%.1f\t%.3f\t%.3f\t%.1f\t%d\n",
                name.c_str(), last_frame, collector.samples().size(), foreground, cal->num_lean_poles,
                pe->focal_px, pt->focal_px, focal_err, pe->tilt_rad * kDeg, pt->tilt_rad * kDeg,
                pe->roll_rad * kDeg, pt->roll_rad * kDeg, pe->camera_height_m, pt->camera_height_m,
                height_err, g->distance_median_abs_m, 100 * g->distance_median_rel,
                g->aligned_median_m, g->aligned_p90_m, 100 * g->share_beyond_1m, g->num_lost);
    return 0;
  }
  std::printf(
      "%s frames=%d poles=%zu foreground=%d lean_poles=%d focal_from_prior=%d\n"
      "  focal %.0f px (true %.0f, %+.1f %%, sd %.0f)  tilt %.2f deg (true %.2f, %+.2f, sd %.2f)\n"
      "  roll %.2f deg (true %.2f, sd %.2f)  height %.2f m (true %.2f, %+.1f %%, sd %.2f)\n"
      "  same-frame distance error median %.3f m (%.1f %%), %d pairs\n"
      "  aligned ground error median %.3f m, p90 %.3f m, beyond 1 m %.2f %% of %d points, lost %d\n",
      name.c_str(), last_frame, collector.samples().size(), foreground, cal->num_lean_poles,
      cal->focal_from_prior ? 1 : 0, pe->focal_px, pt->focal_px, focal_err, cal->focal_sd_px,
      pe->tilt_rad * kDeg, pt->tilt_rad * kDeg, (pe->tilt_rad - pt->tilt_rad) * kDeg,
      cal->tilt_sd_rad * kDeg, pe->roll_rad * kDeg, pt->roll_rad * kDeg, cal->roll_sd_rad * kDeg,
      pe->camera_height_m, pt->camera_height_m, height_err, cal->camera_height_sd_m,
      g->distance_median_abs_m, 100 * g->distance_median_rel, g->num_pairs, g->aligned_median_m,
      g->aligned_p90_m, 100 * g->share_beyond_1m, g->num_points, g->num_lost);
  return 0;
}

}  // namespace
}  // namespace moana

int main(int argc, char** argv) { return moana::Run(argc, argv); }
