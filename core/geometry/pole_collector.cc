#include "core/geometry/pole_collector.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/common/byte_io.h"
#include "opencv2/core.hpp"
#include "opencv2/imgproc.hpp"
#include "opencv2/video/background_segm.hpp"

namespace moana::core {
namespace {

constexpr char kMagic[4] = {'M', 'P', 'O', 'L'};
constexpr uint16_t kVersion = 1;
// MOG2 marks shadows with this value and foreground with 255.
constexpr uint8_t kForeground = 255;
constexpr uint8_t kShadow = 127;
// The window around a box reaches this share of its width beyond each side;
// the bottom kFeetShare of it is where cast shadows lie.
constexpr double kSideMargin = 0.25;
constexpr double kFeetShare = 0.2;

bool FiniteBox(const Box& b) {
  return std::isfinite(b.left) && std::isfinite(b.top) && std::isfinite(b.width) &&
         std::isfinite(b.height) && b.width > 0 && b.height > 0;
}

// Whether no other box of the frame covers more than `max_share` of `i`'s
// area (the others enlarged by `margin` of their size).
bool Unoccluded(const std::vector<Detection>& dets, size_t i, double margin, double max_share) {
  const Box& a = dets[i].box;
  for (size_t j = 0; j < dets.size(); ++j) {
    if (j == i || !FiniteBox(dets[j].box)) continue;
    const Box& o = dets[j].box;
    const Box grown{o.left - margin * o.width, o.top - margin * o.height, o.width * (1 + 2 * margin),
                    o.height * (1 + 2 * margin)};
    if (IntersectionArea(a, grown) > max_share * a.area()) return false;
  }
  return true;
}

}  // namespace

// The background model and its work buffers. Frames wider than kWorkWidth
// are halved first (the axis needs tens of pixels, not all of them).
struct PoleCollector::Foreground {
  static constexpr int kWorkWidth = 1000;
  cv::Ptr<cv::BackgroundSubtractorMOG2> model;
  cv::Mat work, mask;
  double scale = 1;  // work pixels per image pixel
  int64_t frames = 0;

  Foreground() {
    model = cv::createBackgroundSubtractorMOG2(/*history=*/300, /*varThreshold=*/16,
                                               /*detectShadows=*/true);
  }

  // Updates the model with `image` and leaves its foreground in `mask`.
  void Update(const cv::Mat& image) {
    if (image.cols > kWorkWidth) {
      scale = 0.5;
      cv::resize(image, work, cv::Size(), 0.5, 0.5, cv::INTER_AREA);
      model->apply(work, mask);
    } else {
      scale = 1;
      model->apply(image, mask);
    }
    ++frames;
  }

  // The principal axis of the foreground inside `box` as a pole (image
  // pixels); false when the blob does not look like one upright person.
  bool Axis(const Box& box, Eigen::Vector2d* head, Eigen::Vector2d* foot) const {
    // The box widened on both sides: a leaning person's head sits near one
    // side of the detector's box, which often cuts it there.
    const double margin = kSideMargin * box.width;
    const int x0 = std::max(0, static_cast<int>(std::floor((box.left - margin) * scale)));
    const int y0 = std::max(0, static_cast<int>(std::floor(box.top * scale)));
    const int x1 = std::min(mask.cols, static_cast<int>(std::ceil((box.right() + margin) * scale)));
    const int y1 = std::min(mask.rows, static_cast<int>(std::ceil(box.bottom() * scale)));
    if (x1 - x0 < 6 || y1 - y0 < 12) return false;
    const cv::Mat roi = mask(cv::Rect(x0, y0, x1 - x0, y1 - y0));
    // The body's centre in each row: the median column of its pixels.
    // Walking legs and swinging arms are symmetric about it, and stray
    // foreground pixels move a median little, where they would pull the
    // blob's second moments towards the box's own (vertical) axis. MOG2's
    // "shadow" label is body above the feet (dark clothes over a brighter
    // background get it) and only a cast shadow near them.
    const int shadow_rows_from = static_cast<int>((1 - kFeetShare) * roi.rows);
    std::vector<double> rows, centres;
    std::vector<int> columns;
    int fg_total = 0, first_row = -1, last_row = -1, touching = 0;
    for (int r = 0; r < roi.rows; ++r) {
      const uint8_t* row = roi.ptr<uint8_t>(r);
      const bool shadow_is_body = r < shadow_rows_from;
      columns.clear();
      for (int c = 0; c < roi.cols; ++c) {
        if (row[c] == kForeground || (shadow_is_body && row[c] == kShadow)) columns.push_back(c);
      }
      fg_total += static_cast<int>(columns.size());
      if (static_cast<int>(columns.size()) < std::max(2, roi.cols / 10)) continue;
      if (first_row < 0) first_row = r;
      last_row = r;
      touching += columns.front() == 0 || columns.back() == roi.cols - 1;
      rows.push_back(r + 0.5);
      centres.push_back(columns[columns.size() / 2] + 0.5);
    }
    // A body running into the widened window's sides is cut (by the image,
    // or merged with something beside it): its centre line is not its axis.
    if (touching > 0.1 * static_cast<double>(rows.size())) return false;
    const double fill = fg_total / (box.area() * scale * scale);
    if (fill < 0.25 || fill > 0.9 || rows.size() < 0.6 * roi.rows) return false;
    // Line x = a + b (y - y_mean) by least squares, then again without the
    // rows farther than 2.5 robust sigmas from it.
    double a = 0, b = 0;
    std::vector<bool> keep(rows.size(), true);
    for (int pass = 0; pass < 2; ++pass) {
      double n = 0, sy = 0, sx = 0;
      for (size_t i = 0; i < rows.size(); ++i) {
        if (keep[i]) n += 1, sy += rows[i], sx += centres[i];
      }
      if (n < 8) return false;
      const double my = sy / n, mx = sx / n;
      double syy = 0, sxy = 0;
      for (size_t i = 0; i < rows.size(); ++i) {
        if (!keep[i]) continue;
        syy += (rows[i] - my) * (rows[i] - my);
        sxy += (rows[i] - my) * (centres[i] - mx);
      }
      if (!(syy > 0)) return false;
      b = sxy / syy;
      a = mx - b * my;
      std::vector<double> dev;
      for (size_t i = 0; i < rows.size(); ++i) dev.push_back(std::abs(centres[i] - a - b * rows[i]));
      std::vector<double> sorted = dev;
      std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
      const double tol = std::max(1.0, 2.5 * 1.4826 * sorted[sorted.size() / 2]);
      for (size_t i = 0; i < rows.size(); ++i) keep[i] = dev[i] <= tol;
    }
    if (std::abs(b) > std::tan(40 * 3.14159265358979323846 / 180)) return false;
    const double top = first_row, bottom = last_row + 1.0;
    const Eigen::Vector2d h = Eigen::Vector2d(x0 + a + b * top, y0 + top) / scale;
    const Eigen::Vector2d f = Eigen::Vector2d(x0 + a + b * bottom, y0 + bottom) / scale;
    // The blob must span most of the box: a half person gives a short axis.
    const double len = (f - h).norm();
    if (len < 0.8 * box.height || len > 1.1 * box.height) return false;
    *head = h;
    *foot = f;
    return true;
  }
};

absl::Status PoleCollectorOptions::Validate() const {
  if (warmup_frames < 0) return absl::InvalidArgumentError("warmup_frames must be >= 0");
  if (!(max_covered_share >= 0 && max_covered_share < 1)) {
    return absl::InvalidArgumentError("max_covered_share must be in [0, 1)");
  }
  if (!(occlusion_margin >= 0 && occlusion_margin <= 1)) {
    return absl::InvalidArgumentError("occlusion_margin must be in [0, 1]");
  }
  if (!(border_px >= 0) || !(min_height_px > 0)) {
    return absl::InvalidArgumentError("need border_px >= 0 and min_height_px > 0");
  }
  if (max_samples < 1) return absl::InvalidArgumentError("max_samples must be >= 1");
  return absl::OkStatus();
}

PoleCollector::PoleCollector(int image_width, int image_height, const PoleCollectorOptions& options)
    : width_(image_width), height_(image_height), options_(options) {
  if (!options_.Validate().ok()) options_ = PoleCollectorOptions{};
}

PoleCollector::~PoleCollector() = default;

void PoleCollector::Add(int64_t frame_index, const cv::Mat* image,
                        const std::vector<Detection>& detections,
                        const std::vector<int64_t>& track_ids) {
  ++frames_seen_;
  const bool frame_ok = options_.use_frames && image != nullptr && !image->empty() &&
                        image->type() == CV_8UC3 && image->cols == width_ && image->rows == height_;
  if (frame_ok) {
    if (!foreground_) foreground_ = std::make_unique<Foreground>();
    try {
      foreground_->Update(*image);
    } catch (const cv::Exception&) {
      foreground_.reset();
    }
  }
  const bool blobs = frame_ok && foreground_ && foreground_->frames > options_.warmup_frames;
  for (size_t i = 0; i < detections.size(); ++i) {
    if (static_cast<int>(samples_.size()) >= options_.max_samples) return;
    const Detection& d = detections[i];
    const Box& b = d.box;
    if (!FiniteBox(b) || !std::isfinite(d.score) || b.height < options_.min_height_px) continue;
    if (b.left < options_.border_px || b.top < options_.border_px ||
        b.right() > width_ - options_.border_px || b.bottom() > height_ - options_.border_px) {
      continue;
    }
    if (!Unoccluded(detections, i, options_.occlusion_margin, options_.max_covered_share)) continue;
    PoleSample s;
    s.box = b;
    s.score = d.score;
    s.frame_index = frame_index;
    s.track_id = i < track_ids.size() ? track_ids[i] : 0;
    s.head = Eigen::Vector2d(b.head_x(), b.head_y());
    s.foot = Eigen::Vector2d(b.foot_x(), b.foot_y());
    if (blobs) s.from_foreground = foreground_->Axis(b, &s.head, &s.foot);
    samples_.push_back(s);
  }
}

std::string PoleCollector::Save() const {
  common::ByteWriter w;
  w.Raw(kMagic, 4);
  w.U16(kVersion);
  w.U32(static_cast<uint32_t>(width_));
  w.U32(static_cast<uint32_t>(height_));
  w.I64(frames_seen_);
  w.U32(static_cast<uint32_t>(samples_.size()));
  for (const PoleSample& s : samples_) {
    w.F64(s.head.x()), w.F64(s.head.y()), w.F64(s.foot.x()), w.F64(s.foot.y());
    w.F64(s.score), w.I64(s.frame_index), w.I64(s.track_id), w.U8(s.from_foreground ? 1 : 0);
    w.F64(s.box.left), w.F64(s.box.top), w.F64(s.box.width), w.F64(s.box.height);
  }
  return std::move(w.bytes());
}

absl::Status PoleCollector::Load(absl::string_view saved) {
  common::ByteReader r(saved);
  const char* magic = r.Raw(4);
  if (magic == nullptr || std::string(magic, 4) != std::string(kMagic, 4)) {
    return absl::InvalidArgumentError("pole collector state: not a pole collector state");
  }
  const uint16_t version = r.U16();
  if (r.ok() && version != kVersion) {
    return absl::InvalidArgumentError(absl::StrCat("pole collector state: version ", version,
                                                   " is not supported (", kVersion, " is)"));
  }
  const int w = static_cast<int>(r.U32()), h = static_cast<int>(r.U32());
  const int64_t frames = r.I64();
  const uint32_t n = r.U32();
  if (!r.ok()) return absl::InvalidArgumentError("pole collector state: truncated header");
  if (w != width_ || h != height_) {
    return absl::InvalidArgumentError(absl::StrCat("pole collector state: image size ", w, "x", h,
                                                   ", collector is ", width_, "x", height_));
  }
  // 11 fields of 8 bytes and one of 1 per sample.
  if (n > r.remaining() / 89) return absl::InvalidArgumentError("pole collector state: truncated samples");
  std::vector<PoleSample> samples(n);
  for (PoleSample& s : samples) {
    s.head.x() = r.F64(), s.head.y() = r.F64(), s.foot.x() = r.F64(), s.foot.y() = r.F64();
    s.score = r.F64(), s.frame_index = r.I64(), s.track_id = r.I64(), s.from_foreground = r.U8() != 0;
    s.box.left = r.F64(), s.box.top = r.F64(), s.box.width = r.F64(), s.box.height = r.F64();
  }
  if (!r.ok() || r.remaining() != 0) {
    return absl::InvalidArgumentError("pole collector state: truncated or trailing bytes");
  }
  samples_ = std::move(samples);
  frames_seen_ = frames;
  foreground_.reset();
  return absl::OkStatus();
}

}  // namespace moana::core
