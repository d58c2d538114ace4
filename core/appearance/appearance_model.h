// The MOANA adaptive appearance model (paper section III-B, eqs. 7-10).
//
// A target's model holds, for each cell u of a w x h template, up to n
// previously observed feature vectors (RGB, LBP, gradient magnitude/angle, or
// histogram bins). An observation is the features of one detection box,
// resized to w x h, with a visibility mask (the maximum ellipse inside the box
// minus the parts covered by detections closer to the camera and the parts
// outside the image).
//
//   FeatureExtractor extractor(options);
//   MOANA_ASSIGN_OR_RETURN(Observation obs, extractor.Extract(frame, box, occluders));
//   AppearanceModel model(options);
//   model.Update(obs, rng);                 // eqs. 8-9, random replacement
//   double s = model.Similarity(obs);       // eq. 10, in [0, 1]
//
// Determinism: given the same observations and the same Rng state, Update
// and Similarity give bit-identical results on every CPU (scalar, AVX2 and
// AVX-512 kernels agree exactly; the kernel is chosen at run time).
// Thread-safety: thread-compatible; a model is owned by one stream.
#ifndef MOANA_CORE_APPEARANCE_APPEARANCE_MODEL_H_
#define MOANA_CORE_APPEARANCE_APPEARANCE_MODEL_H_

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/types/span.h"
#include "core/common/random.h"
#include "core/common/types.h"
#include "opencv2/core.hpp"

namespace moana::core {

struct AppearanceOptions {
  enum class Representation {
    kPixelTemplate,  // per-cell features of the w x h template (paper default)
    kHistogram,      // per-bin values of feature histograms over the mask
  };
  // Template size w x h (paper: 64 x 64).
  int template_width = 64;
  int template_height = 64;
  // Feature groups (Table V). Paper's test configuration: RGB + LBP.
  bool use_rgb = true;
  bool use_lbp = true;
  bool use_gradient = false;
  Representation representation = Representation::kPixelTemplate;
  // Distance threshold tau_f of each group (paper: 30 for colour and LBP).
  double tau_color = 30;
  double tau_lbp = 30;
  double tau_gradient = 30;
  // Samples per cell n. The tracker sets it from seconds x frame rate
  // (paper: 3 s). 1..255.
  int samples = 21;
  // Table IV ablations.
  bool adaptive_update = true;     // false: learning rate 1 instead of eq. 8
  bool spatial_weighting = true;   // false: eq. 8 without eq. 9's Gaussian
  bool raw_pixel_template = false; // RPT: one template, replaced on every update

  // INVALID_ARGUMENT naming the field when a value is out of range or no
  // feature group is on.
  absl::Status Validate() const;
};

// The features of one detection box, ready to compare with or update a model.
// Opaque to the tracker except for the visibility figures.
class Observation {
 public:
  Observation() = default;
  // Fraction of the box's ellipse mask that is visible, in [0, 1].
  double visible_fraction() const { return visible_fraction_; }
  int visible_cells() const { return visible_cells_; }
  bool empty() const { return visible_cells_ == 0; }

 private:
  friend class FeatureExtractor;
  friend class AppearanceModel;
  double visible_fraction_ = 0;
  int visible_cells_ = 0;
  // Implementation-defined feature planes and mask.
  std::vector<uint8_t> data_;
  std::vector<uint8_t> mask_;
  float centroid_x_ = 0, centroid_y_ = 0;
};

class FeatureExtractor {
 public:
  // `options` must be valid (Validate()).
  explicit FeatureExtractor(const AppearanceOptions& options);

  // Extracts the features of `box` in `bgr` (CV_8UC3). The box may extend
  // outside the image: outside cells are masked out. `occluders` are the boxes
  // of observations closer to the camera; the parts of the ellipse they cover
  // are masked out. A box that is tiny (under 2 x 2 px inside the image)
  // or entirely outside gives an empty Observation, not an error.
  // INVALID_ARGUMENT when `bgr` is not an 8-bit 3-channel image or the box has
  // a non-finite coordinate.
  absl::StatusOr<Observation> Extract(const cv::Mat& bgr, const Box& box,
                                      absl::Span<const Box> occluders) const;

 private:
  AppearanceOptions options_;
};

class AppearanceModel {
 public:
  // An empty model (no samples). `options` must be valid.
  explicit AppearanceModel(const AppearanceOptions& options);

  // True until the first Update that stored a sample.
  bool empty() const;

  // Eq. 10: over the observation's visible cells, the number of stored
  // samples within every group's threshold, divided by (visible cells x n).
  // 0 for an empty observation or an empty model.
  double Similarity(const Observation& observation) const;

  // Eqs. 8-9: for each visible cell, with probability alpha(u) add the
  // observed feature (while fewer than n are stored) or replace a random
  // stored one. Draws from `rng` in a fixed order.
  void Update(const Observation& observation, common::Rng& rng);

  // Bytes held by this model's sample storage.
  size_t MemoryBytes() const;

  // A versioned binary form (for galleries and snapshots), and back.
  // Deserialize: INVALID_ARGUMENT on a bad magic, version or size, or
  // options that do not match.
  std::string Serialize() const;
  static absl::StatusOr<AppearanceModel> Deserialize(absl::string_view bytes,
                                                     const AppearanceOptions& options);

 private:
  AppearanceOptions options_;
  // Implementation-defined sample storage.
  std::vector<uint8_t> samples_;
  std::vector<uint8_t> counts_;
};

}  // namespace moana::core

#endif  // MOANA_CORE_APPEARANCE_APPEARANCE_MODEL_H_
