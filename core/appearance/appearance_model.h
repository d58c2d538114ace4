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

namespace appearance_internal {
struct PlanarView;
struct Footprint;
struct Visibility;
}  // namespace appearance_internal

struct AppearanceOptions {
  enum class Representation {
    kPixelTemplate,  // per-cell features of the w x h template (paper default)
    kHistogram,      // per-bin values of feature histograms over the mask:
                     // 8 bins per colour channel (24), 16 LBP bins (code >> 4),
                     // 16 gradient-angle bins weighted by magnitude; each bin
                     // holds round(255 x sqrt(its fraction of the group's
                     // mass)) (Hellinger scale). No
                     // spatial weighting (eq. 9 is for pixel features).
  };
  // Template size w x h (paper: 64 x 64).
  int template_width = 64;
  int template_height = 64;
  // Feature groups (Table V). Paper's test configuration: RGB + LBP.
  bool use_rgb = true;
  bool use_lbp = true;
  bool use_gradient = false;
  Representation representation = Representation::kPixelTemplate;
  // Distance threshold tau_f of each group (paper: 30 for colour and LBP),
  // in (0, 255]. Colour: Euclidean RGB distance; LBP: |difference of the
  // 8-bit codes|; gradient: Euclidean (magnitude, angle) distance, both
  // scaled to 0..255. Histogram mode: |difference of a bin's value| (bins
  // scaled to 0..255, see Representation) against its group's tau.
  double tau_color = 30;
  double tau_lbp = 30;
  double tau_gradient = 30;
  // Samples per cell n. The tracker sets it from seconds x frame rate
  // (paper: 3 s). 1..255. Ignored (taken as 1) with raw_pixel_template.
  int samples = 21;
  // Table IV ablations.
  bool adaptive_update = true;     // false: learning rate 1 instead of eq. 8
  bool spatial_weighting = true;   // false: eq. 8 without eq. 9's Gaussian
  bool raw_pixel_template = false; // RPT: one template, replaced on every update
  // Which way eq. 8's learning rate runs. false (default): the printed
  // equation, alpha = G / (1 + exp(min_k d - tau)): features close to the
  // model are learnt, outliers rarely. true: the prose reading ("new features
  // that vary from the past are more likely to be updated"),
  // alpha = G / (1 + exp(tau - min_k d)).
  bool learn_novel = false;
  // Denominator of eq. 10. false (the paper): visible cells x n, so a young
  // model (few samples stored) can never score high; true: the number of
  // samples actually stored in the visible cells, so the score is the
  // fraction of stored samples that match, in [0, 1] at any age. The tuned
  // tracker profile uses true: with the paper's form an absolute threshold
  // tau_s cannot re-identify a target lost within seconds of its birth.
  bool normalize_by_stored = false;
  // Resampling of the box onto the template when shrinking: false (default)
  // cv::INTER_LINEAR; true cv::INTER_AREA (less aliasing, several times
  // slower). Enlarging always uses INTER_LINEAR.
  bool area_resize = false;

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
  // Feature planes: channel c of unit u (template cell or histogram bin) at
  // data_[c * stride_ + u]; mask_[u] is 0xFF for a visible unit, else 0;
  // both zero-padded to stride_ (a multiple of 64) units.
  std::vector<uint8_t> data_;
  std::vector<uint8_t> mask_;
  int units_ = 0;
  int stride_ = 0;
  int visible_units_ = 0;
  // Centre of mass u_c of the visible cells, in cell indices (eq. 9).
  float centroid_x_ = 0, centroid_y_ = 0;
};

class FeatureExtractor {
 public:
  // `options` must be valid (Validate()).
  explicit FeatureExtractor(const AppearanceOptions& options);

  // Extracts the features of `box` in `bgr` (CV_8UC3). The box may extend
  // outside the image: outside cells are masked out. `occluders` are the boxes
  // of observations closer to the camera; the cells of the ellipse whose
  // centres they cover are masked out. A box that is tiny (under 2 x 2 px
  // inside the image), has no positive size, lies entirely outside, or whose
  // ellipse is fully covered gives an empty Observation, not an error.
  // Features per cell: R, G, B; LBP (8-neighbour code of the grey template,
  // bit set when neighbour >= centre, borders replicated); gradient magnitude
  // (|central difference| / sqrt(2), saturated) and angle (atan2 mapped onto
  // 0..255). INVALID_ARGUMENT when `bgr` is not a non-empty 8-bit 3-channel
  // image or the box or an occluder has a non-finite coordinate; INTERNAL if
  // OpenCV fails.
  absl::StatusOr<Observation> Extract(const cv::Mat& bgr, const Box& box,
                                      absl::Span<const Box> occluders) const;

  // Crops mode, in two halves that give exactly what Extract gives:
  //   Extract(frame, box, occluders) ==
  //       ExtractFromTemplate(*MakeTemplate(frame, box), frame.size(), box, occluders)
  // so that a client that has decoded the frame sends each box's patch
  // instead of the frame.
  //
  // MakeTemplate returns the w x h CV_8UC3 patch Extract resamples `box`
  // into: the box's inside-image part resized onto the cells it maps to,
  // the cells outside the image black; all black for a box with no
  // inside-image part of at least 2 x 2 px. `scale` (in (0, 1]) is `bgr`'s
  // size over the frame's (0.5: decoded at half size, IMREAD_REDUCED_COLOR_2);
  // the box is in frame pixels. The patch is a new matrix (owned by the
  // caller). INVALID_ARGUMENT for an image that is not non-empty 8-bit
  // 3-channel, a non-finite box or a scale outside (0, 1]; INTERNAL if
  // OpenCV fails.
  absl::StatusOr<cv::Mat> MakeTemplate(const cv::Mat& bgr, const Box& box, double scale = 1.0) const;
  // The features of `box` from its patch (as MakeTemplate made it from a
  // frame of `image_size`); the visibility mask comes from the box, the
  // frame's size and the occluders, as in Extract. INVALID_ARGUMENT when
  // the patch is not w x h CV_8UC3, the size is not positive, or a box is
  // not finite.
  absl::StatusOr<Observation> ExtractFromTemplate(const cv::Mat& patch, cv::Size image_size,
                                                  const Box& box,
                                                  absl::Span<const Box> occluders) const;

  const AppearanceOptions& options() const { return options_; }

 private:
  absl::Status CheckBoxes(const Box& box, absl::Span<const Box> occluders) const;
  void ComputeVisibility(const Box& box, const appearance_internal::Footprint& footprint,
                         absl::Span<const Box> occluders,
                         appearance_internal::Visibility* visibility) const;
  absl::Status ResizeInto(const cv::Mat& bgr, const Box& box,
                          const appearance_internal::Footprint& footprint, cv::Mat* tmpl) const;
  absl::StatusOr<Observation> Features(const cv::Mat& tmpl,
                                       const appearance_internal::Visibility& visibility) const;

  AppearanceOptions options_;
  std::vector<uint8_t> ellipse_;  // w * h, 1 inside the maximum ellipse
  int ellipse_cells_ = 0;
};

class AppearanceModel {
 public:
  // An empty model (no samples). `options` must be valid.
  explicit AppearanceModel(const AppearanceOptions& options);

  // True until the first Update that stored a sample.
  bool empty() const;

  // Eq. 10: over the observation's visible cells, the number of stored
  // samples within every group's threshold, divided by (visible cells x n)
  // (histogram mode: over all bins, divided by (bins x n)). A model holding
  // k copies of an observation per cell scores k / n against it. 0 for an
  // empty observation, an empty model or an observation made with other
  // options. Kernel (scalar/AVX2/AVX-512) chosen at run time; exact on all.
  double Similarity(const Observation& observation) const;

  // Eqs. 8-9: for each visible cell, with probability alpha(u) add the
  // observed feature (while fewer than n are stored) or replace a random
  // stored one. alpha(u) = G(u) * t(u), G as eq. 9 (1 without spatial
  // weighting or in histogram mode), t = 1 / (1 + exp(e)) with e = min_k
  // max_groups (d_g - tau_g) (e negated with learn_novel). A unit with no
  // stored sample, or any unit with adaptive_update off, has t = 1 (the first
  // sample is always learnt with probability G). G and t are used in fixed
  // point (15 fractional bits, so 1 is exact), alpha to 2^-30.
  // Draws from `rng` in a fixed order: one Next() for each visible unit
  // with alpha > 0, in unit order; its high 30 bits decide (learn when below
  // alpha * 2^30), its low 32 bits pick the replaced sample. Same draws and
  // decisions on every kernel path. raw_pixel_template: every visible cell's
  // single sample is overwritten; no draws. An empty observation changes
  // nothing.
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
  // Whether `observation` has this model's layout.
  bool Compatible(const Observation& observation) const;
  // The kernels' view of `observation` against this model's samples.
  appearance_internal::PlanarView View(const Observation& observation) const;
  void GrowTo(int samples);

  AppearanceOptions options_;
  int n_ = 1;             // samples per unit (1 with raw_pixel_template)
  int units_ = 0;         // template cells or histogram bins
  int channels_ = 0;      // bytes per feature vector
  int stride_ = 0;        // units padded to a multiple of 64
  size_t plane_stride_ = 0;  // stride_ + 64: planes never 4 KiB apart
  int max_count_ = 0;     // max over units of counts_
  // Sample k, channel c, unit u at samples_[(k * channels_ + c) *
  // plane_stride_ + u]; allocated for max_count_ samples only.
  std::vector<uint8_t> samples_;
  std::vector<uint8_t> counts_;  // stride_ entries, 0 beyond units_
};

}  // namespace moana::core

#endif  // MOANA_CORE_APPEARANCE_APPEARANCE_MODEL_H_
