#include "core/motion/camera_motion.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <utility>

#include "Eigen/LU"
#include "absl/strings/str_cat.h"
#include "core/common/byte_io.h"
#include "core/common/fnv1a.h"
#include "opencv2/calib3d.hpp"
#include "opencv2/imgproc.hpp"
#include "opencv2/video/tracking.hpp"

namespace moana::core {
namespace {

using common::ByteReader;
using common::ByteWriter;

// ----------------------------------------------------------------- geometry

// The downscaled frame's size for a full-resolution `cols` x `rows` frame.
cv::Size WorkSize(int cols, int rows, int work_width) {
  if (cols <= work_width) return {cols, rows};
  const int h = std::max(1, static_cast<int>(std::lround(static_cast<double>(rows) * work_width / cols)));
  return {work_width, h};
}

// Work -> full-resolution pixel coordinates as cv::resize samples them (pixel
// centres: x_full = (x_work + 0.5) / s - 0.5), as a 3x3 homogeneous matrix.
Eigen::Matrix3d WorkToFull(cv::Size work, int cols, int rows) {
  const double sx = static_cast<double>(work.width) / cols;
  const double sy = static_cast<double>(work.height) / rows;
  Eigen::Matrix3d m = Eigen::Matrix3d::Identity();
  m(0, 0) = 1 / sx;
  m(1, 1) = 1 / sy;
  m(0, 2) = 0.5 / sx - 0.5;
  m(1, 2) = 0.5 / sy - 0.5;
  return m;
}

// Standard deviation every work frame is scaled to (grey levels): a typical
// scene's, leaving room below saturation.
constexpr double kGreyContrast = 40;

// ------------------------------------------------------------ serialization

constexpr char kMagic[4] = {'M', 'O', 'C', 'M'};
constexpr uint16_t kVersion = 1;

bool Finite(const Box& b) {
  return std::isfinite(b.left) && std::isfinite(b.top) && std::isfinite(b.width) && std::isfinite(b.height);
}

}  // namespace

// ------------------------------------------------------------------ options

absl::Status CameraMotionOptions::Validate() const {
  auto bad = [](absl::string_view field, absl::string_view range, double value) {
    return absl::InvalidArgumentError(
        absl::StrCat("CameraMotionOptions.", field, " = ", value, " is out of range (want ", range, ")"));
  };
  if (work_width < 32 || work_width > 4096) return bad("work_width", "32..4096", work_width);
  if (probe_every < 1) return bad("probe_every", ">= 1", probe_every);
  if (!(moving_threshold > 0) || !std::isfinite(moving_threshold)) {
    return bad("moving_threshold", "finite, > 0", moving_threshold);
  }
  if (confirm_frames < 0 || confirm_frames > 1000) return bad("confirm_frames", "0..1000", confirm_frames);
  if (max_features < 3 || max_features > 10000) return bad("max_features", "3..10000", max_features);
  if (probe_features < 3 || probe_features > max_features) {
    return bad("probe_features", absl::StrCat("3..max_features (", max_features, ")"), probe_features);
  }
  if (!(feature_quality > 0 && feature_quality < 1)) return bad("feature_quality", "(0, 1)", feature_quality);
  if (!(min_feature_distance_px > 0) || !std::isfinite(min_feature_distance_px)) {
    return bad("min_feature_distance_px", "finite, > 0", min_feature_distance_px);
  }
  if (!(box_margin >= 0) || !std::isfinite(box_margin)) return bad("box_margin", "finite, >= 0", box_margin);
  if (lk_window_px < 5 || lk_window_px > 101 || lk_window_px % 2 == 0) {
    return bad("lk_window_px", "odd, 5..101", lk_window_px);
  }
  if (lk_pyramid_levels < 0 || lk_pyramid_levels > 8) return bad("lk_pyramid_levels", "0..8", lk_pyramid_levels);
  if (!(ransac_threshold_px > 0) || !std::isfinite(ransac_threshold_px)) {
    return bad("ransac_threshold_px", "finite, > 0", ransac_threshold_px);
  }
  if (min_inliers < 3 || min_inliers > probe_features) {
    return bad("min_inliers", absl::StrCat("3..probe_features (", probe_features, ")"), min_inliers);
  }
  return absl::OkStatus();
}

// ---------------------------------------------------------------- estimator

CameraMotionEstimator::CameraMotionEstimator(const CameraMotionOptions& options) : options_(options) {}

absl::Status CameraMotionEstimator::CheckInput(const cv::Mat& bgr, const std::vector<Box>& boxes,
                                               double timestamp_s) const {
  if (absl::Status s = options_.Validate(); !s.ok()) return s;
  if (bgr.empty() || bgr.type() != CV_8UC3) {
    return absl::InvalidArgumentError(absl::StrCat("CameraMotionEstimator::Next: bgr must be a non-empty 8-bit ",
                                                   "3-channel image (got ", bgr.cols, "x", bgr.rows,
                                                   ", type ", bgr.type(), ")"));
  }
  if (state_ != State::kEmpty && (bgr.cols != frame_cols_ || bgr.rows != frame_rows_)) {
    return absl::InvalidArgumentError(absl::StrCat("CameraMotionEstimator::Next: bgr is ", bgr.cols, "x", bgr.rows,
                                                   ", the stream's frames are ", frame_cols_, "x", frame_rows_));
  }
  if (!std::isfinite(timestamp_s)) {
    return absl::InvalidArgumentError(
        absl::StrCat("CameraMotionEstimator::Next: timestamp_s = ", timestamp_s, " is not finite"));
  }
  if (state_ != State::kEmpty && timestamp_s < last_timestamp_s_) {
    return absl::InvalidArgumentError(absl::StrCat("CameraMotionEstimator::Next: timestamp_s = ", timestamp_s,
                                                   " goes back (previous ", last_timestamp_s_, ")"));
  }
  for (size_t i = 0; i < boxes.size(); ++i) {
    if (!Finite(boxes[i])) {
      return absl::InvalidArgumentError(
          absl::StrCat("CameraMotionEstimator::Next: boxes[", i, "] has a non-finite coordinate"));
    }
  }
  return absl::OkStatus();
}

cv::Rect2d CameraMotionEstimator::WorkBox(const Box& b, cv::Size work) const {
  // Box edges are on the pixel grid (types.h), so they scale without the
  // half-pixel shift of pixel centres.
  const double sx = static_cast<double>(work.width) / frame_cols_;
  const double sy = static_cast<double>(work.height) / frame_rows_;
  const double mx = options_.box_margin * b.width, my = options_.box_margin * b.height;
  return {(b.left - mx) * sx, (b.top - my) * sy, (b.width + 2 * mx) * sx, (b.height + 2 * my) * sy};
}

void CameraMotionEstimator::Prepare(const cv::Mat& bgr, double timestamp_s, int64_t frame_index, Kept& into) {
  into.timestamp_s = timestamp_s;
  into.frame_index = frame_index;
  into.corners.clear();
  const cv::Size work = WorkSize(bgr.cols, bgr.rows, options_.work_width);
  // Cost matters here (every probe pays it): OpenCV's INTER_AREA is fast only
  // for integer factors (768 -> 384: 0.07 ms; 768 -> 320: 2 ms here), so the
  // frame is first area-averaged by the largest integer factor that stays at
  // or above the work size, then converted to grey (a fraction of the
  // pixels), then linearly resampled to the work size (a factor under 2:
  // little aliasing).
  const int factor = bgr.cols / work.width;
  const cv::Mat* reduced = &bgr;
  if (factor >= 2) {
    cv::resize(bgr, reduced_, cv::Size(bgr.cols / factor, bgr.rows / factor), 0, 0, cv::INTER_AREA);
    reduced = &reduced_;
  }
  cv::cvtColor(*reduced, reduced_grey_, cv::COLOR_BGR2GRAY);
  const cv::Mat* sized = &reduced_grey_;
  if (reduced_grey_.size() != work) {
    cv::resize(reduced_grey_, sized_grey_, work, 0, 0, cv::INTER_LINEAR);
    sized = &sized_grey_;
  }
  // Lucas-Kanade assumes constant brightness: a light switched on or an
  // auto-exposure step reads as motion (3 px on a 35% step, measured). Giving
  // every frame the same mean and contrast removes global gain and offset.
  cv::Scalar mean, stddev;
  cv::meanStdDev(*sized, mean, stddev);
  const double gain = stddev[0] > 1 ? kGreyContrast / stddev[0] : 1.0;
  sized->convertTo(into.grey, CV_8U, gain, 128 - gain * mean[0]);
  BuildPyramid(into);
}

void CameraMotionEstimator::BuildPyramid(Kept& kept) const {
  if (kept.grey.empty()) {
    kept.pyramid.clear();
    return;
  }
  // Rebuilt into the same Mats: same sizes, so no allocation.
  cv::buildOpticalFlowPyramid(kept.grey, kept.pyramid, cv::Size(options_.lk_window_px, options_.lk_window_px),
                              options_.lk_pyramid_levels, /*withDerivatives=*/true);
}

void CameraMotionEstimator::ChooseCorners(Kept& current, std::vector<cv::Point2f> survivors,
                                          const std::vector<Box>& boxes) const {
  const int wanted = state_ == State::kStatic ? options_.probe_features : options_.max_features;
  const cv::Size work = current.grey.size();
  std::vector<cv::Rect2d> foreground;
  foreground.reserve(boxes.size());
  for (const Box& b : boxes) {
    if (b.width > 0 && b.height > 0) foreground.push_back(WorkBox(b, work));
  }
  auto background = [&](const cv::Point2f& p) {
    if (p.x < 0 || p.y < 0 || p.x > work.width - 1 || p.y > work.height - 1) return false;
    for (const cv::Rect2d& r : foreground) {
      if (r.contains(cv::Point2d(p.x, p.y))) return false;
    }
    return true;
  };
  auto foreground_or_outside = [&](const cv::Point2f& p) { return !background(p); };
  survivors.erase(std::remove_if(survivors.begin(), survivors.end(), foreground_or_outside), survivors.end());
  if (2 * static_cast<int>(survivors.size()) >= wanted) {
    // Survivors keep the detector's order (strongest first).
    if (static_cast<int>(survivors.size()) > wanted) survivors.resize(wanted);
    current.corners = std::move(survivors);
    return;
  }
  cv::Mat mask;
  if (!foreground.empty()) {
    mask = cv::Mat(work, CV_8UC1, cv::Scalar(255));
    const cv::Rect frame(0, 0, work.width, work.height);
    for (const cv::Rect2d& r : foreground) {
      auto lo = [](double v) { return static_cast<int>(std::floor(std::clamp(v, -1.0, 1e6))); };
      auto hi = [](double v) { return static_cast<int>(std::ceil(std::clamp(v, -1.0, 1e6))); };
      const int x0 = lo(r.x), y0 = lo(r.y), x1 = hi(r.x + r.width), y1 = hi(r.y + r.height);
      const cv::Rect cell = cv::Rect(x0, y0, x1 - x0, y1 - y0) & frame;
      if (!cell.empty()) mask(cell).setTo(0);
    }
  }
  cv::goodFeaturesToTrack(current.grey, current.corners, wanted, options_.feature_quality,
                          options_.min_feature_distance_px, mask, /*blockSize=*/3,
                          /*useHarrisDetector=*/false);
}

CameraMotionEstimator::Fit CameraMotionEstimator::Estimate(const Kept& current) const {
  Fit fit;
  if (static_cast<int>(kept_.corners.size()) < options_.min_inliers) return fit;
  std::vector<cv::Point2f> tracked;
  std::vector<uint8_t> status;
  const cv::Size window(options_.lk_window_px, options_.lk_window_px);
  cv::calcOpticalFlowPyrLK(kept_.pyramid, current.pyramid, kept_.corners, tracked, status, cv::noArray(), window,
                           options_.lk_pyramid_levels,
                           cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 0.01));
  std::vector<cv::Point2f> from, to;
  from.reserve(tracked.size());
  to.reserve(tracked.size());
  for (size_t i = 0; i < tracked.size(); ++i) {
    if (!status[i]) continue;
    from.push_back(kept_.corners[i]);
    to.push_back(tracked[i]);
  }
  if (static_cast<int>(from.size()) < options_.min_inliers) return fit;

  std::vector<uint8_t> inlier;
  const cv::Mat m = cv::estimateAffinePartial2D(from, to, inlier, cv::RANSAC, options_.ransac_threshold_px,
                                                /*maxIters=*/2000, /*confidence=*/0.99,
                                                /*refineIters=*/10);
  if (m.empty()) return fit;
  const int inliers = static_cast<int>(std::count(inlier.begin(), inlier.end(), uint8_t{1}));
  if (inliers < options_.min_inliers) return fit;

  // Full-resolution motion: full -> work, the fitted work motion, work -> full.
  Eigen::Matrix3d work_motion = Eigen::Matrix3d::Identity();
  for (int r = 0; r < 2; ++r) {
    for (int c = 0; c < 3; ++c) work_motion(r, c) = m.at<double>(r, c);
  }
  const Eigen::Matrix3d to_full = WorkToFull(current.grey.size(), frame_cols_, frame_rows_);
  const Eigen::Matrix3d full_motion = to_full * work_motion * to_full.inverse();
  fit.affine = full_motion.topRows<2>();

  std::vector<double> displacement;
  displacement.reserve(inliers);
  fit.inlier_corners.reserve(inliers);
  for (size_t i = 0; i < from.size(); ++i) {
    if (!inlier[i]) continue;
    const Eigen::Vector3d p = to_full * Eigen::Vector3d(from[i].x, from[i].y, 1);
    displacement.push_back((fit.affine * p - p.head<2>()).norm());
    fit.inlier_corners.push_back(to[i]);
  }
  // Upper median for an even count: one element, no averaging, exact.
  auto mid = displacement.begin() + displacement.size() / 2;
  std::nth_element(displacement.begin(), mid, displacement.end());
  fit.ok = true;
  fit.inliers = inliers;
  fit.displacement_px = *mid;
  return fit;
}

void CameraMotionEstimator::Decide(const Fit& fit, bool followable, double dt_s) {
  const double diagonal_px = std::hypot(static_cast<double>(frame_cols_), static_cast<double>(frame_rows_));
  // A repeated timestamp gives no speed: it neither raises nor clears a doubt.
  const bool timed = dt_s > 0;
  const bool fast = fit.ok && timed && fit.displacement_px / diagonal_px / dt_s > options_.moving_threshold;
  switch (state_) {
    case State::kStatic:
      if (fast) {
        confirmations_ = 0;
        state_ = options_.confirm_frames == 0 ? State::kMoving : State::kSuspect;
      } else if (!fit.ok && followable) {
        // The corners were there but the flow lost them: over a whole probe
        // interval a fast pan moves the background beyond the pyramid's
        // reach (about 45 work px). One frame's motion is within it, so the
        // per-frame estimates of the suspect state can measure it.
        confirmations_ = 0;
        state_ = State::kSuspect;
      }
      break;
    case State::kSuspect:
      if (fit.ok && !timed) break;
      if (fast && ++confirmations_ >= options_.confirm_frames) {
        state_ = State::kMoving;
      } else if (!fast) {
        state_ = State::kStatic;
        confirmations_ = 0;
      }
      break;
    case State::kEmpty:
    case State::kMoving:
      break;
  }
}

absl::StatusOr<FrameMotion> CameraMotionEstimator::Next(const cv::Mat& bgr, const std::vector<Box>& boxes,
                                                        double timestamp_s) {
  if (absl::Status s = CheckInput(bgr, boxes, timestamp_s); !s.ok()) return s;
  FrameMotion out;
  if (state_ == State::kEmpty) {
    // Set the frame size first (WorkBox reads it); undone if OpenCV fails.
    frame_cols_ = bgr.cols;
    frame_rows_ = bgr.rows;
    state_ = State::kStatic;
    try {
      Prepare(bgr, timestamp_s, 0, spare_);
      ChooseCorners(spare_, {}, boxes);
      std::swap(kept_, spare_);
    } catch (const cv::Exception& e) {
      frame_cols_ = frame_rows_ = 0;
      state_ = State::kEmpty;
      return absl::InternalError(absl::StrCat("CameraMotionEstimator::Next: OpenCV: ", e.what()));
    }
    frame_index_ = 0;
    last_timestamp_s_ = timestamp_s;
    return out;
  }

  const int64_t index = frame_index_ + 1;
  const int64_t span = index - kept_.frame_index;
  if (state_ == State::kStatic && span < options_.probe_every) {
    frame_index_ = index;
    last_timestamp_s_ = timestamp_s;
    return out;  // the static camera's common case: no image work at all
  }

  Kept& current = spare_;
  Fit fit;
  try {
    Prepare(bgr, timestamp_s, index, current);
    fit = Estimate(current);
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("CameraMotionEstimator::Next: OpenCV: ", e.what()));
  }
  out.span_frames = static_cast<int>(span);
  if (fit.ok) {
    out.inliers = fit.inliers;
    out.displacement_px = fit.displacement_px;
    if (span == 1) {
      out.estimated = true;
      out.affine = fit.affine;
    }
  }
  // Decide first: the new state sets how many corners the next estimate wants.
  const State state_before = state_;
  const int confirmations_before = confirmations_;
  const bool followable = static_cast<int>(kept_.corners.size()) >= options_.min_inliers;
  Decide(fit, followable, timestamp_s - kept_.timestamp_s);
  try {
    ChooseCorners(current, std::move(fit.inlier_corners), boxes);
  } catch (const cv::Exception& e) {
    state_ = state_before;
    confirmations_ = confirmations_before;
    return absl::InternalError(absl::StrCat("CameraMotionEstimator::Next: OpenCV: ", e.what()));
  }
  std::swap(kept_, spare_);
  frame_index_ = index;
  last_timestamp_s_ = timestamp_s;
  return out;
}

// ------------------------------------------------------------ serialization

// Layout (little-endian): magic "MOCM", u16 version, u8 state, u32
// work_width, u32 frame cols, u32 frame rows, i64 frame index, f64 last
// timestamp, u32 confirmations; the kept frame: i64 frame index, f64
// timestamp, u32 cols, u32 rows, cols x rows grey bytes, u32 corner count,
// count x (f32 x, f32 y); u64 FNV-1a of everything before it.
std::string CameraMotionEstimator::Serialize() const {
  ByteWriter w;
  w.Raw(kMagic, 4);
  w.U16(kVersion);
  w.U8(static_cast<uint8_t>(state_));
  w.U32(static_cast<uint32_t>(options_.work_width));
  w.U32(static_cast<uint32_t>(frame_cols_));
  w.U32(static_cast<uint32_t>(frame_rows_));
  w.I64(frame_index_);
  w.F64(last_timestamp_s_);
  w.U32(static_cast<uint32_t>(confirmations_));
  w.I64(kept_.frame_index);
  w.F64(kept_.timestamp_s);
  w.U32(static_cast<uint32_t>(kept_.grey.cols));
  w.U32(static_cast<uint32_t>(kept_.grey.rows));
  for (int r = 0; r < kept_.grey.rows; ++r) w.Raw(kept_.grey.ptr(r), kept_.grey.cols);
  w.U32(static_cast<uint32_t>(kept_.corners.size()));
  for (const cv::Point2f& p : kept_.corners) {
    w.F32(p.x);
    w.F32(p.y);
  }
  const uint64_t checksum = common::Fnv1a64(w.bytes());
  for (int i = 0; i < 8; ++i) w.U8(static_cast<uint8_t>((checksum >> (8 * i)) & 0xFF));
  return std::move(w.bytes());
}

absl::StatusOr<CameraMotionEstimator> CameraMotionEstimator::Deserialize(absl::string_view bytes,
                                                                         const CameraMotionOptions& options) {
  auto bad = [](absl::string_view what) {
    return absl::InvalidArgumentError(absl::StrCat("CameraMotionEstimator::Deserialize: ", what));
  };
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  if (bytes.size() < 4 + 2 + 8) return bad(absl::StrCat("too short (", bytes.size(), " bytes)"));
  if (std::memcmp(bytes.data(), kMagic, 4) != 0) return bad("bad magic (want \"MOCM\")");
  const absl::string_view body = bytes.substr(0, bytes.size() - 8);
  ByteReader tail(bytes.substr(bytes.size() - 8));
  const uint64_t stored_checksum = static_cast<uint64_t>(tail.I64());
  ByteReader r(body);
  r.Raw(4);
  const uint16_t version = r.U16();
  if (version != kVersion) return bad(absl::StrCat("unsupported version ", version, " (want ", kVersion, ")"));
  if (stored_checksum != common::Fnv1a64(body)) return bad("checksum mismatch (truncated or corrupted)");

  CameraMotionEstimator e(options);
  const uint8_t state = r.U8();
  const uint32_t work_width = r.U32();
  const uint32_t cols = r.U32(), rows = r.U32();
  e.frame_index_ = r.I64();
  e.last_timestamp_s_ = r.F64();
  const uint32_t confirmations = r.U32();
  e.kept_.frame_index = r.I64();
  e.kept_.timestamp_s = r.F64();
  const uint32_t grey_cols = r.U32(), grey_rows = r.U32();
  if (!r.ok()) return bad("header truncated");
  if (state > static_cast<uint8_t>(State::kMoving)) return bad(absl::StrCat("unknown state ", state));
  if (work_width != static_cast<uint32_t>(options.work_width)) {
    return bad(absl::StrCat("stored work_width ", work_width, " does not match options.work_width ",
                            options.work_width));
  }
  e.state_ = static_cast<State>(state);
  constexpr uint32_t kMaxSide = 1 << 16;
  if (cols > kMaxSide || rows > kMaxSide || grey_cols > kMaxSide || grey_rows > kMaxSide) {
    return bad("frame size out of range");
  }
  if (e.state_ == State::kEmpty) {
    if (cols != 0 || rows != 0 || grey_cols != 0 || grey_rows != 0) return bad("empty state with a frame");
  } else {
    const cv::Size want = WorkSize(static_cast<int>(cols), static_cast<int>(rows), options.work_width);
    if (cols == 0 || rows == 0 || want != cv::Size(static_cast<int>(grey_cols), static_cast<int>(grey_rows))) {
      return bad(absl::StrCat("kept frame ", grey_cols, "x", grey_rows, " does not match a ", cols, "x", rows,
                              " stream at work_width ", options.work_width));
    }
  }
  if (confirmations > static_cast<uint32_t>(options.confirm_frames)) {
    return bad(absl::StrCat("confirmations ", confirmations, " exceed options.confirm_frames ",
                            options.confirm_frames));
  }
  e.frame_cols_ = static_cast<int>(cols);
  e.frame_rows_ = static_cast<int>(rows);
  e.confirmations_ = static_cast<int>(confirmations);
  const size_t pixels = static_cast<size_t>(grey_cols) * grey_rows;
  const char* grey = r.Raw(pixels);
  const uint32_t corners = r.U32();
  if (!r.ok() || r.remaining() != static_cast<size_t>(corners) * 8) {
    return bad("size does not match the header");
  }
  if (pixels > 0) {
    e.kept_.grey = cv::Mat(static_cast<int>(grey_rows), static_cast<int>(grey_cols), CV_8UC1);
    std::memcpy(e.kept_.grey.data, grey, pixels);
  }
  e.kept_.corners.resize(corners);
  for (cv::Point2f& p : e.kept_.corners) {
    p.x = r.F32();
    p.y = r.F32();
    if (!(p.x >= 0 && p.y >= 0 && p.x <= static_cast<float>(grey_cols) && p.y <= static_cast<float>(grey_rows))) {
      return bad("a corner lies outside the kept frame");
    }
  }
  try {
    e.BuildPyramid(e.kept_);
  } catch (const cv::Exception& ex) {
    return absl::InternalError(absl::StrCat("CameraMotionEstimator::Deserialize: OpenCV: ", ex.what()));
  }
  if (e.state_ != State::kEmpty && (e.kept_.frame_index > e.frame_index_ || e.kept_.frame_index < 0 ||
                                    e.kept_.timestamp_s > e.last_timestamp_s_)) {
    return bad("kept frame is newer than the last frame");
  }
  return e;
}

}  // namespace moana::core
