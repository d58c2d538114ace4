#include "core/cli/calibrate_command.h"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/args.h"
#include "core/common/progress.h"
#include "core/common/status_macros.h"
#include "core/cli/track_command.h"
#include "core/geometry/pole_collector.h"
#include "core/tracker/tracker.h"
#include "opencv2/imgcodecs.hpp"

namespace moana::cli {
namespace {

constexpr double kRadToDeg = 180.0 / M_PI;

// "12.3 +- 0.4 px", or "12.3 px (SD not computed)" when the SD is NaN.
std::string WithSd(double value, double sd, int digits, const char* unit) {
  const std::string v = absl::StrFormat("%.*f", digits, value);
  if (!std::isfinite(sd)) return absl::StrCat(v, " ", unit, " (SD not computed)");
  return absl::StrCat(v, " +- ", absl::StrFormat("%.*f", digits, sd), " ", unit);
}

}  // namespace

absl::StatusOr<CalibrateRun> CalibrateSequence(const core::Sequence& seq, double seconds,
                                               bool use_frames, double person_height_m,
                                               bool progress) {
  const int w = seq.info.im_width, h = seq.info.im_height;
  if (w <= 0 || h <= 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        seq.dir, "/seqinfo.ini: imWidth x imHeight is ", w, "x", h, ": both must be > 0"));
  }
  int last_frame = seq.info.seq_length;
  if (seconds > 0) {
    last_frame = std::min<int>(last_frame,
                               static_cast<int>(std::floor(seconds * seq.info.frame_rate)) + 1);
  }
  // The 2D pass: motion-only (no image work), so it costs little next to the
  // pole collection.
  core::TrackerOptions options = core::TrackerOptions::Tuned();
  options.frame_rate_hz = seq.info.frame_rate;
  options.use_appearance = false;
  options.self_calibrate = false;
  MOANA_ASSIGN_OR_RETURN(std::unique_ptr<core::Tracker> tracker,
                         core::Tracker::Create(options, nullptr));
  core::PoleCollector poles(w, h, core::PoleCollectorOptions{});
  const std::map<int, std::vector<core::MotRow>> by_frame = core::GroupByFrame(seq.detections);
  common::Progress bar(absl::StrCat("calibrate ", seq.info.name), last_frame, progress);
  cv::Mat image;
  CalibrateRun run;
  for (int f = 1; f <= last_frame; ++f) {
    core::FrameInput in;
    in.frame_index = f;
    in.timestamp_s = (f - 1) / seq.info.frame_rate;
    auto it = by_frame.find(f);
    if (it != by_frame.end()) {
      for (const core::MotRow& r : it->second) in.detections.push_back({r.box, r.conf, r.class_id});
    }
    const cv::Mat* frame_image = nullptr;
    if (use_frames) {
      MOANA_RETURN_IF_ERROR(ReadFrame(seq, f, &image));
      if (image.cols != w || image.rows != h) {
        return absl::InvalidArgumentError(absl::StrCat(core::FramePath(seq, f), ": ", image.cols,
                                                       "x", image.rows,
                                                       ", not seqinfo.ini's ", w, "x", h));
      }
      frame_image = &image;
    }
    absl::StatusOr<core::StepResult> step = tracker->Step(in);
    if (!step.ok()) {
      return absl::Status(step.status().code(),
                          absl::StrCat(seq.dir, " frame ", f, ": ", step.status().message()));
    }
    std::vector<int64_t> ids;
    for (const core::DetectionOutcome& o : step->detections) ids.push_back(o.track_id);
    poles.Add(f, frame_image, in.detections, ids);
    ++run.frames;
    bar.Advance();
  }
  bar.Finish();
  run.poles = static_cast<int64_t>(poles.samples().size());
  core::SelfCalibrationOptions calibration;
  calibration.person_height_m = person_height_m;
  absl::StatusOr<core::SelfCalibrationResult> r =
      core::SelfCalibrateFromPoles(poles.samples(), w, h, calibration);
  if (!r.ok()) {
    return absl::Status(r.status().code(), absl::StrCat("from ", run.poles, " poles of ",
                                                        run.frames, " frames: ",
                                                        r.status().message()));
  }
  if (r->camera == nullptr) return absl::InternalError("the calibration gave no camera");
  run.result = *std::move(r);
  return run;
}

int RunCalibrateCommand(int argc, const char* const* argv) {
  common::Args args;
  absl::Status st = args.Parse(argc, argv, {"no-frames", "quiet", "help"});
  if (args.GetBool("help") || (st.ok() && args.positionals().size() != 1)) {
    std::fprintf(stderr,
                 "usage: moana calibrate SEQ_DIR -o CAMERA.txt [--det FILE] [--no-frames]\n"
                 "                       [--seconds S] [--person-height M] [--quiet]\n"
                 "  self-calibrates the camera from people seen as vertical poles and writes\n"
                 "  it as 'moana-camera v1' text (for --calib or OpenStream.calibration)\n"
                 "  --det FILE          detections instead of SEQ_DIR/det/det.txt\n"
                 "  --no-frames         boxes only (no foreground axes: the focal length then\n"
                 "                      comes from the field-of-view prior)\n"
                 "  --seconds S         use the first S seconds only (default: all frames)\n"
                 "  --person-height M   assumed mean person height, the metric scale (1.7)\n"
                 "  --quiet             no progress display\n");
    return args.GetBool("help") ? 0 : 2;
  }
  std::string output, det_file;
  double seconds = 0, person_height = 1.7;
  bool no_frames = false, quiet = false;
  if (st.ok()) {
    output = args.GetString("output", "");
    det_file = args.GetString("det", "");
    no_frames = args.GetBool("no-frames");
    quiet = args.GetBool("quiet");
    absl::StatusOr<double> s = args.GetDouble("seconds", 0);
    absl::StatusOr<double> ph = args.GetDouble("person-height", 1.7);
    if (!s.ok()) st = s.status();
    else if (!ph.ok()) st = ph.status();
    else {
      seconds = *s;
      person_height = *ph;
    }
  }
  if (st.ok()) st = args.CheckAllUsed();
  if (st.ok() && output.empty()) st = absl::InvalidArgumentError("missing -o CAMERA.txt");
  if (st.ok() && !(seconds >= 0 && std::isfinite(seconds))) {
    st = absl::InvalidArgumentError(absl::StrCat("flag --seconds: ", seconds, " must be >= 0"));
  }
  if (st.ok() && !(person_height > 0.5 && person_height < 2.5)) {
    st = absl::InvalidArgumentError(
        absl::StrCat("flag --person-height: ", person_height, " m is not in (0.5, 2.5)"));
  }
  absl::StatusOr<core::Sequence> seq =
      st.ok() ? LoadSequenceWithDetections(args.positionals()[0], det_file)
              : absl::StatusOr<core::Sequence>(st);
  if (!seq.ok()) {
    std::fprintf(stderr, "moana calibrate: %s\n", std::string(seq.status().message()).c_str());
    return 2;
  }
  bool use_frames = !no_frames;
  if (use_frames && !seq->has_images) {
    std::fprintf(stderr, "moana calibrate: %s has no img1/: boxes only\n", seq->dir.c_str());
    use_frames = false;
  }
  absl::StatusOr<CalibrateRun> run =
      CalibrateSequence(*seq, seconds, use_frames, person_height, !quiet);
  if (!run.ok()) {
    std::fprintf(stderr, "moana calibrate: %s: no camera: %s\n", seq->info.name.c_str(),
                 std::string(run.status().message()).c_str());
    return 1;
  }
  const core::SelfCalibrationResult& r = run->result;
  {
    std::ofstream out(output, std::ios::binary | std::ios::trunc);
    out << r.camera->Serialize();
    out.close();
    if (!out) {
      std::fprintf(stderr, "moana calibrate: cannot write %s\n", output.c_str());
      return 1;
    }
  }
  std::printf("camera of %s from %lld poles (%d with a measured lean) in %d frames%s:\n",
              seq->info.name.c_str(), static_cast<long long>(run->poles), r.num_lean_poles,
              run->frames, use_frames ? "" : ", boxes only");
  std::printf("  focal length   %s%s\n", WithSd(r.focal_px, r.focal_sd_px, 1, "px").c_str(),
              r.focal_from_prior ? ", decided by the field-of-view prior"
                                 : "");
  std::printf("  tilt           %s\n",
              WithSd(r.tilt_rad * kRadToDeg, r.tilt_sd_rad * kRadToDeg, 2, "deg").c_str());
  std::printf("  roll           %s\n",
              WithSd(r.roll_rad * kRadToDeg, r.roll_sd_rad * kRadToDeg, 2, "deg").c_str());
  std::printf("  camera height  %s (person height %.2f m assumed)\n",
              WithSd(r.camera_height_m, r.camera_height_sd_m, 3, "m").c_str(), person_height);
  std::printf("  inliers        %d of %d usable poles, median |residual| %.3f\n",
              r.num_inliers, r.num_boxes, r.median_abs_residual);
  std::printf("  focal_from_prior %s\n", r.focal_from_prior ? "true" : "false");
  std::printf("wrote %s (moana-camera v1)\n", output.c_str());
  return 0;
}

}  // namespace moana::cli
