#include "core/tracker/row_height_model.h"

#include <algorithm>
#include <cmath>

#include "core/common/median.h"

namespace moana::core {
namespace {

using common::Median;

// Least squares h = a y + b over the samples with keep[i]; false when the
// rows do not spread (a vertical line has no answer).
bool LineFit(const std::vector<double>& y, const std::vector<double>& h,
             const std::vector<bool>& keep, double& a, double& b) {
  double n = 0, sy = 0, sh = 0;
  for (size_t i = 0; i < y.size(); ++i) {
    if (!keep[i]) continue;
    n += 1;
    sy += y[i];
    sh += h[i];
  }
  if (n < 2) return false;
  const double my = sy / n, mh = sh / n;
  double syy = 0, syh = 0;
  for (size_t i = 0; i < y.size(); ++i) {
    if (!keep[i]) continue;
    syy += (y[i] - my) * (y[i] - my);
    syh += (y[i] - my) * (h[i] - mh);
  }
  if (!(syy > 1e-9 * n)) return false;
  a = syh / syy;
  b = mh - a * my;
  return true;
}

}  // namespace

RowHeightModel::RowHeightModel(int window, int min_samples, int refit_every)
    : window_(std::max(window, 1)),
      min_samples_(std::clamp(min_samples, 2, std::max(window, 2))),
      refit_every_(std::max(refit_every, 1)) {}

void RowHeightModel::Add(double foot_row_px, double height_px) {
  if (!std::isfinite(foot_row_px) || !std::isfinite(height_px) || !(height_px > 0)) return;
  if (static_cast<int>(rows_.size()) < window_) {
    rows_.push_back(foot_row_px);
    heights_.push_back(height_px);
  } else {
    rows_[next_] = foot_row_px;
    heights_[next_] = height_px;
    next_ = (next_ + 1) % rows_.size();
  }
  ++since_fit_;
  const int n = static_cast<int>(rows_.size());
  if (n >= min_samples_ && (!fitted_ || since_fit_ >= refit_every_)) Fit();
}

void RowHeightModel::Fit() {
  since_fit_ = 0;
  fitted_ = true;
  // Oldest first, so that a restored model (whose ring starts elsewhere)
  // sums in the same order and fits to the same bits.
  const size_t n = rows_.size();
  std::vector<double> y(n), h(n);
  for (size_t k = 0; k < n; ++k) {
    const size_t i = (next_ + k) % n;
    y[k] = rows_[i];
    h[k] = heights_[i];
  }
  const double median = Median(h);
  floor_ = 0.25 * median;
  a_ = 0;
  b_ = median;
  // Rows that spread less than a quarter of a person's height cannot show
  // a slope: one scale (the median height) until they do.
  double mean_row = 0, var_row = 0;
  for (double v : y) mean_row += v / static_cast<double>(n);
  for (double v : y) var_row += (v - mean_row) * (v - mean_row) / static_cast<double>(n);
  if (std::sqrt(var_row) < 0.25 * median) return;
  // A start that false boxes cannot pull: the line through the median
  // height of each eighth of the samples by row.
  std::vector<size_t> order(n);
  for (size_t k = 0; k < n; ++k) order[k] = k;
  std::stable_sort(order.begin(), order.end(), [&](size_t p, size_t q) { return y[p] < y[q]; });
  constexpr int kBins = 8;
  std::vector<double> by(kBins), bh(kBins);
  for (int g = 0; g < kBins; ++g) {
    const size_t lo = n * g / kBins, hi = n * (g + 1) / kBins;
    std::vector<double> ry, rh;
    for (size_t k = lo; k < hi; ++k) {
      ry.push_back(y[order[k]]);
      rh.push_back(h[order[k]]);
    }
    by[g] = Median(ry);
    bh[g] = Median(rh);
  }
  double a = 0, b = 0;
  if (!LineFit(by, bh, std::vector<bool>(kBins, true), a, b)) return;
  // Then least squares over the samples within 2.5 robust sigmas (1.4826
  // MAD, at least 2 % of the median height so that a near-perfect fit does
  // not reject honest jitter), twice.
  std::vector<bool> keep(n);
  for (int pass = 0; pass < 2; ++pass) {
    std::vector<double> res(n);
    for (size_t k = 0; k < n; ++k) res[k] = std::abs(h[k] - (a * y[k] + b));
    const double sigma = std::max(1.4826 * Median(res), 0.02 * median);
    for (size_t k = 0; k < n; ++k) keep[k] = res[k] <= 2.5 * sigma;
    if (!LineFit(y, h, keep, a, b)) return;
  }
  // A height that shrinks down the image is no camera over a flat ground.
  if (a >= 0) {
    a_ = a;
    b_ = b;
  }
}

std::optional<double> RowHeightModel::Expected(double foot_row_px) const {
  if (!fitted_) return std::nullopt;
  return std::max(a_ * foot_row_px + b_, floor_);
}

RowHeightModel::State RowHeightModel::SaveState() const {
  State s;
  const size_t n = rows_.size();
  s.samples.reserve(n);
  for (size_t k = 0; k < n; ++k) {
    const size_t i = (next_ + k) % n;
    s.samples.emplace_back(rows_[i], heights_[i]);
  }
  s.since_fit = since_fit_;
  s.fitted = fitted_;
  s.a = a_;
  s.b = b_;
  s.floor = floor_;
  return s;
}

void RowHeightModel::Restore(const State& s) {
  rows_.clear();
  heights_.clear();
  next_ = 0;
  const size_t first =
      s.samples.size() > static_cast<size_t>(window_) ? s.samples.size() - window_ : 0;
  for (size_t i = first; i < s.samples.size(); ++i) {
    rows_.push_back(s.samples[i].first);
    heights_.push_back(s.samples[i].second);
  }
  since_fit_ = s.since_fit;
  fitted_ = s.fitted;
  a_ = s.a;
  b_ = s.b;
  floor_ = s.floor;
}

}  // namespace moana::core
