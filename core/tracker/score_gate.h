// Detection-score thresholds that adapt to the stream: no detector's score
// scale is assumed. Detectors score on unrelated scales (ACF about 0..120,
// Faster R-CNN / YOLO probabilities in [0, 1], DPM or SVM margins from
// negative to a few units), so a threshold that is a constant in one of them
// is meaningless, or deadly, in another. The gate ranks each score among the
// stream's own recent scores instead: a threshold is a quantile of the last
// `window` scores received (the current frame's included).
//
// Quantiles do not change under any increasing transformation of the
// scores, so a stream and the same stream with rescaled scores give the same
// decisions, and hence the same tracks.
//
//   ScoreGate gate(/*window=*/1000);
//   gate.Add(frame_scores);                 // every frame, before deciding
//   double lo = gate.Quantile(0.09);        // below: ignored
//   double birth = gate.Quantile(0.28);     // below: may only continue a target
//
// Determinism: a pure function of the scores added, in order.
// Thread-compatible.
#ifndef MOANA_CORE_TRACKER_SCORE_GATE_H_
#define MOANA_CORE_TRACKER_SCORE_GATE_H_

#include <cstddef>
#include <vector>

namespace moana::core {

class ScoreGate {
 public:
  // window >= 1: how many of the most recent scores the quantiles see.
  explicit ScoreGate(int window = 1000);

  // Adds scores, oldest first; beyond the window the oldest are forgotten.
  // Scores must be finite (the tracker validates them before).
  void Add(const std::vector<double>& scores);

  // The q-quantile (q in [0, 1], clamped) of the scores in the window, as
  // the element at rank floor(q x (n - 1)) of the sorted window: always one
  // of the scores seen, so `score >= Quantile(q)` keeps at least the top
  // (1 - q) share. -infinity while the window is empty, and for q <= 0.
  double Quantile(double q) const;

  size_t size() const { return ring_.size(); }
  int window() const { return window_; }

  // The window's scores, oldest first (for snapshots), and their restore.
  std::vector<double> Recent() const;
  void Restore(const std::vector<double>& recent_oldest_first);

 private:
  void AddOne(double s);

  int window_;
  std::vector<double> ring_;    // insertion order, ring of window_ entries
  size_t next_ = 0;             // ring slot of the oldest once full
  std::vector<double> sorted_;  // the same scores, ascending
};

}  // namespace moana::core

#endif  // MOANA_CORE_TRACKER_SCORE_GATE_H_
