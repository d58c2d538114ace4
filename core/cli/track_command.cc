#include "core/cli/track_command.h"

#include <sys/stat.h>

#include <algorithm>
#include <limits>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <optional>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "core/appearance/crops.h"
#include "core/cli/calibrate_command.h"
#include "core/common/logging.h"
#include "core/common/progress.h"
#include "core/common/status_macros.h"
#include "core/geometry/self_calibration.h"
#include "core/tracker/tracker_options.h"
#include "opencv2/imgcodecs.hpp"

namespace moana::cli {
namespace {

namespace fs = std::filesystem;

using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

// The help of one table field: "  --tau-p X   association distance ... (0, 100]; paper 2, tuned 1.5".
std::string FieldHelp(const core::OptionField& f) {
  std::string meta = f.words.empty() ? (f.type == core::OptionType::kDouble ? "X" : "N")
                                     : absl::StrJoin(f.words, "|");
  std::string line = absl::StrCat("  --", f.flag, " ", meta);
  line.resize(std::max<size_t>(line.size() + 1, 27), ' ');
  auto shown = [&f](const core::OptionValue& v) {
    // Readable (6 digits) in the help; the options text keeps every digit.
    if (f.type == core::OptionType::kDouble) return absl::StrCat(std::get<double>(v));
    return core::FormatOptionValue(f, v);
  };
  std::string defaults = f.paper == f.tuned
                             ? absl::StrCat("default ", shown(f.paper))
                             : absl::StrCat("paper ", shown(f.paper), ", tuned ", shown(f.tuned));
  if (f.words.empty()) absl::StrAppend(&defaults, "; in ", f.bounds.ToString());
  return absl::StrCat(line, f.help, " (", defaults, ")\n");
}

}  // namespace

std::string TrackerFlagsHelp() {
  std::string help =
      "  --profile P      tuned (default: our values, see BENCHMARKS.md) | paper (the paper's\n"
      "                   values); the flags below override it\n"
      "  --mode M         full (default) | motion (motion-only: no appearance) | baseline\n"
      "                   | no-cross | no-reid | no-adaptive | no-spatial | rpt\n"
      "  --features F     comma list of rgb, lbp, grad (default rgb,lbp)\n"
      "  --hist           histogram representation instead of pixel templates\n"
      "  --tau-f T        feature distance threshold tau_f of every group (default 30)\n"
      "One flag per option (a flag given wins over --mode, --features, --hist, --tau-f):\n";
  for (const core::OptionField& f : core::TrackerOptionFields()) {
    if (*f.flag != '\0') help += FieldHelp(f);
  }
  return help;
}

absl::Status ApplyTrackerFlags(common::Args& args, core::TrackerOptions& o) {
  const std::string profile = args.GetString("profile", "");
  if (profile.empty()) {
    // Keep the caller's starting point (TrackerOptions::Tuned() in our tools).
  } else if (profile == "tuned") {
    o = core::TrackerOptions::Tuned();
  } else if (profile == "paper") {
    o = core::TrackerOptions();
  } else {
    return absl::InvalidArgumentError(
        absl::StrCat("flag --profile: '", profile, "' is not tuned or paper"));
  }
  const std::string mode = args.GetString("mode", "full");
  if (mode == "full") {
  } else if (mode == "motion" || mode == "baseline") {
    o.use_appearance = false;
  } else if (mode == "no-cross") {
    o.cross_matching = false;
  } else if (mode == "no-reid") {
    o.reidentification = false;
  } else if (mode == "no-adaptive") {
    o.appearance.adaptive_update = false;
  } else if (mode == "no-spatial") {
    o.appearance.spatial_weighting = false;
  } else if (mode == "rpt") {
    o.appearance.raw_pixel_template = true;
  } else {
    return absl::InvalidArgumentError(absl::StrCat("flag --mode: unknown mode '", mode, "'"));
  }
  if (args.Has("features")) {
    o.appearance.use_rgb = o.appearance.use_lbp = o.appearance.use_gradient = false;
    for (absl::string_view f : absl::StrSplit(args.GetString("features", ""), ',')) {
      if (f == "rgb") o.appearance.use_rgb = true;
      else if (f == "lbp") o.appearance.use_lbp = true;
      else if (f == "grad") o.appearance.use_gradient = true;
      else return absl::InvalidArgumentError(absl::StrCat("flag --features: unknown feature '", std::string(f), "'"));
    }
  }
  if (args.GetBool("hist")) {
    o.appearance.representation = core::AppearanceOptions::Representation::kHistogram;
  }
  if (args.Has("tau-f")) {
    MOANA_ASSIGN_OR_RETURN(double tau_f, args.GetDouble("tau-f", o.appearance.tau_color));
    o.appearance.tau_color = o.appearance.tau_lbp = o.appearance.tau_gradient = tau_f;
  }
  // One flag per table field, checked against the field's bounds here so
  // that the error names the flag.
  for (const core::OptionField& f : core::TrackerOptionFields()) {
    if (*f.flag == '\0' || !args.Has(f.flag)) continue;
    const std::string text = args.GetString(f.flag, "");
    absl::StatusOr<core::OptionValue> v = core::ParseOptionValue(f, text);
    if (!v.ok()) {
      return absl::InvalidArgumentError(absl::StrCat("flag --", f.flag, ": ", v.status().message()));
    }
    absl::Status st = core::CheckOptionBounds(f, *v, "");
    if (!st.ok()) return absl::InvalidArgumentError(absl::StrCat("flag --", f.flag, ": ", st.message()));
    f.set(o, *v);
  }
  return absl::OkStatus();
}

absl::StatusOr<std::shared_ptr<const core::Camera>> ChooseCamera(const core::Sequence& seq,
                                                                 const std::string& calib_flag,
                                                                 std::string* how) {
  if (calib_flag == "none") {
    *how = "none (2D mode, --calib none)";
    return std::shared_ptr<const core::Camera>();
  }
  if (calib_flag == "online") {
    *how = "none: self-calibrated online by the tracker (--calib online)";
    return std::shared_ptr<const core::Camera>();
  }
  std::string path = calib_flag;
  if (path.empty()) {
    const fs::path dir = fs::path(seq.dir) / "calib";
    std::error_code ec;
    if (fs::is_directory(dir, ec)) {
      std::vector<std::string> files;
      for (const auto& e : fs::directory_iterator(dir, ec)) {
        if (e.is_regular_file()) files.push_back(e.path().string());
      }
      std::sort(files.begin(), files.end());
      if (files.size() == 1) path = files[0];
    }
  }
  if (!path.empty() && path != "det" && path != "self") {
    MOANA_ASSIGN_OR_RETURN(std::unique_ptr<core::Camera> cam, core::LoadCamera(path));
    *how = absl::StrCat("file ", path, " (", cam->Describe(), ")");
    return std::shared_ptr<const core::Camera>(std::move(cam));
  }
  std::vector<Eigen::Vector2d> px, world;
  for (const core::MotRow& r : seq.detections) {
    if (r.world_x && r.world_y) {
      px.emplace_back(r.box.foot_x(), r.box.foot_y());
      world.emplace_back(*r.world_x, *r.world_y);
    }
  }
  if (px.size() >= 8 && path != "self") {
    MOANA_ASSIGN_OR_RETURN(std::unique_ptr<core::Camera> cam,
                           core::FitCameraFromGroundPoints(px, world, seq.info.im_width,
                                                           seq.info.im_height));
    *how = absl::StrCat("ground homography fitted to ", px.size(),
                        " world points of det.txt (", cam->Describe(), ")");
    return std::shared_ptr<const core::Camera>(std::move(cam));
  }
  if (path == "det") {
    return absl::InvalidArgumentError(
        absl::StrCat("--calib det: ", seq.dir, "/det/det.txt has no world columns"));
  }
  // Self-calibration (paper section III, refs [28], [29]) from the first 30
  // seconds, as `moana calibrate` does it: people as vertical poles of an
  // average height, their lean from the frames' foreground (which fixes the
  // focal length), the confident half of the boxes by their own scores (no
  // detector's scale assumed). The world frame is then the camera's own
  // (origin below it), not the benchmark's. Frames that cannot be read make
  // it fall back to the boxes alone.
  constexpr double kSelfCalibrationS = 30.0;
  absl::StatusOr<CalibrateRun> self =
      CalibrateSequence(seq, kSelfCalibrationS, seq.has_images, 1.7, /*progress=*/false);
  if (!self.ok() && seq.has_images &&
      self.status().code() != absl::StatusCode::kFailedPrecondition) {
    self = CalibrateSequence(seq, kSelfCalibrationS, false, 1.7, /*progress=*/false);
  }
  if (self.ok()) {
    const core::SelfCalibrationResult& r = self->result;
    *how = absl::StrCat("self-calibrated from ", self->poles, " poles of ", self->frames,
                        " frames (", r.camera->Describe(),
                        r.focal_from_prior ? "; focal length from the prior" : "",
                        "; world frame is the camera's own)");
    return std::shared_ptr<const core::Camera>(std::move(self->result.camera));
  }
  // Refused: the data does not determine a metric camera (a camera at head
  // height, one depth only, ...). By default the tracker still gets the
  // camera that best explains the boxes under the field-of-view prior, as a
  // perspective model for association only: on such scenes it tracks better
  // than the 2D mode (TUD-Stadtmitte/FRCNN: MOTA 76.9 against 73.6,
  // BENCHMARKS.md section 9). Its ground coordinates are not metres, and
  // the message says so; the camera check still applies.
  if (path.empty() && self.status().code() == absl::StatusCode::kFailedPrecondition) {
    std::vector<core::Box> boxes;
    std::vector<double> scores;
    for (const core::MotRow& r : seq.detections) {
      if ((r.frame - 1) / seq.info.frame_rate <= kSelfCalibrationS) scores.push_back(r.conf);
    }
    if (!scores.empty()) {
      std::nth_element(scores.begin(), scores.begin() + scores.size() / 2, scores.end());
      const double median = scores[scores.size() / 2];
      for (const core::MotRow& r : seq.detections) {
        if ((r.frame - 1) / seq.info.frame_rate <= kSelfCalibrationS && r.conf >= median) {
          boxes.push_back(r.box);
        }
      }
    }
    core::SelfCalibrationOptions perspective;
    perspective.min_depth_spread = 0;
    perspective.min_height_over_person = 0;
    perspective.max_tilt_deg = 90;
    perspective.max_relative_sd = std::numeric_limits<double>::infinity();
    perspective.bootstrap_runs = 0;
    absl::StatusOr<std::unique_ptr<core::Camera>> model =
        core::SelfCalibrate(boxes, seq.info.im_width, seq.info.im_height, perspective);
    if (model.ok()) {
      *how = absl::StrCat("self-calibration refused (", self.status().message(),
                          "); tracking with a perspective model fitted to ", boxes.size(),
                          " boxes instead (", (*model)->Describe(),
                          "; focal length from the prior; its ground coordinates are NOT metres)");
      return std::shared_ptr<const core::Camera>(*std::move(model));
    }
  }
  if (path == "self") {
    return absl::Status(self.status().code(),
                        absl::StrCat("--calib self: ", self.status().message()));
  }
  *how = absl::StrCat("none (2D mode: no calibration file, no world columns in det.txt, "
                      "self-calibration failed: ", self.status().message(), ")");
  return std::shared_ptr<const core::Camera>();
}

absl::Status ReadFrame(const core::Sequence& seq, int frame, cv::Mat* image, int reduce_factor) {
  const std::string path = core::FramePath(seq, frame);
  try {
    *image = cv::imread(path, core::ReducedDecodeFlag(reduce_factor));
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": cannot decode: ", e.what()));
  }
  if (image->empty()) {
    return absl::NotFoundError(absl::StrCat(path, ": missing or unreadable frame ", frame));
  }
  return absl::OkStatus();
}

absl::StatusOr<core::Sequence> LoadSequenceWithDetections(const std::string& dir,
                                                          const std::string& det_file) {
  MOANA_ASSIGN_OR_RETURN(core::Sequence seq, core::LoadSequence(dir));
  if (!det_file.empty()) {
    MOANA_ASSIGN_OR_RETURN(seq.detections, core::ReadMotFile(det_file,
                                                             core::MotFileKind::kDetections,
                                                             seq.info.seq_length));
  }
  return seq;
}

std::vector<core::MotRow> PointsToRows(std::vector<core::TrackPoint> points, bool with_ground) {
  std::sort(points.begin(), points.end(), [](const core::TrackPoint& a, const core::TrackPoint& b) {
    return a.frame_index != b.frame_index ? a.frame_index < b.frame_index : a.track_id < b.track_id;
  });
  std::vector<core::MotRow> rows;
  rows.reserve(points.size());
  for (const core::TrackPoint& p : points) {
    core::MotRow row;
    row.frame = static_cast<int>(p.frame_index);
    row.id = static_cast<int>(p.track_id);
    row.box = p.box;
    row.conf = p.confidence;
    if (with_ground) {
      row.world_x = p.ground_m.x();
      row.world_y = p.ground_m.y();
      row.world_z = 0.0;
    }
    rows.push_back(row);
  }
  return rows;
}

absl::StatusOr<OfflineRun> TrackFrames(const core::Sequence& seq,
                                       const core::TrackerOptions& options,
                                       std::shared_ptr<const core::Camera> camera,
                                       const FrameSource& frames, bool progress,
                                       const FrameMode& mode) {
  // The image size the stream declares, as a client's OpenStream does.
  core::TrackerOptions with_size = options;
  if (with_size.image_width == 0 && with_size.image_height == 0) {
    with_size.image_width = std::max(seq.info.im_width, 0);
    with_size.image_height = std::max(seq.info.im_height, 0);
  }
  MOANA_ASSIGN_OR_RETURN(std::unique_ptr<core::Tracker> tracker,
                         core::Tracker::Create(with_size, camera));
  const bool reduced = mode.reduced_decode_max_factor > 1;
  const bool crops = (mode.crops || reduced) && frames && options.use_appearance;
  const cv::Size frame_size(seq.info.im_width, seq.info.im_height);
  if (crops && (frame_size.width <= 0 || frame_size.height <= 0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        seq.dir, ": crops and reduced decoding need imWidth and imHeight in seqinfo.ini"));
  }
  std::optional<core::FeatureExtractor> extractor;
  if (crops) extractor.emplace(options.appearance);
  const std::map<int, std::vector<core::MotRow>> by_frame = core::GroupByFrame(seq.detections);
  OfflineRun run;
  // Points of the steps tracked in 2D, and of those tracked with a camera
  // (all of them but the 2D warm-up of an online self-calibration).
  std::vector<core::TrackPoint> points, points_2d;
  common::Progress bar(absl::StrCat("track ", seq.info.name), seq.info.seq_length, progress);
  for (int f = 1; f <= seq.info.seq_length; ++f) {
    core::FrameInput in;
    in.frame_index = f;
    // Whole microseconds, as the service carries them, so that a replay
    // through the server gives the same bytes.
    in.timestamp_s = static_cast<double>(std::llround((f - 1) * 1e6 / seq.info.frame_rate)) / 1e6;
    auto it = by_frame.find(f);
    if (it != by_frame.end()) {
      for (const core::MotRow& r : it->second) {
        in.detections.push_back({r.box, r.conf, r.class_id});
      }
    }
    if (frames) {
      const auto t0 = Clock::now();
      const int factor = reduced ? core::ReducedDecodeFactor(in.detections, options.appearance,
                                                             mode.reduced_decode_min_ratio,
                                                             mode.reduced_decode_max_factor)
                                 : 1;
      MOANA_ASSIGN_OR_RETURN(in.image, frames(f, factor));
      if (factor > 1) ++run.frames_reduced;
      if (crops && in.image != nullptr) {
        MOANA_ASSIGN_OR_RETURN(in.crops, core::MakeCrops(*extractor, *in.image, in.detections,
                                                         1.0 / factor));
        in.image_size = frame_size;
        in.image = nullptr;
      }
      run.decode_seconds += Seconds(t0, Clock::now());
    }
    const auto t0 = Clock::now();
    absl::StatusOr<core::StepResult> r = tracker->Step(in);
    run.track_seconds += Seconds(t0, Clock::now());
    if (!r.ok()) {
      return absl::Status(r.status().code(),
                          absl::StrCat(seq.dir, " frame ", f, ": ", r.status().message()));
    }
    const core::CameraState state = tracker->camera_status().state;
    std::vector<core::TrackPoint>& to =
        state == core::CameraState::kNone ? points_2d : points;
    to.insert(to.end(), r->points.begin(), r->points.end());
    const core::TrackerStats s = tracker->Stats();
    run.peak_targets =
        std::max(run.peak_targets, s.active_targets + s.lost_targets + s.tentative_targets);
    run.peak_appearance_bytes = std::max(run.peak_appearance_bytes, s.appearance_bytes);
    bar.Advance();
  }
  run.stats = tracker->Stats();
  run.camera = tracker->camera_status();
  run.self_calibration = tracker->self_calibration();
  tracker->Finish();
  bar.Finish();
  run.frames = seq.info.seq_length;
  // After a dropped camera the points are 2D: no ground columns at all.
  const bool metric = run.camera.state == core::CameraState::kInUse ||
                      run.camera.state == core::CameraState::kChecking;
  run.rows = PointsToRows(std::move(points), metric);
  if (!points_2d.empty()) {
    // The 2D warm-up has no ground columns.
    std::vector<core::MotRow> rows_2d = PointsToRows(std::move(points_2d), false);
    run.rows.insert(run.rows.end(), rows_2d.begin(), rows_2d.end());
    std::stable_sort(run.rows.begin(), run.rows.end(),
                     [](const core::MotRow& a, const core::MotRow& b) {
                       return a.frame != b.frame ? a.frame < b.frame : a.id < b.id;
                     });
  }
  return run;
}

absl::StatusOr<OfflineRun> TrackSequence(const core::Sequence& seq,
                                         const core::TrackerOptions& options,
                                         std::shared_ptr<const core::Camera> camera,
                                         bool use_images, bool progress,
                                         const FrameMode& mode) {
  cv::Mat image;
  FrameSource source;
  if (use_images) {
    source = [&seq, &image](int f, int factor) -> absl::StatusOr<const cv::Mat*> {
      MOANA_RETURN_IF_ERROR(ReadFrame(seq, f, &image, factor));
      return &image;
    };
  }
  return TrackFrames(seq, options, std::move(camera), source, progress, mode);
}

namespace {

// --reduced-decode F (1, 2, 4, 8) and --reduced-decode-min-ratio R, as the
// server's flags of the same names.
absl::Status ParseReducedDecodeFlags(common::Args& args, FrameMode* mode) {
  MOANA_ASSIGN_OR_RETURN(const int64_t factor, args.GetInt("reduced-decode", 1));
  if (factor != 1 && factor != 2 && factor != 4 && factor != 8) {
    return absl::InvalidArgumentError(
        absl::StrCat("flag --reduced-decode: ", factor, " is not 1, 2, 4 or 8"));
  }
  MOANA_ASSIGN_OR_RETURN(const double ratio, args.GetDouble("reduced-decode-min-ratio", 1.0));
  if (!(ratio > 0 && ratio <= 16)) {
    return absl::InvalidArgumentError(
        absl::StrCat("flag --reduced-decode-min-ratio: ", ratio, " is not in (0, 16]"));
  }
  mode->reduced_decode_max_factor = static_cast<int>(factor);
  mode->reduced_decode_min_ratio = ratio;
  return absl::OkStatus();
}

}  // namespace

int RunTrackCommand(int argc, const char* const* argv) {
  common::Args args;
  absl::Status st = args.Parse(argc, argv, {"hist", "no-images", "crops", "quiet", "help"});
  if (args.GetBool("help") || (st.ok() && args.positionals().size() != 1)) {
    std::fprintf(stderr,
                 "usage: moana track SEQ_DIR -o RESULT.txt [--calib FILE|det|self|online|none] [--det FILE] [options]\n"
                 "  --calib          camera: a file; det (fit to det.txt world columns); self\n"
                 "                   (self-calibrate from detections before tracking); online\n"
                 "                   (no camera: the tracker self-calibrates after\n"
                 "                   --self-calibration-s, as a service stream does); none (2D,\n"
                 "                   no self-calibration). Default: the file in SEQ/calib/, else\n"
                 "                   det, else self, else none\n"
                 "  --det FILE       detections to track instead of SEQ_DIR/det/det.txt\n"
                 "  --no-images      motion-only from det.txt alone (automatic without img1/)\n"
                 "  --crops          crops mode: the tracker gets each detection's template\n"
                 "                   patch, not the frame (as moana-client replay --crops)\n"
                 "  --reduced-decode F  decode at 1/2, 1/4 (F = 2, 4: the largest power of two\n"
                 "                   up to F) where every box still fills the template, as\n"
                 "                   moana-server --reduced-decode F (default 1: off)\n"
                 "  --reduced-decode-min-ratio R  a box at 1/f must span R x the template\n"
                 "                   (default 1)\n"
                 "  --quiet          no progress display\n%s",
                 TrackerFlagsHelp().c_str());
    return args.GetBool("help") ? 0 : 2;
  }
  core::TrackerOptions options = core::TrackerOptions::Tuned();
  std::string calib, output, det_file;
  bool no_images = false, quiet = false;
  FrameMode mode;
  if (st.ok()) st = ApplyTrackerFlags(args, options);
  if (st.ok()) {
    calib = args.GetString("calib", "");
    det_file = args.GetString("det", "");
    output = args.GetString("output", "");
    no_images = args.GetBool("no-images");
    mode.crops = args.GetBool("crops");
    st = ParseReducedDecodeFlags(args, &mode);
  }
  if (st.ok()) {
    quiet = args.GetBool("quiet");
    st = args.CheckAllUsed();
  }
  if (st.ok() && output.empty()) st = absl::InvalidArgumentError("missing -o RESULT.txt");
  absl::StatusOr<core::Sequence> seq =
      st.ok() ? LoadSequenceWithDetections(args.positionals()[0], det_file)
              : absl::StatusOr<core::Sequence>(st);
  if (!seq.ok()) {
    std::fprintf(stderr, "moana track: %s\n", std::string(seq.status().message()).c_str());
    return 2;
  }
  options.frame_rate_hz = seq->info.frame_rate;
  options.image_width = seq->info.im_width;
  options.image_height = seq->info.im_height;
  if (calib == "none") options.self_calibrate = false;
  if (calib == "online") options.self_calibrate = true;
  std::string how;
  absl::StatusOr<std::shared_ptr<const core::Camera>> camera = ChooseCamera(*seq, calib, &how);
  if (!camera.ok()) {
    std::fprintf(stderr, "moana track: %s\n", std::string(camera.status().message()).c_str());
    return 2;
  }
  bool use_images = options.use_appearance && !no_images;
  if (use_images && !seq->has_images) {
    std::fprintf(stderr, "moana track: %s has no img1/: running motion-only\n", seq->dir.c_str());
    use_images = false;
    options.use_appearance = false;
  }
  if (!use_images) options.use_appearance = false;
  std::fprintf(stderr, "moana track: %s, %d frames at %g fps, camera: %s, mode: %s\n",
               seq->info.name.c_str(), seq->info.seq_length, seq->info.frame_rate, how.c_str(),
               options.use_appearance ? (mode.crops ? "appearance, crops" : "appearance")
                                      : "motion-only");
  absl::StatusOr<OfflineRun> run = TrackSequence(*seq, options, *camera, use_images, !quiet, mode);
  if (!run.ok()) {
    std::fprintf(stderr, "moana track: %s\n", std::string(run.status().message()).c_str());
    return 1;
  }
  st = core::WriteMotFile(output, run->rows);
  if (!st.ok()) {
    std::fprintf(stderr, "moana track: %s\n", std::string(st.message()).c_str());
    return 1;
  }
  if (run->camera.state == core::CameraState::kDropped) {
    std::fprintf(stderr,
                 "moana track: WARNING: the camera was dropped at frame %lld and the rest "
                 "tracked in 2D (no ground columns written): %s\n",
                 static_cast<long long>(run->camera.dropped_at_frame),
                 run->camera.reason.c_str());
  } else if (!run->camera.reason.empty()) {
    std::fprintf(stderr, "moana track: %s\n", run->camera.reason.c_str());
  }
  const core::SelfCalibrationStatus& cal = run->self_calibration;
  if (cal.state != core::SelfCalibrationState::kOff) {
    std::fprintf(stderr, "moana track: online self-calibration %s: %s\n",
                 core::SelfCalibrationStateName(cal.state),
                 cal.reason.empty() ? "no attempt yet (the sequence is shorter than the warm-up)"
                                    : cal.reason.c_str());
  }
  if (run->camera.moving) {
    std::fprintf(stderr,
                 "moana track: the frames show a moving camera: tracked in 2D with its image "
                 "motion compensated\n");
  }
  const std::string warning = core::QuietStreamWarning(run->stats);
  if (!warning.empty()) {
    std::fprintf(stderr, "moana track: WARNING: %s\n", warning.c_str());
  }
  std::fprintf(stderr,
               "moana track: wrote %zu rows (%lld tracks) to %s; tracker %.1f fps (%.3f s), "
               "image decoding %.3f s%s\n",
               run->rows.size(), static_cast<long long>(run->stats.confirmed_total),
               output.c_str(), run->frames / std::max(run->track_seconds, 1e-9),
               run->track_seconds, run->decode_seconds,
               mode.reduced_decode_max_factor > 1
                   ? absl::StrCat(" (", run->frames_reduced, " frames at reduced scale)").c_str()
                   : (mode.crops ? " (crops mode)" : ""));
  return 0;
}

}  // namespace moana::cli
