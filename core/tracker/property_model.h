// The online probabilistic model of 3D object properties (paper section
// III-A): running mean and variance of speed, width and height, learned from
// observations tracked in Kalman mode. Once it has enough samples, an
// observation whose width or height lies outside mean +/- k sigma is rejected
// as a false positive (the three-sigma rule).
//
// The paper also names speed among the properties. The speed is learned (and
// kept in tracker snapshots, whose format has it) but rejects nothing: the
// tracker never applied a speed rule, and adding one would change every
// result, so it would need measuring on PETS09-S2L1 and TUD-Stadtmitte first.
#ifndef MOANA_CORE_TRACKER_PROPERTY_MODEL_H_
#define MOANA_CORE_TRACKER_PROPERTY_MODEL_H_

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace moana::core {

// Welford's running mean/variance of one quantity.
class RunningStat {
 public:
  void Add(double x) {
    ++count_;
    const double delta = x - mean_;
    mean_ += delta / static_cast<double>(count_);
    m2_ += delta * (x - mean_);
  }
  int64_t count() const { return count_; }
  double mean() const { return mean_; }
  double variance() const { return count_ > 1 ? m2_ / static_cast<double>(count_ - 1) : 0.0; }
  double stddev() const { return std::sqrt(variance()); }

  // Raw state, for snapshots.
  double m2() const { return m2_; }
  void Restore(int64_t count, double mean, double m2) { count_ = count; mean_ = mean; m2_ = m2; }

 private:
  int64_t count_ = 0;
  double mean_ = 0;
  double m2_ = 0;
};

struct PropertyModelOptions {
  // Samples of each property before the rule applies.
  int64_t min_samples = 50;
  // Width of the acceptance band in standard deviations (paper: 3).
  double sigmas = 3.0;
  // Floor on the size standard deviation (m), so an early, narrow model
  // does not reject honest observations.
  double min_size_sigma_m = 0.08;
};

class PropertyModel {
 public:
  explicit PropertyModel(const PropertyModelOptions& options = {}) : options_(options) {}

  void Learn(double speed_mps, double width_m, double height_m) {
    speed_.Add(speed_mps);
    width_.Add(width_m);
    height_.Add(height_m);
  }

  // False when the model is trained and width or height is an outlier.
  bool AcceptsSize(double width_m, double height_m) const {
    return Within(width_, width_m, options_.min_size_sigma_m) &&
           Within(height_, height_m, options_.min_size_sigma_m);
  }

  const RunningStat& speed() const { return speed_; }
  const RunningStat& width() const { return width_; }
  const RunningStat& height() const { return height_; }
  RunningStat& mutable_speed() { return speed_; }
  RunningStat& mutable_width() { return width_; }
  RunningStat& mutable_height() { return height_; }

 private:
  bool Within(const RunningStat& s, double x, double floor) const {
    if (s.count() < options_.min_samples) return true;
    const double sd = std::max(s.stddev(), floor);
    return std::abs(x - s.mean()) <= options_.sigmas * sd;
  }

  PropertyModelOptions options_;
  RunningStat speed_;
  RunningStat width_;
  RunningStat height_;
};

}  // namespace moana::core

#endif  // MOANA_CORE_TRACKER_PROPERTY_MODEL_H_
