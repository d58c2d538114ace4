#include "core/tracker/score_gate.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace moana::core {

ScoreGate::ScoreGate(int window) : window_(std::max(1, window)) {
  ring_.reserve(window_);
  sorted_.reserve(window_);
}

void ScoreGate::AddOne(double s) {
  if (static_cast<int>(ring_.size()) < window_) {
    ring_.push_back(s);
  } else {
    const double old = ring_[next_];
    ring_[next_] = s;
    next_ = (next_ + 1) % ring_.size();
    sorted_.erase(std::lower_bound(sorted_.begin(), sorted_.end(), old));
  }
  sorted_.insert(std::upper_bound(sorted_.begin(), sorted_.end(), s), s);
}

void ScoreGate::Add(const std::vector<double>& scores) {
  for (double s : scores) AddOne(s);
}

double ScoreGate::Quantile(double q) const {
  if (sorted_.empty() || !(q > 0)) return -std::numeric_limits<double>::infinity();
  q = std::min(q, 1.0);
  const size_t rank = static_cast<size_t>(std::floor(q * static_cast<double>(sorted_.size() - 1)));
  return sorted_[rank];
}

std::vector<double> ScoreGate::Recent() const {
  std::vector<double> out;
  out.reserve(ring_.size());
  for (size_t k = 0; k < ring_.size(); ++k) out.push_back(ring_[(next_ + k) % ring_.size()]);
  return out;
}

void ScoreGate::Restore(const std::vector<double>& recent_oldest_first) {
  ring_.clear();
  sorted_.clear();
  next_ = 0;
  Add(recent_oldest_first);
}

}  // namespace moana::core
