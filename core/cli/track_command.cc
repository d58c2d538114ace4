#include "core/cli/track_command.h"

#include <sys/stat.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "core/common/logging.h"
#include "core/common/progress.h"
#include "core/common/status_macros.h"
#include "core/geometry/self_calibration.h"
#include "opencv2/imgcodecs.hpp"

namespace moana::cli {
namespace {

namespace fs = std::filesystem;

using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

}  // namespace

std::string TrackerFlagsHelp() {
 return "  --profile P      tuned (default: our values, see BENCHMARKS.md) | paper (the paper's\n"
         "                   tau_P 2 m, tau_s 0.30, eq. 10 over d x n); flags below override\n"
         "  --mode M         full (default) | motion (motion-only: no appearance) | baseline\n"
         "                   | no-cross | no-reid | no-adaptive | no-spatial | rpt\n"
         "  --features F     comma list of rgb, lbp, grad (default rgb,lbp)\n"
         "  --hist           histogram representation instead of pixel templates\n"
         "  --tau-p M        association distance tau_P in metres (2.0)\n"
         "  --tau-s S        re-identification threshold tau_s (0.30)\n"
         "  --tau-f T        feature distance threshold tau_f for all groups (30)\n"
         "  --n-seconds S    appearance memory n in seconds (3)\n"
         "  --eta-d X        depth step eta_D (1/30)   --c-d X  constant c_D (1)\n"
         "  --min-score-q Q  ignore detections below this quantile of the stream's recent\n"
         "                   scores (any detector's scale; 0 = off)\n"
         "  --birth-score-q Q only detections at or above this quantile start targets\n"
         "  --score-window N recent scores the quantiles are taken over (1000)\n"
         "  --min-score X    absolute limit on top of the quantile, in the detector's own\n"
         "                   scale (default: no limit)\n"
         "  --birth-score X  absolute birth limit on top of the quantile (default: no limit)\n"
         "  --stages S       one | two: weak boxes (below the birth limit) matched only to\n"
         "                   the targets the strong ones left\n"
         "  --camera-motion C on (default: a moving camera is found from the frames, then\n"
         "                   tracked in 2D with its image motion compensated) | off\n"
         "  --camera-check C on (default: a camera whose measurements of the first\n"
         "                   detections are not people's is dropped for 2D) | off\n"
         "  --confirm K      observations before a new target is confirmed (3)\n"
         "  --max-lost S     seconds a lost target waits for re-identification (6)\n"
         "  --visibility V   serious-occlusion threshold on visible fraction (0.5)\n"
         "  --reid-min-gap S floor of the time term of eq. 12 (1.0)\n"
         "  --reid-max-gap S ceiling of the time term of eq. 12 (none)\n"
"  --pos-sigma M    ground-position measurement noise at w_D = 1, metres (0.15)\n"
         "  --pixel-noise F  camera noise model: box-edge pixel noise as a fraction of the\n"
         "                   box height, pushed through the camera (tuned 0.05; paper 0 = off)\n"
         "  --gate G         euclid (paper) | camera (tuned): association distances shaped\n"
         "                   by the camera noise (stretched along the line of sight)\n"
         "  --filter-noise N iso (default: --pos-sigma x w_D) | camera: association Kalman\n"
         "                   measurement noise\n"
         "  --ground-out O   kf (paper: association filter) | camera (tuned): written ground\n"
         "                   X, Y from a second filter fed the camera noise\n"
         "  --accel-sigma A  Kalman acceleration noise, m/s^2 (1.5)\n"
         "  --nms IOU        drop detections overlapping a better one by more (1 = off)\n"
         "  --occlusion P    lose (paper: occluded targets wait for re-id) | coast\n"
         "  --coast S        seconds a missed target stays active before it is lost (0)\n"
         "  --seed N         random seed of the appearance updates (1)\n";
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
  MOANA_ASSIGN_OR_RETURN(o.tau_p_m, args.GetDouble("tau-p", o.tau_p_m));
  MOANA_ASSIGN_OR_RETURN(o.tau_s, args.GetDouble("tau-s", o.tau_s));
  if (args.Has("tau-f")) {
    MOANA_ASSIGN_OR_RETURN(double tau_f, args.GetDouble("tau-f", o.appearance.tau_color));
    o.appearance.tau_color = o.appearance.tau_lbp = o.appearance.tau_gradient = tau_f;
  }
  MOANA_ASSIGN_OR_RETURN(o.appearance_seconds, args.GetDouble("n-seconds", o.appearance_seconds));
  MOANA_ASSIGN_OR_RETURN(o.eta_d, args.GetDouble("eta-d", o.eta_d));
  MOANA_ASSIGN_OR_RETURN(o.c_d, args.GetDouble("c-d", o.c_d));
  MOANA_ASSIGN_OR_RETURN(o.min_score, args.GetDouble("min-score", o.min_score));
  MOANA_ASSIGN_OR_RETURN(o.birth_min_score, args.GetDouble("birth-score", o.birth_min_score));
  MOANA_ASSIGN_OR_RETURN(o.min_score_quantile, args.GetDouble("min-score-q", o.min_score_quantile));
  MOANA_ASSIGN_OR_RETURN(o.birth_score_quantile,
                         args.GetDouble("birth-score-q", o.birth_score_quantile));
  MOANA_ASSIGN_OR_RETURN(int64_t window, args.GetInt("score-window", o.score_window));
  if (window < 1 || window > 1000000) {
    return absl::InvalidArgumentError(
        absl::StrCat("flag --score-window: ", window, " is not in [1, 1000000]"));
  }
  o.score_window = static_cast<int>(window);
  MOANA_ASSIGN_OR_RETURN(int64_t confirm, args.GetInt("confirm", o.confirm_hits));
  o.confirm_hits = static_cast<int>(confirm);
  MOANA_ASSIGN_OR_RETURN(o.max_lost_s, args.GetDouble("max-lost", o.max_lost_s));
  MOANA_ASSIGN_OR_RETURN(o.visibility_threshold, args.GetDouble("visibility", o.visibility_threshold));
  MOANA_ASSIGN_OR_RETURN(o.reid_min_gap_s, args.GetDouble("reid-min-gap", o.reid_min_gap_s));
  MOANA_ASSIGN_OR_RETURN(o.reid_max_gap_s, args.GetDouble("reid-max-gap", o.reid_max_gap_s));
  MOANA_ASSIGN_OR_RETURN(o.nms_iou, args.GetDouble("nms", o.nms_iou));
  MOANA_ASSIGN_OR_RETURN(o.position_sigma_m, args.GetDouble("pos-sigma", o.position_sigma_m));
  MOANA_ASSIGN_OR_RETURN(o.pixel_noise_frac, args.GetDouble("pixel-noise", o.pixel_noise_frac));
  // Two-valued choices as words, so that a flag can turn a profile's
  // setting off as well as on.
  struct Choice {
    const char* flag;
    const char* off;
    const char* on;
    bool* value;
  };
  for (const Choice& c : {Choice{"gate", "euclid", "camera", &o.anisotropic_gate},
                          Choice{"filter-noise", "iso", "camera", &o.camera_noise_filter},
                          Choice{"ground-out", "kf", "camera", &o.camera_noise_output},
                          Choice{"camera-check", "off", "on", &o.check_camera},
                          Choice{"stages", "one", "two", &o.two_stage_association},
                          Choice{"camera-motion", "off", "on", &o.compensate_camera_motion},
                          Choice{"gate-2d", "fixed", "box", &o.scale_gate_2d}}) {
    if (!args.Has(c.flag)) continue;
    const std::string v = args.GetString(c.flag, "");
    if (v == c.off) {
      *c.value = false;
    } else if (v == c.on) {
      *c.value = true;
    } else {
      return absl::InvalidArgumentError(absl::StrCat("flag --", c.flag, ": '", v, "' is not ",
                                                     c.off, " or ", c.on));
    }
  }
  MOANA_ASSIGN_OR_RETURN(o.kalman.acceleration_sigma,
                         args.GetDouble("accel-sigma", o.kalman.acceleration_sigma));
  MOANA_ASSIGN_OR_RETURN(o.coast_s, args.GetDouble("coast", o.coast_s));
  const std::string occlusion = args.GetString("occlusion", "lose");
  if (occlusion == "lose") {
    o.occlusion_policy = core::TrackerOptions::OcclusionPolicy::kLose;
  } else if (occlusion == "coast") {
    o.occlusion_policy = core::TrackerOptions::OcclusionPolicy::kCoast;
  } else {
    return absl::InvalidArgumentError(
        absl::StrCat("flag --occlusion: '", occlusion, "' is not lose or coast"));
  }
  MOANA_ASSIGN_OR_RETURN(int64_t seed, args.GetInt("seed", static_cast<int64_t>(o.seed)));
  o.seed = static_cast<uint64_t>(seed);
  return absl::OkStatus();
}

absl::StatusOr<std::shared_ptr<const core::Camera>> ChooseCamera(const core::Sequence& seq,
                                                                 const std::string& calib_flag,
                                                                 std::string* how) {
  if (calib_flag == "none") {
    *how = "none (2D mode, --calib none)";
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
  // Self-calibration (paper section III, refs [28], [29]) from the confident
  // detections of the first 30 seconds: people as vertical poles of an
  // average height. The world frame is then the camera's own (origin below
  // it), not the benchmark's.
  // "Confident" is the upper half of those detections' own scores: no
  // detector's scale is assumed.
  std::vector<core::Box> poles;
  const double horizon_s = 30.0;
  std::vector<const core::MotRow*> early;
  for (const core::MotRow& r : seq.detections) {
    if ((r.frame - 1) / seq.info.frame_rate <= horizon_s) early.push_back(&r);
  }
  if (!early.empty()) {
    std::vector<double> scores;
    for (const core::MotRow* r : early) scores.push_back(r->conf);
    std::nth_element(scores.begin(), scores.begin() + scores.size() / 2, scores.end());
    const double median = scores[scores.size() / 2];
    for (const core::MotRow* r : early) {
      if (r->conf >= median) poles.push_back(r->box);
    }
  }
  core::SelfCalibrationOptions self_options;
  absl::StatusOr<std::unique_ptr<core::Camera>> self =
      core::SelfCalibrate(poles, seq.info.im_width, seq.info.im_height, self_options);
  if (self.ok()) {
    *how = absl::StrCat("self-calibrated from ", poles.size(), " confident detections (",
                        (*self)->Describe(), "; world frame is the camera's own)");
    return std::shared_ptr<const core::Camera>(*std::move(self));
  }
  if (path == "self") {
    return absl::Status(self.status().code(),
                        absl::StrCat("--calib self: ", self.status().message()));
  }
  *how = absl::StrCat("none (2D mode: no calibration file, no world columns in det.txt, "
                      "self-calibration failed: ", self.status().message(), ")");
  return std::shared_ptr<const core::Camera>();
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
                                       const FrameSource& frames, bool progress) {
  MOANA_ASSIGN_OR_RETURN(std::unique_ptr<core::Tracker> tracker,
                         core::Tracker::Create(options, camera));
  const std::map<int, std::vector<core::MotRow>> by_frame = core::GroupByFrame(seq.detections);
  OfflineRun run;
  std::vector<core::TrackPoint> points;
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
      MOANA_ASSIGN_OR_RETURN(in.image, frames(f));
      run.decode_seconds += Seconds(t0, Clock::now());
    }
    const auto t0 = Clock::now();
    absl::StatusOr<core::StepResult> r = tracker->Step(in);
    run.track_seconds += Seconds(t0, Clock::now());
    if (!r.ok()) {
      return absl::Status(r.status().code(),
                          absl::StrCat(seq.dir, " frame ", f, ": ", r.status().message()));
    }
    points.insert(points.end(), r->points.begin(), r->points.end());
    const core::TrackerStats s = tracker->Stats();
    run.peak_targets =
        std::max(run.peak_targets, s.active_targets + s.lost_targets + s.tentative_targets);
    run.peak_appearance_bytes = std::max(run.peak_appearance_bytes, s.appearance_bytes);
    bar.Advance();
  }
  run.stats = tracker->Stats();
  run.camera = tracker->camera_status();
  tracker->Finish();
  bar.Finish();
  run.frames = seq.info.seq_length;
  // After a dropped camera the points are 2D: no ground columns at all.
  const bool metric = run.camera.state == core::CameraState::kInUse ||
                      run.camera.state == core::CameraState::kChecking;
  run.rows = PointsToRows(std::move(points), metric);
  return run;
}

absl::StatusOr<OfflineRun> TrackSequence(const core::Sequence& seq,
                                         const core::TrackerOptions& options,
                                         std::shared_ptr<const core::Camera> camera,
                                         bool use_images, bool progress) {
  cv::Mat image;
  FrameSource source;
  if (use_images) {
    source = [&seq, &image](int f) -> absl::StatusOr<const cv::Mat*> {
      const std::string path = core::FramePath(seq, f);
      try {
        image = cv::imread(path, cv::IMREAD_COLOR);
      } catch (const cv::Exception& e) {
        return absl::InvalidArgumentError(absl::StrCat(path, ": cannot decode: ", e.what()));
      }
      if (image.empty()) {
        return absl::NotFoundError(absl::StrCat(path, ": missing or unreadable frame ", f));
      }
      return &image;
    };
  }
  return TrackFrames(seq, options, std::move(camera), source, progress);
}

int RunTrackCommand(int argc, const char* const* argv) {
  common::Args args;
  absl::Status st = args.Parse(argc, argv, {"hist", "no-images", "quiet", "help"});
  if (args.GetBool("help") || (st.ok() && args.positionals().size() != 1)) {
    std::fprintf(stderr,
                 "usage: moana track SEQ_DIR -o RESULT.txt [--calib FILE|det|self|none] [--det FILE] [options]\n"
                 "  --calib          camera: a file; det (fit to det.txt world columns); self\n"
                 "                   (self-calibrate from detections); none (2D). Default: the\n"
                 "                   file in SEQ/calib/, else det, else self, else none\n"
                 "  --det FILE       detections to track instead of SEQ_DIR/det/det.txt\n"
                 "  --no-images      motion-only from det.txt alone (automatic without img1/)\n"
                 "  --quiet          no progress display\n%s",
                 TrackerFlagsHelp().c_str());
    return args.GetBool("help") ? 0 : 2;
  }
  core::TrackerOptions options = core::TrackerOptions::Tuned();
  std::string calib, output, det_file;
  bool no_images = false, quiet = false;
  if (st.ok()) st = ApplyTrackerFlags(args, options);
  if (st.ok()) {
    calib = args.GetString("calib", "");
    det_file = args.GetString("det", "");
    output = args.GetString("output", "");
    no_images = args.GetBool("no-images");
    quiet = args.GetBool("quiet");
    st = args.CheckAllUsed();
  }
  if (st.ok() && output.empty()) st = absl::InvalidArgumentError("missing -o RESULT.txt");
  absl::StatusOr<core::Sequence> seq =
      st.ok() ? core::LoadSequence(args.positionals()[0]) : absl::StatusOr<core::Sequence>(st);
  if (seq.ok() && !det_file.empty()) {
    absl::StatusOr<std::vector<core::MotRow>> dets =
        core::ReadMotFile(det_file, core::MotFileKind::kDetections, seq->info.seq_length);
    if (dets.ok()) {
      seq->detections = *std::move(dets);
    } else {
      seq = dets.status();
    }
  }
  if (!seq.ok()) {
    std::fprintf(stderr, "moana track: %s\n", std::string(seq.status().message()).c_str());
    return 2;
  }
  options.frame_rate_hz = seq->info.frame_rate;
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
               options.use_appearance ? "appearance" : "motion-only");
  absl::StatusOr<OfflineRun> run = TrackSequence(*seq, options, *camera, use_images, !quiet);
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
               "image decoding %.3f s\n",
               run->rows.size(), static_cast<long long>(run->stats.confirmed_total),
               output.c_str(), run->frames / std::max(run->track_seconds, 1e-9),
               run->track_seconds, run->decode_seconds);
  return 0;
}

}  // namespace moana::cli
