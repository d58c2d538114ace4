// What a person's box height should be at each image row, learned from the
// stream itself: the tracker's 2D mode (no camera) has no metres, and a fixed
// pixel scale makes a far person's box and a near one's look like people of
// different sizes, so the property model (three-sigma size rule) cannot tell
// a false, wrongly scaled box from an honest one.
//
// Why a line: for people standing on a flat ground seen by a camera with
// little roll, a box of a person of height Hp whose foot is at image row y
// has height h = (Hp / Hc) (y - y_h), Hc the camera height and y_h the
// horizon row, whatever the focal length, tilt (small) or the camera's pan
// and translation. So the height grows linearly with the foot row. The model
// fits h = a y + b by least squares over the most recent `window` samples of
// boxes the stream gave, then again over the samples within three
// robust sigmas of the first fit (false boxes and half-hidden people are
// outliers). A slope below zero (no such camera: a view from above, or too
// few rows yet) falls back to the samples' median height, which is the old
// fixed scale.
//
//   RowHeightModel m(/*window=*/1000);
//   m.Add(foot_row_px, box_height_px);   // the stream's confident boxes
//   if (auto h = m.Expected(foot_row_px)) size_ratio = box_height / *h;
//
// Determinism: a pure function of the samples added, in order.
// Thread-compatible.
#ifndef MOANA_CORE_TRACKER_ROW_HEIGHT_MODEL_H_
#define MOANA_CORE_TRACKER_ROW_HEIGHT_MODEL_H_

#include <optional>
#include <utility>
#include <vector>

namespace moana::core {

class RowHeightModel {
 public:
  // window >= 1: how many recent samples the fit sees; min_samples: before
  // that many, Expected() has no answer; refit_every: samples between fits.
  explicit RowHeightModel(int window = 1000, int min_samples = 50, int refit_every = 25);

  // One box of a followed target: its foot row and its height (px, > 0).
  // Non-finite or non-positive heights are ignored.
  void Add(double foot_row_px, double height_px);

  // The expected box height (px) at a foot row, or nullopt before
  // min_samples. Never below a quarter of the samples' median height (a
  // row at or above the fitted horizon).
  std::optional<double> Expected(double foot_row_px) const;

  bool ready() const { return fitted_; }
  double slope() const { return a_; }
  double intercept() const { return b_; }
  size_t size() const { return rows_.size(); }

  // Everything the model is, for snapshots: Restore(SaveState()) gives a
  // model that answers and goes on exactly as this one.
  struct State {
    std::vector<std::pair<double, double>> samples;  // (row, height), oldest first
    int since_fit = 0;
    bool fitted = false;
    double a = 0, b = 0, floor = 0;
  };
  State SaveState() const;
  void Restore(const State& state);

 private:
  void Fit();

  int window_, min_samples_, refit_every_;
  std::vector<double> rows_, heights_;  // ring of window_ entries
  size_t next_ = 0;                     // ring slot of the oldest once full
  int since_fit_ = 0;
  bool fitted_ = false;
  double a_ = 0, b_ = 0, floor_ = 0;
};

}  // namespace moana::core

#endif  // MOANA_CORE_TRACKER_ROW_HEIGHT_MODEL_H_
