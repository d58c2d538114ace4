// The MOTChallenge tracking metrics of one sequence, computed as TrackEval
// (github.com/JonathonLuiten/TrackEval) computes them: CLEAR MOT (MOTA, MOTP,
// MT/PT/ML, IDSW, Frag), Identity (IDF1, IDP, IDR; Ristani 2016) and HOTA
// (HOTA, DetA, AssA, LocA; Luiten 2021), in the image (box IoU) or on the
// ground plane (world X, Y distance, as 3DMOT2015).
//
// Example (score a tracker's output in memory):
//   eval::EvalOptions options;             // 2D, IoU 0.5
//   MOANA_ASSIGN_OR_RETURN(eval::SequenceMetrics m,
//                          eval::EvaluateSequence(gt_rows, result_rows, options));
//   std::printf("MOTA %.1f IDF1 %.1f\n", 100 * m.mota, 100 * m.idf1);
//   eval::SequenceMetrics all = eval::Combine({m1, m2});
//
// Ratios in SequenceMetrics are fractions (1.0 = perfect); FormatTable and
// ToJson print them as percentages (0-100). Thread-safe: pure functions.
#ifndef MOANA_CORE_EVAL_MOT_METRICS_H_
#define MOANA_CORE_EVAL_MOT_METRICS_H_

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/mot/mot_io.h"

namespace moana::core::eval {

struct EvalOptions {
  // false: match image boxes by IoU; true: match world (x, y) points.
  bool ground_plane = false;
  // 2D: a pair can match when IoU >= iou_threshold (CLEAR and Identity).
  double iou_threshold = 0.5;
  // Ground plane: a pair can match when its distance is < ground_threshold_m;
  // its similarity (for MOTP and HOTA) is max(0, 1 - distance / threshold).
  double ground_threshold_m = 1.0;
  // When > 0, rows with frame > seq_length are an error (OUT_OF_RANGE), and
  // FP_per_frame divides by it. When 0, the last frame with any row is used.
  int seq_length = 0;

  // INVALID_ARGUMENT naming the field when a threshold is out of range.
  absl::Status Validate() const;
};

// HOTA's localisation thresholds: alpha = 0.05, 0.10, ..., 0.95.
inline constexpr int kNumAlphas = 19;
using AlphaArray = std::array<double, kNumAlphas>;

struct SequenceMetrics {
  // ---- Counts: Combine sums these (TrackEval's names in comments). ----
  int64_t num_frames = 0;        // CLR_Frames
  int64_t num_gt_dets = 0;       // GT_Dets (after preprocessing)
  int64_t num_tracker_dets = 0;  // Dets (after preprocessing)
  int64_t num_gt_ids = 0;        // GT_IDs
  int64_t num_tracker_ids = 0;   // IDs
  int64_t clr_tp = 0, clr_fn = 0, clr_fp = 0;  // CLR_TP, CLR_FN, CLR_FP
  int64_t idsw = 0, frag = 0;                  // IDSW, Frag
  int64_t mt = 0, pt = 0, ml = 0;              // MT, PT, ML (counts of gt ids)
  double motp_sum = 0;                         // MOTP_sum
  int64_t idtp = 0, idfn = 0, idfp = 0;        // IDTP, IDFN, IDFP
  AlphaArray hota_tp{}, hota_fn{}, hota_fp{};  // HOTA_TP, HOTA_FN, HOTA_FP
  // Per alpha association and localisation scores (weighted by hota_tp when
  // combined, as TrackEval's combine_sequences does).
  AlphaArray ass_a_alpha{}, ass_re_alpha{}, ass_pr_alpha{}, loc_a_alpha{};

  // ---- Derived by Finalize() from the counts (fractions). ----
  double mota = 0, motp = 0, moda = 0, motal = 0, smota = 0;
  double recall = 0, precision = 0, clr_f1 = 0;  // CLR_Re, CLR_Pr, CLR_F1
  double mtr = 0, ptr = 0, mlr = 0;              // MT/PT/ML over num_gt_ids
  double fp_per_frame = 0;
  double idf1 = 0, idr = 0, idp = 0;
  AlphaArray det_a_alpha{}, det_re_alpha{}, det_pr_alpha{}, hota_alpha{}, owta_alpha{};
  // Means over the 19 alphas.
  double hota = 0, det_a = 0, ass_a = 0, loc_a = 0;
  double det_re = 0, det_pr = 0, ass_re = 0, ass_pr = 0, owta = 0;
  double hota0 = 0, loc_a0 = 0;  // HOTA(0), LocA(0): at alpha = 0.05

  // Recomputes every derived field from the counts.
  void Finalize();
};

// Scores one sequence. Ground-truth preprocessing follows TrackEval's
// MotChallenge2DBox: gt rows whose conf truncates to 0 are removed; when the
// gt has a class column (MOT16/17, class_id != -1), result rows matched
// (IoU >= 0.5 Hungarian) to gt of a distractor class (2, 7, 8, 12) are removed
// first, and then every non-pedestrian (class != 1) gt row.
// Errors: INVALID_ARGUMENT for bad options, for an id twice in one frame, and
// in ground-plane mode for a gt or result row without world coordinates
// (naming "ground truth" or "result" and the frame and id); OUT_OF_RANGE for a
// row beyond options.seq_length.
absl::StatusOr<SequenceMetrics> EvaluateSequence(const std::vector<MotRow>& gt_rows,
                                                 const std::vector<MotRow>& result_rows,
                                                 const EvalOptions& options = {});

// Several sequences as one: counts summed and ratios recomputed; the HOTA
// association and localisation scores averaged weighted by HOTA_TP per alpha.
SequenceMetrics Combine(const std::vector<SequenceMetrics>& sequences);

// A fixed-width text table, one row per (name, metrics), percentages with
// one decimal.
std::string FormatTable(const std::vector<std::string>& names,
                        const std::vector<SequenceMetrics>& metrics);

// One JSON object of TrackEval-named fields ("HOTA", "MOTA", "IDF1", ...,
// also "Recall", "Precision", "FP", "FN", "num_gt", "num_dets"); ratios as
// percentages 0-100, counts as integers.
std::string MetricsToJson(const SequenceMetrics& m);

// {"mode": "2d"|"ground", "sequences": {name: {...}, ...}, "COMBINED": {...}}
// where COMBINED is `combined`.
std::string ToJson(const std::vector<std::string>& names,
                   const std::vector<SequenceMetrics>& metrics,
                   const SequenceMetrics& combined, bool ground_plane);

}  // namespace moana::core::eval

#endif  // MOANA_CORE_EVAL_MOT_METRICS_H_
