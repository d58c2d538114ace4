#include "core/appearance/appearance_model.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <map>
#include <memory>
#include <mutex>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/appearance/appearance_kernels.h"
#include "core/common/byte_io.h"
#include "core/common/fnv1a.h"
#include "opencv2/imgproc.hpp"

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace moana::core {
namespace {

namespace ai = appearance_internal;
using Representation = AppearanceOptions::Representation;

constexpr int kColorBins = 8;  // per channel
constexpr int kLbpBins = 16;
constexpr int kGradBins = 16;

int PadUnits(int units) { return (units + ai::kUnitBlock - 1) / ai::kUnitBlock * ai::kUnitBlock; }

// Where each group lives in a feature vector (pixel template) or in the bin
// sequence (histogram).
struct Layout {
  int units = 0;
  int channels = 0;
  int stride = 0;
  int color = -1, lbp = -1, grad = -1;  // channel index (template) or first bin (histogram)
};

Layout MakeLayout(const AppearanceOptions& o) {
  Layout l;
  int next = 0;
  const bool hist = o.representation == Representation::kHistogram;
  if (o.use_rgb) { l.color = next; next += hist ? 3 * kColorBins : 3; }
  if (o.use_lbp) { l.lbp = next; next += hist ? kLbpBins : 1; }
  if (o.use_gradient) { l.grad = next; next += hist ? kGradBins : 2; }
  if (hist) {
    l.units = next;
    l.channels = 1;
  } else {
    l.units = o.template_width * o.template_height;
    l.channels = next;
  }
  l.stride = PadUnits(l.units);
  return l;
}

// d2 < Threshold(tau) <=> d < tau for an integer squared distance d2.
uint32_t Threshold(double tau) {
  return static_cast<uint32_t>(std::ceil(tau * tau));
}

ai::MatchSpec MakeSpec(const AppearanceOptions& o, const Layout& l) {
  ai::MatchSpec s;
  s.color = o.use_rgb ? l.color : -1;
  s.lbp = o.use_lbp ? l.lbp : -1;
  s.grad = o.use_gradient ? l.grad : -1;
  s.color_t = Threshold(o.tau_color);
  s.lbp_t = Threshold(o.tau_lbp);
  s.grad_t = Threshold(o.tau_gradient);
  uint32_t limit = 0;
  while (limit * limit < s.lbp_t) ++limit;
  s.lbp_limit = limit;
  return s;
}


// Gradient magnitude and angle bytes for central differences gx, gy in
// [-255, 255], tabulated once (atan2 per cell would dominate extraction).
const uint16_t* GradientTable() {
  static const std::vector<uint16_t>* table = [] {
    auto* t = new std::vector<uint16_t>(511 * 511);
    for (int gx = -255; gx <= 255; ++gx) {
      for (int gy = -255; gy <= 255; ++gy) {
        const double mag = std::sqrt(static_cast<double>(gx * gx + gy * gy)) / std::sqrt(2.0);
        const int m = std::min(255, static_cast<int>(std::lround(mag)));
        const double ang = std::atan2(static_cast<double>(gy), static_cast<double>(gx));
        const int a = static_cast<int>(std::lround((ang + M_PI) / (2 * M_PI) * 256.0)) & 255;
        (*t)[(gx + 255) * 511 + (gy + 255)] = static_cast<uint16_t>(m | (a << 8));
      }
    }
    return t;
  }();
  return table->data();
}

// Small loops kept apart (and __restrict) so that the compiler vectorises
// them.
void GreyRow(const uint8_t* __restrict r, const uint8_t* __restrict g, const uint8_t* __restrict b,
             uint8_t* __restrict out, int w) {
  int x = 0;
#if defined(__SSE2__)
  const __m128i zero = _mm_setzero_si128();
  const __m128i kr = _mm_set1_epi16(77), kg = _mm_set1_epi16(150), kb = _mm_set1_epi16(29),
                half = _mm_set1_epi16(128);
  auto grey8 = [&](__m128i r16, __m128i g16, __m128i b16) {
    const __m128i sum = _mm_add_epi16(
        _mm_add_epi16(_mm_mullo_epi16(r16, kr), _mm_mullo_epi16(g16, kg)),
        _mm_add_epi16(_mm_mullo_epi16(b16, kb), half));
    return _mm_srli_epi16(sum, 8);
  };
  for (; x + 16 <= w; x += 16) {
    const __m128i r8 = _mm_loadu_si128(reinterpret_cast<const __m128i*>(r + x));
    const __m128i g8 = _mm_loadu_si128(reinterpret_cast<const __m128i*>(g + x));
    const __m128i b8 = _mm_loadu_si128(reinterpret_cast<const __m128i*>(b + x));
    const __m128i lo = grey8(_mm_unpacklo_epi8(r8, zero), _mm_unpacklo_epi8(g8, zero),
                             _mm_unpacklo_epi8(b8, zero));
    const __m128i hi = grey8(_mm_unpackhi_epi8(r8, zero), _mm_unpackhi_epi8(g8, zero),
                             _mm_unpackhi_epi8(b8, zero));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(out + x), _mm_packus_epi16(lo, hi));
  }
#endif
  for (; x < w; ++x) {
    out[x] = static_cast<uint8_t>(static_cast<uint16_t>(77 * r[x] + 150 * g[x] + 29 * b[x] + 128) >> 8);
  }
}

// Adds a 0/1 row into per-column counts; returns the row's sum.
int32_t AccumulateRow(const uint8_t* __restrict row, int32_t* __restrict columns, int w) {
  int32_t sum = 0;
  int x = 0;
#if defined(__SSE2__)
  const __m128i zero = _mm_setzero_si128();
  __m128i acc = zero;
  for (; x + 16 <= w; x += 16) {
    const __m128i v = _mm_loadu_si128(reinterpret_cast<const __m128i*>(row + x));
    acc = _mm_add_epi64(acc, _mm_sad_epu8(v, zero));
    const __m128i lo = _mm_unpacklo_epi8(v, zero), hi = _mm_unpackhi_epi8(v, zero);
    const __m128i parts[4] = {_mm_unpacklo_epi16(lo, zero), _mm_unpackhi_epi16(lo, zero),
                              _mm_unpacklo_epi16(hi, zero), _mm_unpackhi_epi16(hi, zero)};
    for (int i = 0; i < 4; ++i) {
      __m128i* col = reinterpret_cast<__m128i*>(columns + x + 4 * i);
      _mm_storeu_si128(col, _mm_add_epi32(_mm_loadu_si128(col), parts[i]));
    }
  }
  sum = _mm_cvtsi128_si32(acc) + _mm_cvtsi128_si32(_mm_srli_si128(acc, 8));
#endif
  for (; x < w; ++x) {
    sum += row[x];
    columns[x] += row[x];
  }
  return sum;
}

// m[u] = (first ? x : max(m[u], x)) with x = sqrtf(min(d2, 65535)) - tau,
// d2 the squared distance of `n` channels between the planes at o and s.
void GroupExcess(const uint8_t* __restrict o, size_t os, const uint8_t* __restrict s, size_t ss,
                 int n, float tau, bool first, int units, float* __restrict m) {
  for (int u = 0; u < units; ++u) {
    int32_t d2 = 0;
    for (int c = 0; c < n; ++c) {
      const int32_t d = static_cast<int32_t>(o[c * os + u]) - static_cast<int32_t>(s[c * ss + u]);
      d2 += d * d;
    }
    const float x = std::sqrt(static_cast<float>(std::min<int32_t>(d2, 65535))) - tau;
    m[u] = first ? x : std::max(m[u], x);
  }
}

// e[u] = min(e[u], m[u]) where sample k exists (counts[u] > k).
void MinWhereStored(const float* __restrict m, const uint8_t* __restrict counts, int k, int units,
                    float* __restrict e) {
  for (int u = 0; u < units; ++u) {
    e[u] = counts[u] > k ? std::min(e[u], m[u]) : e[u];
  }
}

bool Finite(const Box& b) {
  return std::isfinite(b.left) && std::isfinite(b.top) && std::isfinite(b.width) &&
         std::isfinite(b.height);
}

std::string BoxString(const Box& b) {
  return absl::StrCat("(left=", b.left, ", top=", b.top, ", width=", b.width, ", height=", b.height,
                      ")");
}

// Cells [first, last) of a template axis of `cells` cells whose centres lie in
// the template interval [lo, hi).
std::pair<int, int> CoveredCells(double lo, double hi, int cells) {
  lo = std::clamp(lo, -1.0, cells + 1.0);  // far-away occluders: no int overflow
  hi = std::clamp(hi, -1.0, cells + 1.0);
  const int first = std::clamp(static_cast<int>(std::ceil(lo - 0.5)), 0, cells);
  const int last = std::clamp(static_cast<int>(std::ceil(hi - 0.5)), first, cells);
  return {first, last};
}

// A histogram bin's byte: round(255 * sqrt(part / whole)), 0 when whole is
// 0. The square root (Hellinger scale) spreads the small fractions of a
// many-bin histogram over the byte range, so that tau ~ 30 discriminates.
uint8_t Scaled(uint64_t part, uint64_t whole) {
  if (whole == 0) return 0;
  const double v = 255.0 * std::sqrt(static_cast<double>(part) / static_cast<double>(whole));
  return static_cast<uint8_t>(std::min(255L, std::lround(v)));
}

// Eq. 8's learning rate alpha = G * t(e), t(e) = 1 / (1 + exp(e)), is used
// in fixed point: G and t as round(x * 2^15) (so 1 is exact), their product
// is alpha * 2^30, and a unit learns when 30 random bits r satisfy
// r < alpha * 2^30. All integer, so every kernel path decides the same, and
// 32-bit products, so the per-unit loop vectorises.
constexpr int kFixedBits = 15;
constexpr uint32_t kFixedOne = uint32_t{1} << kFixedBits;

uint32_t ToFixed(double x) {  // x in [0, 1]
  return static_cast<uint32_t>(std::lround(std::clamp(x, 0.0, 1.0) * static_cast<double>(kFixedOne)));
}

double LearnTerm(double e) { return 1.0 / (1.0 + std::exp(e)); }

// t(e) in fixed point for a unit whose min_k max_g (d_g - tau) is e.
uint32_t LearnFixed(float e, bool learn_novel) {
  return ToFixed(LearnTerm(learn_novel ? -static_cast<double>(e) : e));
}

// With one shared tau, e = sqrtf(key) - tau for the integer key of MinKey,
// so t is a function of the key: tabulated once per (tau, direction) for the
// whole process. Past the table's end t rounds to 0 (or, learning novelty,
// to 1) in fixed point, so the last entry stands for every larger key.
struct LearnTable {
  std::vector<uint32_t> t;
  uint32_t at(uint32_t key) const { return t[std::min<size_t>(key, t.size() - 1)]; }
};

const LearnTable* SharedLearnTable(float tau, bool learn_novel) {
  static std::mutex mu;
  static auto* tables = new std::map<std::pair<float, bool>, std::unique_ptr<LearnTable>>();
  std::lock_guard<std::mutex> lock(mu);
  std::unique_ptr<LearnTable>& slot = (*tables)[{tau, learn_novel}];
  if (slot == nullptr) {
    slot = std::make_unique<LearnTable>();
    // exp(12) > 2^17: beyond (tau + 12)^2 the fixed-point t no longer changes.
    const double edge = (static_cast<double>(tau) + 12) * (static_cast<double>(tau) + 12);
    const size_t size = static_cast<size_t>(std::min(65536.0, std::floor(edge) + 1));
    slot->t.resize(size);
    for (size_t key = 0; key < size; ++key) {
      slot->t[key] = LearnFixed(std::sqrt(static_cast<float>(key)) - tau, learn_novel);
    }
  }
  return slot.get();
}

// Whether every enabled group of a pixel-template model has the same tau
// (the paper's setting, or one group); then *tau is it.
bool SharedTau(const AppearanceOptions& o, float* tau) {
  *tau = -1;
  bool shared = true;
  for (const auto& [on, t] : {std::pair{o.use_rgb, o.tau_color}, std::pair{o.use_lbp, o.tau_lbp},
                              std::pair{o.use_gradient, o.tau_gradient}}) {
    if (!on) continue;
    const float f = static_cast<float>(t);
    if (*tau < 0) *tau = f;
    shared = shared && *tau == f;
  }
  return shared && o.representation == AppearanceOptions::Representation::kPixelTemplate;
}

constexpr char kMagic[4] = {'M', 'O', 'A', 'M'};
constexpr uint16_t kVersion = 1;

uint8_t GroupBits(const AppearanceOptions& o) {
  return static_cast<uint8_t>((o.use_rgb ? 1 : 0) | (o.use_lbp ? 2 : 0) | (o.use_gradient ? 4 : 0));
}

}  // namespace

// ------------------------------------------------------------------ options

absl::Status AppearanceOptions::Validate() const {
  auto bad = [](absl::string_view field, absl::string_view range, double value) {
    return absl::InvalidArgumentError(
        absl::StrCat("AppearanceOptions.", field, " must be in ", range, ", got ", value));
  };
  if (template_width < 2 || template_width > 1024) return bad("template_width", "[2, 1024]", template_width);
  if (template_height < 2 || template_height > 1024) return bad("template_height", "[2, 1024]", template_height);
  if (!use_rgb && !use_lbp && !use_gradient) {
    return absl::InvalidArgumentError(
        "AppearanceOptions.use_rgb/use_lbp/use_gradient: at least one feature group must be on");
  }
  if (representation != Representation::kPixelTemplate && representation != Representation::kHistogram) {
    return bad("representation", "{kPixelTemplate, kHistogram}", static_cast<int>(representation));
  }
  if (!(tau_color > 0 && tau_color <= 255)) return bad("tau_color", "(0, 255]", tau_color);
  if (!(tau_lbp > 0 && tau_lbp <= 255)) return bad("tau_lbp", "(0, 255]", tau_lbp);
  if (!(tau_gradient > 0 && tau_gradient <= 255)) return bad("tau_gradient", "(0, 255]", tau_gradient);
  if (samples < 1 || samples > 255) return bad("samples", "[1, 255]", samples);
  return absl::OkStatus();
}

// ------------------------------------------------------------------ extractor

FeatureExtractor::FeatureExtractor(const AppearanceOptions& options) : options_(options) {
  const int w = options_.template_width, h = options_.template_height;
  ellipse_.assign(static_cast<size_t>(w) * h, 0);
  const double ax = 0.5 * w, ay = 0.5 * h;
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const double dx = (x + 0.5 - ax) / ax, dy = (y + 0.5 - ay) / ay;
      if (dx * dx + dy * dy <= 1.0) {
        ellipse_[static_cast<size_t>(y) * w + x] = 1;
        ++ellipse_cells_;
      }
    }
  }
}

// Where a box lies in an image and which template cells its inside-image
// part maps to. Extract and MakeTemplate compute it the same way, so that a
// patch made from one image and the visibility computed from the frame's
// size agree cell for cell.
struct appearance_internal::Footprint {
  bool valid = false;      // false: no inside-image part of at least 2 x 2 px
  int x0 = 0, x1 = 0;      // pixel ROI covering the inside-image part
  int y0 = 0, y1 = 0;
  int tx0 = 0, tx1 = 0;    // the template cells it maps to
  int ty0 = 0, ty1 = 0;
  double sx = 0, sy = 0;   // template cells per pixel
};

// The visible cells of a footprint: the ellipse, inside the image, not
// under an occluder.
struct appearance_internal::Visibility {
  std::vector<uint8_t> visible;  // w * h, 1 for a visible cell
  int cells = 0;
  int64_t sum_x = 0, sum_y = 0;
};

namespace {

ai::Footprint BoxFootprint(const Box& box, int img_cols, int img_rows, int w, int h) {
  ai::Footprint fp;
  if (!(box.width > 0 && box.height > 0) || img_cols <= 0 || img_rows <= 0) return fp;
  const double img_w = img_cols, img_h = img_rows;
  const double cl = std::max(box.left, 0.0), cr = std::min(box.right(), img_w);
  const double ct = std::max(box.top, 0.0), cb = std::min(box.bottom(), img_h);
  if (cr - cl < 2 || cb - ct < 2) return fp;
  fp.x0 = std::clamp(static_cast<int>(std::floor(cl)), 0, img_cols - 1);
  fp.x1 = std::clamp(static_cast<int>(std::ceil(cr)), fp.x0 + 1, img_cols);
  fp.y0 = std::clamp(static_cast<int>(std::floor(ct)), 0, img_rows - 1);
  fp.y1 = std::clamp(static_cast<int>(std::ceil(cb)), fp.y0 + 1, img_rows);
  fp.sx = w / box.width;
  fp.sy = h / box.height;
  fp.tx0 = std::clamp(static_cast<int>(std::lround((fp.x0 - box.left) * fp.sx)), 0, w);
  fp.tx1 = std::clamp(static_cast<int>(std::lround((fp.x1 - box.left) * fp.sx)), fp.tx0, w);
  fp.ty0 = std::clamp(static_cast<int>(std::lround((fp.y0 - box.top) * fp.sy)), 0, h);
  fp.ty1 = std::clamp(static_cast<int>(std::lround((fp.y1 - box.top) * fp.sy)), fp.ty0, h);
  fp.valid = fp.tx1 > fp.tx0 && fp.ty1 > fp.ty0;
  return fp;
}

}  // namespace

absl::Status FeatureExtractor::CheckBoxes(const Box& box, absl::Span<const Box> occluders) const {
  if (!Finite(box)) {
    return absl::InvalidArgumentError(
        absl::StrCat("FeatureExtractor::Extract: box has a non-finite coordinate ", BoxString(box)));
  }
  for (size_t i = 0; i < occluders.size(); ++i) {
    if (!Finite(occluders[i])) {
      return absl::InvalidArgumentError(absl::StrCat("FeatureExtractor::Extract: occluders[", i,
                                                     "] has a non-finite coordinate ",
                                                     BoxString(occluders[i])));
    }
  }
  return absl::OkStatus();
}

void FeatureExtractor::ComputeVisibility(const Box& box, const ai::Footprint& fp,
                                         absl::Span<const Box> occluders,
                                         ai::Visibility* vis) const {
  const int w = options_.template_width, h = options_.template_height;
  const size_t cells = static_cast<size_t>(w) * h;
  std::vector<uint8_t>& visible = vis->visible;
  visible.assign(cells, 0);
  for (int y = fp.ty0; y < fp.ty1; ++y) {
    const size_t row = static_cast<size_t>(y) * w;
    std::memcpy(&visible[row + fp.tx0], &ellipse_[row + fp.tx0], static_cast<size_t>(fp.tx1 - fp.tx0));
  }
  for (const Box& o : occluders) {
    if (!(o.width > 0 && o.height > 0)) continue;
    const auto [ox0, ox1] = CoveredCells((o.left - box.left) * fp.sx, (o.right() - box.left) * fp.sx, w);
    const auto [oy0, oy1] = CoveredCells((o.top - box.top) * fp.sy, (o.bottom() - box.top) * fp.sy, h);
    for (int y = oy0; y < oy1; ++y) {
      std::fill(visible.begin() + static_cast<ptrdiff_t>(y) * w + ox0,
                visible.begin() + static_cast<ptrdiff_t>(y) * w + ox1, uint8_t{0});
    }
  }
  vis->cells = 0;
  vis->sum_x = vis->sum_y = 0;
  std::vector<int32_t> column_cells(w, 0);
  for (int y = 0; y < h; ++y) {
    const uint8_t* row = &visible[static_cast<size_t>(y) * w];
    const int32_t row_cells = AccumulateRow(row, column_cells.data(), w);
    vis->cells += row_cells;
    vis->sum_y += static_cast<int64_t>(row_cells) * y;
  }
  for (int x = 0; x < w; ++x) vis->sum_x += static_cast<int64_t>(column_cells[x]) * x;
}

absl::Status FeatureExtractor::ResizeInto(const cv::Mat& bgr, const Box& box,
                                          const ai::Footprint& fp, cv::Mat* tmpl) const {
  const int w = options_.template_width, h = options_.template_height;
  // Outside-image cells stay black (and masked). A box wholly inside the
  // image covers every cell, so nothing needs clearing first.
  const bool covers_all = fp.tx0 == 0 && fp.ty0 == 0 && fp.tx1 == w && fp.ty1 == h;
  *tmpl = covers_all ? cv::Mat(h, w, CV_8UC3) : cv::Mat(h, w, CV_8UC3, cv::Scalar::all(0));
  try {
    const cv::Mat roi = bgr(cv::Rect(fp.x0, fp.y0, fp.x1 - fp.x0, fp.y1 - fp.y0));
    cv::Mat dst = (*tmpl)(cv::Rect(fp.tx0, fp.ty0, fp.tx1 - fp.tx0, fp.ty1 - fp.ty0));
    const bool shrink = dst.cols <= roi.cols && dst.rows <= roi.rows;
    cv::resize(roi, dst, dst.size(), 0, 0, shrink && options_.area_resize ? cv::INTER_AREA : cv::INTER_LINEAR);
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat("FeatureExtractor::Extract: cv::resize failed for box ",
                                            BoxString(box), ": ", e.what()));
  }
  return absl::OkStatus();
}

absl::StatusOr<Observation> FeatureExtractor::Extract(const cv::Mat& bgr, const Box& box,
                                                      absl::Span<const Box> occluders) const {
  if (bgr.empty() || bgr.type() != CV_8UC3) {
    return absl::InvalidArgumentError(absl::StrCat(
        "FeatureExtractor::Extract: image must be a non-empty CV_8UC3 matrix, got type ", bgr.type(),
        " size ", bgr.cols, "x", bgr.rows));
  }
  if (absl::Status st = CheckBoxes(box, occluders); !st.ok()) return st;
  const ai::Footprint fp =
      BoxFootprint(box, bgr.cols, bgr.rows, options_.template_width, options_.template_height);
  if (!fp.valid) return Observation();
  ai::Visibility vis;
  ComputeVisibility(box, fp, occluders, &vis);
  if (vis.cells == 0) return Observation();
  cv::Mat tmpl;
  if (absl::Status st = ResizeInto(bgr, box, fp, &tmpl); !st.ok()) return st;
  return Features(tmpl, vis);
}

absl::StatusOr<cv::Mat> FeatureExtractor::MakeTemplate(const cv::Mat& bgr, const Box& box,
                                                       double scale) const {
  if (bgr.empty() || bgr.type() != CV_8UC3) {
    return absl::InvalidArgumentError(absl::StrCat(
        "FeatureExtractor::MakeTemplate: image must be a non-empty CV_8UC3 matrix, got type ",
        bgr.type(), " size ", bgr.cols, "x", bgr.rows));
  }
  if (!(scale > 0 && scale <= 1)) {
    return absl::InvalidArgumentError(
        absl::StrCat("FeatureExtractor::MakeTemplate: scale ", scale, " must be in (0, 1]"));
  }
  if (!Finite(box)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "FeatureExtractor::MakeTemplate: box has a non-finite coordinate ", BoxString(box)));
  }
  const Box scaled = scale == 1 ? box
                                : Box{box.left * scale, box.top * scale, box.width * scale,
                                      box.height * scale};
  const int w = options_.template_width, h = options_.template_height;
  const ai::Footprint fp = BoxFootprint(scaled, bgr.cols, bgr.rows, w, h);
  if (!fp.valid) return cv::Mat(h, w, CV_8UC3, cv::Scalar::all(0));
  cv::Mat tmpl;
  if (absl::Status st = ResizeInto(bgr, scaled, fp, &tmpl); !st.ok()) return st;
  return tmpl;
}

absl::StatusOr<Observation> FeatureExtractor::ExtractFromTemplate(
    const cv::Mat& patch, cv::Size image_size, const Box& box,
    absl::Span<const Box> occluders) const {
  const int w = options_.template_width, h = options_.template_height;
  if (patch.type() != CV_8UC3 || patch.cols != w || patch.rows != h) {
    return absl::InvalidArgumentError(absl::StrCat(
        "FeatureExtractor::ExtractFromTemplate: patch must be a ", w, "x", h,
        " CV_8UC3 matrix (the template size), got type ", patch.type(), " size ", patch.cols,
        "x", patch.rows));
  }
  if (image_size.width <= 0 || image_size.height <= 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "FeatureExtractor::ExtractFromTemplate: image size ", image_size.width, "x",
        image_size.height, " must be positive"));
  }
  if (absl::Status st = CheckBoxes(box, occluders); !st.ok()) return st;
  const ai::Footprint fp = BoxFootprint(box, image_size.width, image_size.height, w, h);
  if (!fp.valid) return Observation();
  ai::Visibility vis;
  ComputeVisibility(box, fp, occluders, &vis);
  if (vis.cells == 0) return Observation();
  return Features(patch, vis);
}

absl::StatusOr<Observation> FeatureExtractor::Features(const cv::Mat& tmpl,
                                                       const ai::Visibility& vis) const {
  const int w = options_.template_width, h = options_.template_height;
  const size_t cells = static_cast<size_t>(w) * h;
  const std::vector<uint8_t>& visible = vis.visible;
  const int visible_cells = vis.cells;
  const int64_t sum_x = vis.sum_x, sum_y = vis.sum_y;
  Observation obs;

  // Per-cell features into a scratch planar buffer (template layout).
  const Layout tl = MakeLayout([&] {
    AppearanceOptions o = options_;
    o.representation = Representation::kPixelTemplate;
    return o;
  }());
  std::vector<uint8_t> feat(static_cast<size_t>(tl.channels) * tl.stride, 0);
  // Grey template with a replicated one-cell border, so that the LBP and
  // gradient loops have no border cases.
  const int gw = w + 2;
  std::vector<uint8_t> grey(static_cast<size_t>(gw) * (h + 2));
  {
    // Planar R, G, B (cv::split is vectorised), then grey from the planes.
    std::vector<uint8_t> rgb_scratch;
    uint8_t* planes = nullptr;
    if (tl.color >= 0) {
      planes = &feat[tl.color * tl.stride];
    } else {
      rgb_scratch.resize(3 * cells);
      planes = rgb_scratch.data();
    }
    const size_t pstride = tl.color >= 0 ? static_cast<size_t>(tl.stride) : cells;
    std::vector<cv::Mat> bgr_planes = {cv::Mat(h, w, CV_8UC1, planes + 2 * pstride),
                                       cv::Mat(h, w, CV_8UC1, planes + pstride),
                                       cv::Mat(h, w, CV_8UC1, planes)};
    try {
      cv::split(tmpl, bgr_planes);
    } catch (const cv::Exception& e) {
      return absl::InternalError(absl::StrCat("FeatureExtractor::Extract: cv::split failed: ", e.what()));
    }
    for (int y = 0; y < h; ++y) {
      const uint8_t* r = planes + static_cast<size_t>(y) * w;
      const uint8_t* g = r + pstride;
      const uint8_t* b = g + pstride;
      uint8_t* grow = &grey[static_cast<size_t>(y + 1) * gw + 1];
      GreyRow(r, g, b, grow, w);
      grow[-1] = grow[0];
      grow[w] = grow[w - 1];
    }
  }
  std::copy_n(&grey[gw], gw, &grey[0]);
  std::copy_n(&grey[static_cast<size_t>(h) * gw], gw, &grey[static_cast<size_t>(h + 1) * gw]);
  if (tl.lbp >= 0) {
    for (int y = 0; y < h; ++y) {
      const uint8_t* up = &grey[static_cast<size_t>(y) * gw + 1];
      const uint8_t* mid = up + gw;
      const uint8_t* dn = mid + gw;
      uint8_t* out = &feat[tl.lbp * tl.stride + static_cast<size_t>(y) * w];
      int x = 0;
#if defined(__SSE2__)
      // 16 cells at a time: n >= c <=> max(n, c) == n.
      for (; x + 16 <= w; x += 16) {
        const __m128i c = _mm_loadu_si128(reinterpret_cast<const __m128i*>(mid + x));
        __m128i code = _mm_setzero_si128();
        const uint8_t* nb[8] = {up + x - 1, up + x, up + x + 1, mid + x + 1,
                                dn + x + 1, dn + x, dn + x - 1, mid + x - 1};
        for (int bit = 0; bit < 8; ++bit) {
          const __m128i n = _mm_loadu_si128(reinterpret_cast<const __m128i*>(nb[bit]));
          const __m128i ge = _mm_cmpeq_epi8(_mm_max_epu8(n, c), n);
          code = _mm_or_si128(code, _mm_and_si128(ge, _mm_set1_epi8(static_cast<char>(1 << bit))));
        }
        _mm_storeu_si128(reinterpret_cast<__m128i*>(out + x), code);
      }
#endif
      for (; x < w; ++x) {
        const uint8_t c = mid[x];
        out[x] = static_cast<uint8_t>((up[x - 1] >= c) | ((up[x] >= c) << 1) | ((up[x + 1] >= c) << 2) |
                                      ((mid[x + 1] >= c) << 3) | ((dn[x + 1] >= c) << 4) |
                                      ((dn[x] >= c) << 5) | ((dn[x - 1] >= c) << 6) |
                                      ((mid[x - 1] >= c) << 7));
      }
    }
  }
  if (tl.grad >= 0) {
    const uint16_t* gtab = GradientTable();
    for (int y = 0; y < h; ++y) {
      const uint8_t* up = &grey[static_cast<size_t>(y) * gw + 1];
      const uint8_t* mid = up + gw;
      const uint8_t* dn = mid + gw;
      uint8_t* mag = &feat[tl.grad * tl.stride + static_cast<size_t>(y) * w];
      uint8_t* ang = mag + tl.stride;
      for (int x = 0; x < w; ++x) {
        const int gx = mid[x + 1] - mid[x - 1], gy = dn[x] - up[x];
        const uint16_t t = gtab[(gx + 255) * 511 + (gy + 255)];
        mag[x] = static_cast<uint8_t>(t & 0xFF);
        ang[x] = static_cast<uint8_t>(t >> 8);
      }
    }
  }

  obs.visible_cells_ = visible_cells;
  obs.visible_fraction_ = ellipse_cells_ > 0 ? static_cast<double>(visible_cells) / ellipse_cells_ : 0.0;
  obs.centroid_x_ = static_cast<float>(static_cast<double>(sum_x) / visible_cells);
  obs.centroid_y_ = static_cast<float>(static_cast<double>(sum_y) / visible_cells);

  if (options_.representation == Representation::kPixelTemplate) {
    obs.units_ = tl.units;
    obs.stride_ = tl.stride;
    obs.data_ = std::move(feat);
    obs.mask_.assign(tl.stride, 0);
    uint8_t* __restrict mask = obs.mask_.data();
    const uint8_t* __restrict vis = visible.data();
    size_t u = 0;
#if defined(__SSE2__)
    for (; u + 16 <= cells; u += 16) {  // 1 -> 0xFF
      const __m128i v = _mm_loadu_si128(reinterpret_cast<const __m128i*>(vis + u));
      _mm_storeu_si128(reinterpret_cast<__m128i*>(mask + u), _mm_sub_epi8(_mm_setzero_si128(), v));
    }
#endif
    for (; u < cells; ++u) mask[u] = static_cast<uint8_t>(0 - vis[u]);
    obs.visible_units_ = visible_cells;
    return obs;
  }

  // Histograms over the visible cells.
  const Layout hl = MakeLayout(options_);
  obs.units_ = hl.units;
  obs.stride_ = hl.stride;
  obs.data_.assign(hl.stride, 0);
  obs.mask_.assign(hl.stride, 0);
  std::fill(obs.mask_.begin(), obs.mask_.begin() + hl.units, uint8_t{0xFF});
  obs.visible_units_ = hl.units;
  if (hl.color >= 0) {
    uint32_t hist[3 * kColorBins] = {};
    for (size_t u = 0; u < cells; ++u) {
      if (!visible[u]) continue;
      for (int c = 0; c < 3; ++c) ++hist[c * kColorBins + (feat[(tl.color + c) * tl.stride + u] >> 5)];
    }
    for (int i = 0; i < 3 * kColorBins; ++i) obs.data_[hl.color + i] = Scaled(hist[i], visible_cells);
  }
  if (hl.lbp >= 0) {
    uint32_t hist[kLbpBins] = {};
    for (size_t u = 0; u < cells; ++u) {
      if (visible[u]) ++hist[feat[tl.lbp * tl.stride + u] >> 4];
    }
    for (int i = 0; i < kLbpBins; ++i) obs.data_[hl.lbp + i] = Scaled(hist[i], visible_cells);
  }
  if (hl.grad >= 0) {
    uint64_t hist[kGradBins] = {};
    uint64_t total = 0;
    for (size_t u = 0; u < cells; ++u) {
      if (!visible[u]) continue;
      const int m = feat[tl.grad * tl.stride + u];
      hist[feat[(tl.grad + 1) * tl.stride + u] >> 4] += m;
      total += m;
    }
    for (int i = 0; i < kGradBins; ++i) obs.data_[hl.grad + i] = Scaled(hist[i], total);
  }
  return obs;
}

// ------------------------------------------------------------------ model

AppearanceModel::AppearanceModel(const AppearanceOptions& options) : options_(options) {
  const Layout l = MakeLayout(options_);
  n_ = options_.raw_pixel_template ? 1 : std::clamp(options_.samples, 1, 255);
  units_ = l.units;
  channels_ = l.channels;
  stride_ = l.stride;
  plane_stride_ = static_cast<size_t>(stride_) + 64;
  counts_.assign(stride_, 0);
}

bool AppearanceModel::empty() const { return max_count_ == 0; }

bool AppearanceModel::Compatible(const Observation& obs) const {
  return obs.units_ == units_ && obs.stride_ == stride_ &&
         obs.data_.size() == static_cast<size_t>(channels_) * stride_ &&
         obs.mask_.size() == static_cast<size_t>(stride_);
}

ai::PlanarView AppearanceModel::View(const Observation& obs) const {
  ai::PlanarView v;
  v.obs = obs.data_.data();
  v.obs_stride = static_cast<size_t>(stride_);
  v.mask = obs.mask_.data();
  v.counts = counts_.data();
  v.samples = samples_.data();
  v.plane_stride = plane_stride_;
  v.channels = channels_;
  v.units = units_;
  v.padded_units = stride_;
  v.num_samples = max_count_;
  return v;
}

void AppearanceModel::GrowTo(int samples) {
  const size_t need = static_cast<size_t>(samples) * channels_ * plane_stride_;
  if (samples_.size() < need) samples_.resize(need, 0);
}

double AppearanceModel::Similarity(const Observation& obs) const {
  if (obs.empty() || empty() || !Compatible(obs) || obs.visible_units_ == 0) return 0.0;
  const Layout l = MakeLayout(options_);
  uint64_t matches = 0;
  if (options_.representation == Representation::kPixelTemplate) {
    const ai::PlanarView v = View(obs);
    matches = ai::CountMatches(ai::ActiveKernel(), v, MakeSpec(options_, l));
  } else {
    const ai::MatchSpec s = MakeSpec(options_, l);
    for (int u = 0; u < units_; ++u) {
      const uint32_t t = (l.grad >= 0 && u >= l.grad) ? s.grad_t
                         : (l.lbp >= 0 && u >= l.lbp) ? s.lbp_t
                                                      : s.color_t;
      for (int k = 0; k < counts_[u]; ++k) {
        const int d = obs.data_[u] - samples_[k * plane_stride_ + u];
        matches += static_cast<uint32_t>(d * d) < t;
      }
    }
  }
  double denominator = static_cast<double>(obs.visible_units_) * static_cast<double>(n_);
  if (options_.normalize_by_stored) {
    uint64_t stored = 0;
    if (options_.representation == Representation::kPixelTemplate) {
      const uint8_t* __restrict mask = obs.mask_.data();
      const uint8_t* __restrict counts = counts_.data();
      for (int u = 0; u < units_; ++u) stored += mask[u] & counts[u];  // mask is 0xFF or 0
    } else {
      for (int u = 0; u < units_; ++u) stored += counts_[u];
    }
    denominator = static_cast<double>(stored);
  }
  return denominator > 0 ? static_cast<double>(matches) / denominator : 0.0;
}

void AppearanceModel::Update(const Observation& obs, common::Rng& rng) {
  if (obs.empty() || !Compatible(obs) || obs.visible_units_ == 0) return;
  const uint8_t* mask = obs.mask_.data();
  const size_t ostride = static_cast<size_t>(stride_);
  // Copies unit u of the observation into sample slot k. Raw pointers and
  // sizes by value: byte stores may alias anything, and through members the
  // compiler would reload every pointer and size after each store.
  auto store = [channels = channels_, plane = plane_stride_, ostride, src = obs.data_.data(),
                this](int u, int k) {
    uint8_t* dst = samples_.data() + static_cast<size_t>(k) * channels * plane + u;
    const uint8_t* from = src + u;
    for (int c = 0; c < channels; ++c) dst[c * plane] = from[c * ostride];
  };

  if (options_.raw_pixel_template) {
    GrowTo(1);
    for (int u = 0; u < units_; ++u) {
      if (!mask[u]) continue;
      store(u, 0);
      counts_[u] = 1;
    }
    max_count_ = 1;
    return;
  }

  const Layout l = MakeLayout(options_);
  const bool hist = options_.representation == Representation::kHistogram;
  const bool adaptive = options_.adaptive_update && max_count_ > 0;
  const bool novel = options_.learn_novel;

  // tq[u] = t(e(u)) in fixed point, e(u) = min_k max_g (sqrt(d2_g) - tau_g)
  // in float (sqrt and subtraction are correctly rounded, so every way of
  // computing it agrees). Units with no stored sample, and every unit
  // without the adaptive rate, keep t = 1.
  std::vector<uint32_t> tq(stride_, kFixedOne);
  if (adaptive) {
    const float tc = static_cast<float>(options_.tau_color), tl = static_cast<float>(options_.tau_lbp),
                tg = static_cast<float>(options_.tau_gradient);
    if (hist) {
      for (int u = 0; u < units_; ++u) {
        if (counts_[u] == 0) continue;
        const float tau = (l.grad >= 0 && u >= l.grad) ? tg : (l.lbp >= 0 && u >= l.lbp) ? tl : tc;
        float best = INFINITY;
        for (int k = 0; k < counts_[u]; ++k) {
          const int d = obs.data_[u] - samples_[k * plane_stride_ + u];
          best = std::min(best, std::sqrt(static_cast<float>(d * d)) - tau);
        }
        tq[u] = LearnFixed(best, novel);
      }
    } else {
      // One shared tau (the paper's setting, or a single group): the nearest
      // sample by max_g d2_g gives e exactly, the kernels find its key, and
      // t is a table look-up.
      float tau = 0;
      if (SharedTau(options_, &tau)) {
        // Scratch left uninitialised: MinKey writes every unit.
        const std::unique_ptr<uint16_t[]> key(new uint16_t[stride_]);
        ai::MinKey(ai::ActiveKernel(), View(obs), MakeSpec(options_, l), key.get());
        const LearnTable& table = *SharedLearnTable(tau, novel);
        // The table's data and last index by value: through the vector the
        // compiler reloads both after every store to t.
        const uint32_t* __restrict tab = table.t.data();
        const uint32_t last = static_cast<uint32_t>(table.t.size() - 1);
        const uint8_t* __restrict counts = counts_.data();
        uint32_t* __restrict t = tq.data();
        const uint16_t* __restrict keys = key.get();
        for (int u = 0; u < units_; ++u) {
          t[u] = counts[u] != 0 ? tab[std::min<uint32_t>(keys[u], last)] : kFixedOne;
        }
      } else {
        // Sample-major, unit-inner loops over contiguous planes (the compiler
        // vectorises GroupExcess; sqrtf is exact in SIMD too).
        std::vector<float> e(stride_, INFINITY);
        std::vector<float> m(stride_);
        for (int k = 0; k < max_count_; ++k) {
          const uint8_t* sk = &samples_[static_cast<size_t>(k) * channels_ * plane_stride_];
          bool first = true;
          const std::pair<int, std::pair<int, float>> groups[] = {
              {l.color, {3, tc}}, {l.lbp, {1, tl}}, {l.grad, {2, tg}}};
          for (const auto& [channel, spec] : groups) {
            if (channel < 0) continue;
            GroupExcess(obs.data_.data() + channel * ostride, ostride, sk + channel * plane_stride_,
                        plane_stride_, spec.first, spec.second, first, units_, m.data());
            first = false;
          }
          MinWhereStored(m.data(), counts_.data(), k, units_, e.data());
        }
        for (int u = 0; u < units_; ++u) {
          if (counts_[u] != 0) tq[u] = LearnFixed(e[u], novel);
        }
      }
    }
  }

  // alpha(u) * 2^30 for every unit, 0 where not visible. Eq. 9's Gaussian is
  // separable: G(x, y) = gx[x] * gy[y], in fixed point.
  const int w = options_.template_width, h = options_.template_height;
  const bool spatial = options_.spatial_weighting && !hist;
  // Scratch left uninitialised: every real unit is written below.
  const std::unique_ptr<uint32_t[]> alpha(new uint32_t[stride_]);
  {
    uint32_t* __restrict a = alpha.get();
    const uint32_t* __restrict t = tq.data();
    const uint8_t* __restrict vis = mask;
    if (spatial) {
      const double s2 = 2.0 * (static_cast<double>(w) * w + static_cast<double>(h) * h);
      std::vector<uint32_t> gx(w), gy(h);
      for (int x = 0; x < w; ++x) gx[x] = ToFixed(std::exp(-(x - obs.centroid_x_) * (x - obs.centroid_x_) / s2));
      for (int y = 0; y < h; ++y) gy[y] = ToFixed(std::exp(-(y - obs.centroid_y_) * (y - obs.centroid_y_) / s2));
      ai::LearningRates(ai::ActiveKernel(), gx.data(), gy.data(), w, h, t, vis, a);
    } else {
      for (int u = 0; u < units_; ++u) a[u] = vis[u] ? kFixedOne * t[u] : 0;
    }
  }

  GrowTo(std::min(max_count_ + 1, n_));
  int max_count = max_count_;
  uint8_t* const counts = counts_.data();
  const uint32_t* const a = alpha.get();
  const int n = n_, units = units_;
  // The generator's state in a local copy, written back after the loop: the
  // byte stores below may alias anything, so through the reference it would
  // be reloaded and stored for every draw. Same draws, same order.
  common::Rng local_rng = rng;
  for (int u = 0; u < units; ++u) {
    if (a[u] == 0) continue;  // not visible or cannot learn: no draw
    const uint64_t r = local_rng.Next();
    if ((r >> 34) >= a[u]) continue;
    const int count = counts[u];
    if (count < n) {
      store(u, count);
      counts[u] = static_cast<uint8_t>(count + 1);
      max_count = std::max(max_count, count + 1);
    } else {
      // The low 32 bits pick the replaced sample (multiply-shift onto [0, n)).
      store(u, static_cast<int>(((r & 0xFFFFFFFFu) * static_cast<uint64_t>(n)) >> 32));
    }
  }
  rng = local_rng;
  max_count_ = max_count;
}

size_t AppearanceModel::MemoryBytes() const { return samples_.capacity() + counts_.capacity(); }

std::string AppearanceModel::Serialize() const {
  common::ByteWriter out;
  out.Raw(kMagic, 4);
  out.U16(kVersion);
  out.U16(static_cast<uint16_t>(options_.template_width));
  out.U16(static_cast<uint16_t>(options_.template_height));
  out.U8(GroupBits(options_));
  out.U8(static_cast<uint8_t>(options_.representation));
  out.U8(static_cast<uint8_t>(n_));
  out.U8(static_cast<uint8_t>(max_count_));
  out.U32(static_cast<uint32_t>(units_));
  out.U32(static_cast<uint32_t>(channels_));
  out.Raw(counts_.data(), units_);
  for (int k = 0; k < max_count_; ++k) {
    for (int c = 0; c < channels_; ++c) {
      out.Raw(&samples_[(static_cast<size_t>(k) * channels_ + c) * plane_stride_], units_);
    }
  }
  out.U64(common::Fnv1a64(out.bytes()));
  return std::move(out.bytes());
}

absl::StatusOr<AppearanceModel> AppearanceModel::Deserialize(absl::string_view bytes,
                                                             const AppearanceOptions& options) {
  auto bad = [](absl::string_view what) {
    return absl::InvalidArgumentError(absl::StrCat("AppearanceModel::Deserialize: ", what));
  };
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  constexpr size_t kHeader = 4 + 2 + 2 + 2 + 4 + 4 + 4;
  if (bytes.size() < kHeader + 8) return bad(absl::StrCat("too short (", bytes.size(), " bytes)"));
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  if (std::memcmp(p, kMagic, 4) != 0) return bad("bad magic (want \"MOAM\")");
  const uint64_t version = common::LoadLittleEndian(p + 4, 2);
  if (version != kVersion) return bad(absl::StrCat("unsupported version ", version, " (want ", kVersion, ")"));
  AppearanceModel model(options);
  const uint64_t w = common::LoadLittleEndian(p + 6, 2), h = common::LoadLittleEndian(p + 8, 2);
  const int groups = p[10], representation = p[11], n = p[12], max_count = p[13];
  const uint64_t units = common::LoadLittleEndian(p + 14, 4), channels = common::LoadLittleEndian(p + 18, 4);
  if (w != static_cast<uint64_t>(options.template_width) || h != static_cast<uint64_t>(options.template_height) ||
      groups != GroupBits(options) || representation != static_cast<int>(options.representation) ||
      n != model.n_ || units != static_cast<uint64_t>(model.units_) ||
      channels != static_cast<uint64_t>(model.channels_)) {
    return bad(absl::StrCat("options do not match the stored model (stored ", w, "x", h, ", groups ", groups,
                            ", representation ", representation, ", n ", n, "; want ",
                            options.template_width, "x", options.template_height, ", groups ",
                            static_cast<int>(GroupBits(options)), ", representation ",
                            static_cast<int>(options.representation), ", n ", model.n_, ")"));
  }
  if (max_count > n) return bad(absl::StrCat("max count ", max_count, " exceeds n ", n));
  const size_t body = units + static_cast<size_t>(max_count) * channels * units;
  if (bytes.size() != kHeader + body + 8) {
    return bad(absl::StrCat("size ", bytes.size(), " does not match the header (want ", kHeader + body + 8, ")"));
  }
  if (common::LoadLittleEndian(p + kHeader + body, 8) != common::Fnv1a64(p, kHeader + body)) return bad("checksum mismatch");
  int seen_max = 0;
  for (size_t u = 0; u < units; ++u) {
    const int c = p[kHeader + u];
    if (c > max_count) return bad(absl::StrCat("count ", c, " of unit ", u, " exceeds the max count ", max_count));
    seen_max = std::max(seen_max, c);
    model.counts_[u] = static_cast<uint8_t>(c);
  }
  if (seen_max != max_count) return bad("max count does not match the counts");
  model.max_count_ = max_count;
  model.GrowTo(max_count);
  const unsigned char* s = p + kHeader + units;
  for (int k = 0; k < max_count; ++k) {
    for (size_t c = 0; c < channels; ++c) {
      std::memcpy(&model.samples_[(static_cast<size_t>(k) * channels + c) * model.plane_stride_], s, units);
      s += units;
    }
  }
  return model;
}

}  // namespace moana::core
