#include "core/eval/mot_metrics.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <set>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/eval/hungarian.h"

namespace moana::core::eval {
namespace {

// numpy's float64 machine epsilon, which TrackEval uses for its comparisons.
constexpr double kEps = std::numeric_limits<double>::epsilon();

// alpha_i as numpy.arange(0.05, 0.99, 0.05) produces it.
double Alpha(int i) { return 0.05 + i * 0.05; }

// One frame after preprocessing: contiguous gt/tracker indices and the
// gt x tracker similarity (row-major).
struct Frame {
  std::vector<int> gt;
  std::vector<int> tr;
  std::vector<double> sim;
  double Sim(size_t g, size_t t) const { return sim[g * tr.size() + t]; }
};

struct Prepared {
  std::vector<Frame> frames;  // only frames with any gt or tracker row
  int num_gt_ids = 0;
  int num_tracker_ids = 0;
  int64_t num_gt_dets = 0;
  int64_t num_tracker_dets = 0;
};

double Similarity(const MotRow& g, const MotRow& t, const EvalOptions& o) {
  if (!o.ground_plane) return Iou(g.box, t.box);
  const double dx = *g.world_x - *t.world_x;
  const double dy = *g.world_y - *t.world_y;
  return std::max(0.0, 1.0 - std::sqrt(dx * dx + dy * dy) / o.ground_threshold_m);
}

// Whether a pair of this similarity may match for CLEAR and Identity.
bool Matchable(double sim, const EvalOptions& o) {
  return o.ground_plane ? sim > 0.0 : sim >= o.iou_threshold - kEps;
}

bool IsDistractorClass(int c) { return c == 2 || c == 7 || c == 8 || c == 12; }

absl::Status CheckRows(const std::vector<MotRow>& rows, const char* what,
                       const EvalOptions& o) {
  std::set<std::pair<int, int>> seen;
  for (const MotRow& r : rows) {
    if (r.frame < 1) {
      return absl::InvalidArgumentError(
          absl::StrCat(what, " row (frame ", r.frame, ", id ", r.id, "): frame must be >= 1"));
    }
    if (o.seq_length > 0 && r.frame > o.seq_length) {
      return absl::OutOfRangeError(absl::StrCat(what, " row (frame ", r.frame, ", id ", r.id,
                                                "): beyond the sequence's ", o.seq_length,
                                                " frames"));
    }
    if (!seen.insert({r.frame, r.id}).second) {
      return absl::InvalidArgumentError(
          absl::StrCat(what, ": id ", r.id, " appears twice in frame ", r.frame));
    }
    if (o.ground_plane && !(r.world_x.has_value() && r.world_y.has_value())) {
      return absl::InvalidArgumentError(absl::StrCat(
          what, " row (frame ", r.frame, ", id ", r.id,
          ") has no world coordinates (columns 8-9): ground-plane evaluation needs them"));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<Prepared> Prepare(const std::vector<MotRow>& gt_rows,
                                 const std::vector<MotRow>& result_rows, const EvalOptions& o) {
  MOANA_RETURN_IF_ERROR(CheckRows(gt_rows, "ground truth", o));
  MOANA_RETURN_IF_ERROR(CheckRows(result_rows, "result", o));
  const bool has_classes = std::any_of(gt_rows.begin(), gt_rows.end(),
                                       [](const MotRow& r) { return r.class_id != -1; });
  std::map<int, std::pair<std::vector<const MotRow*>, std::vector<const MotRow*>>> by_frame;
  for (const MotRow& r : gt_rows) by_frame[r.frame].first.push_back(&r);
  for (const MotRow& r : result_rows) by_frame[r.frame].second.push_back(&r);

  Prepared p;
  std::map<int, int> gt_index, tr_index;
  for (auto& [frame, rows] : by_frame) {
    const std::vector<const MotRow*>& gts = rows.first;
    std::vector<const MotRow*> trs = rows.second;
    if (has_classes && !gts.empty() && !trs.empty()) {
      // TrackEval: remove tracker boxes matched to distractor-class gt.
      const int ng = static_cast<int>(gts.size());
      const int nt = static_cast<int>(trs.size());
      std::vector<double> cost(static_cast<size_t>(ng) * nt);
      for (int g = 0; g < ng; ++g) {
        for (int t = 0; t < nt; ++t) {
          const double s = Similarity(*gts[g], *trs[t], o);
          cost[g * nt + t] = Matchable(s, o) ? -s : 0.0;
        }
      }
      const std::vector<int> col = MinCostAssignment(cost, ng, nt);
      std::vector<char> remove(nt, 0);
      for (int g = 0; g < ng; ++g) {
        if (col[g] >= 0 && -cost[g * nt + col[g]] > kEps && IsDistractorClass(gts[g]->class_id)) {
          remove[col[g]] = 1;
        }
      }
      std::vector<const MotRow*> kept;
      for (int t = 0; t < nt; ++t) {
        if (!remove[t]) kept.push_back(trs[t]);
      }
      trs = std::move(kept);
    }
    Frame f;
    std::vector<const MotRow*> kept_gt;
    for (const MotRow* g : gts) {
      // TrackEval reads the flag as int(conf): anything in (-1, 1) is 0.
      if (static_cast<int64_t>(g->conf) == 0) continue;
      if (has_classes && g->class_id != 1) continue;
      kept_gt.push_back(g);
    }
    if (kept_gt.empty() && trs.empty()) continue;
    for (const MotRow* g : kept_gt) {
      auto [it, inserted] = gt_index.emplace(g->id, static_cast<int>(gt_index.size()));
      f.gt.push_back(it->second);
    }
    for (const MotRow* t : trs) {
      auto [it, inserted] = tr_index.emplace(t->id, static_cast<int>(tr_index.size()));
      f.tr.push_back(it->second);
    }
    f.sim.resize(kept_gt.size() * trs.size());
    for (size_t g = 0; g < kept_gt.size(); ++g) {
      for (size_t t = 0; t < trs.size(); ++t) {
        f.sim[g * trs.size() + t] = Similarity(*kept_gt[g], *trs[t], o);
      }
    }
    p.num_gt_dets += static_cast<int64_t>(f.gt.size());
    p.num_tracker_dets += static_cast<int64_t>(f.tr.size());
    p.frames.push_back(std::move(f));
  }
  p.num_gt_ids = static_cast<int>(gt_index.size());
  p.num_tracker_ids = static_cast<int>(tr_index.size());
  return p;
}

void ComputeClear(const Prepared& p, const EvalOptions& o, SequenceMetrics& m) {
  constexpr int kNone = -1;
  const int ng = p.num_gt_ids;
  std::vector<int64_t> gt_id_count(ng, 0), gt_matched_count(ng, 0), gt_frag_count(ng, 0);
  std::vector<int> prev_tracker_id(ng, kNone);           // last matched, ever
  std::vector<int> prev_timestep_tracker_id(ng, kNone);  // matched in the last scored frame
  for (const Frame& f : p.frames) {
    const size_t n = f.gt.size();
    const size_t k = f.tr.size();
    // As TrackEval, frames without gt or without tracker boxes leave the
    // previous-frame correspondences untouched.
    if (n == 0) {
      m.clr_fp += static_cast<int64_t>(k);
      continue;
    }
    if (k == 0) {
      m.clr_fn += static_cast<int64_t>(n);
      for (int g : f.gt) ++gt_id_count[g];
      continue;
    }
    std::vector<double> score(n * k);
    for (size_t i = 0; i < n; ++i) {
      for (size_t j = 0; j < k; ++j) {
        const double s = f.Sim(i, j);
        const bool continues = prev_timestep_tracker_id[f.gt[i]] == f.tr[j];
        score[i * k + j] = Matchable(s, o) ? (continues ? 1000.0 : 0.0) + s : 0.0;
      }
    }
    std::vector<double> cost(score.size());
    for (size_t x = 0; x < score.size(); ++x) cost[x] = -score[x];
    const std::vector<int> col =
        MinCostAssignment(cost, static_cast<int>(n), static_cast<int>(k));
    std::vector<std::pair<int, int>> matches;  // (row, col)
    for (size_t i = 0; i < n; ++i) {
      if (col[i] >= 0 && score[i * k + col[i]] > kEps) matches.push_back({int(i), col[i]});
    }
    for (auto [i, j] : matches) {
      const int g = f.gt[i];
      const int t = f.tr[j];
      if (prev_tracker_id[g] != kNone && prev_tracker_id[g] != t) ++m.idsw;
    }
    for (int g : f.gt) ++gt_id_count[g];
    std::vector<char> not_previously_tracked(ng);
    for (int g = 0; g < ng; ++g) not_previously_tracked[g] = prev_timestep_tracker_id[g] == kNone;
    std::fill(prev_timestep_tracker_id.begin(), prev_timestep_tracker_id.end(), kNone);
    for (auto [i, j] : matches) {
      const int g = f.gt[i];
      ++gt_matched_count[g];
      prev_tracker_id[g] = f.tr[j];
      prev_timestep_tracker_id[g] = f.tr[j];
      if (not_previously_tracked[g]) ++gt_frag_count[g];
      m.motp_sum += f.Sim(i, j);
    }
    const auto num_matches = static_cast<int64_t>(matches.size());
    m.clr_tp += num_matches;
    m.clr_fn += static_cast<int64_t>(n) - num_matches;
    m.clr_fp += static_cast<int64_t>(k) - num_matches;
  }
  for (int g = 0; g < ng; ++g) {
    if (gt_id_count[g] == 0) continue;
    const double ratio = static_cast<double>(gt_matched_count[g]) / gt_id_count[g];
    if (ratio > 0.8) {
      ++m.mt;
    } else if (ratio >= 0.2) {
      ++m.pt;
    }
    if (gt_frag_count[g] > 0) m.frag += gt_frag_count[g] - 1;
  }
  m.ml = ng - m.mt - m.pt;
}

void ComputeIdentity(const Prepared& p, const EvalOptions& o, SequenceMetrics& m) {
  const int ng = p.num_gt_ids;
  const int nt = p.num_tracker_ids;
  if (ng == 0 || nt == 0) {
    m.idfn = p.num_gt_dets;
    m.idfp = p.num_tracker_dets;
    m.idtp = 0;
    return;
  }
  // The global assignment of Ristani 2016 minimises IDFN + IDFP; for each
  // matched (gt, tracker) pair that is gt_count + tracker_count - 2 * overlap,
  // and unmatched ids cost their count, so it maximises the summed overlap.
  std::vector<double> overlap(static_cast<size_t>(ng) * nt, 0.0);
  for (const Frame& f : p.frames) {
    for (size_t i = 0; i < f.gt.size(); ++i) {
      for (size_t j = 0; j < f.tr.size(); ++j) {
        if (Matchable(f.Sim(i, j), o)) overlap[size_t(f.gt[i]) * nt + f.tr[j]] += 1.0;
      }
    }
  }
  std::vector<double> cost(overlap.size());
  for (size_t x = 0; x < overlap.size(); ++x) cost[x] = -overlap[x];
  const std::vector<int> col = MinCostAssignment(cost, ng, nt);
  double idtp = 0;
  for (int g = 0; g < ng; ++g) {
    if (col[g] >= 0) idtp += overlap[size_t(g) * nt + col[g]];
  }
  m.idtp = static_cast<int64_t>(std::llround(idtp));
  m.idfn = p.num_gt_dets - m.idtp;
  m.idfp = p.num_tracker_dets - m.idtp;
}

void ComputeHota(const Prepared& p, SequenceMetrics& m) {
  const int ng = p.num_gt_ids;
  const int nt = p.num_tracker_ids;
  if (p.num_tracker_dets == 0 || p.num_gt_dets == 0) {
    for (int a = 0; a < kNumAlphas; ++a) {
      m.hota_fn[a] = static_cast<double>(p.num_gt_dets);
      m.hota_fp[a] = static_cast<double>(p.num_tracker_dets);
      m.loc_a_alpha[a] = 1.0;
    }
    return;
  }
  // Global alignment score between every gt and tracker id.
  std::vector<double> potential(static_cast<size_t>(ng) * nt, 0.0);
  std::vector<double> gt_id_count(ng, 0.0), tr_id_count(nt, 0.0);
  for (const Frame& f : p.frames) {
    const size_t n = f.gt.size();
    const size_t k = f.tr.size();
    // Every frame counts towards the id totals, also those where the other
    // side is empty.
    for (int g : f.gt) gt_id_count[g] += 1;
    for (int t : f.tr) tr_id_count[t] += 1;
    if (n == 0 || k == 0) continue;
    std::vector<double> row_sum(n, 0.0), col_sum(k, 0.0);
    for (size_t i = 0; i < n; ++i) {
      for (size_t j = 0; j < k; ++j) {
        row_sum[i] += f.Sim(i, j);
        col_sum[j] += f.Sim(i, j);
      }
    }
    for (size_t i = 0; i < n; ++i) {
      for (size_t j = 0; j < k; ++j) {
        const double denom = col_sum[j] + row_sum[i] - f.Sim(i, j);
        if (denom > kEps) potential[size_t(f.gt[i]) * nt + f.tr[j]] += f.Sim(i, j) / denom;
      }
    }
  }
  std::vector<double> global(potential.size());
  for (int g = 0; g < ng; ++g) {
    for (int t = 0; t < nt; ++t) {
      const size_t x = size_t(g) * nt + t;
      const double denom = gt_id_count[g] + tr_id_count[t] - potential[x];
      global[x] = denom > 0 ? potential[x] / denom : 0.0;
    }
  }
  std::vector<std::map<std::pair<int, int>, double>> matches_count(kNumAlphas);
  AlphaArray loc_sum{};
  for (const Frame& f : p.frames) {
    const size_t n = f.gt.size();
    const size_t k = f.tr.size();
    if (n == 0) {
      for (int a = 0; a < kNumAlphas; ++a) m.hota_fp[a] += static_cast<double>(k);
      continue;
    }
    if (k == 0) {
      for (int a = 0; a < kNumAlphas; ++a) m.hota_fn[a] += static_cast<double>(n);
      continue;
    }
    std::vector<double> cost(n * k);
    for (size_t i = 0; i < n; ++i) {
      for (size_t j = 0; j < k; ++j) {
        cost[i * k + j] = -global[size_t(f.gt[i]) * nt + f.tr[j]] * f.Sim(i, j);
      }
    }
    const std::vector<int> col =
        MinCostAssignment(cost, static_cast<int>(n), static_cast<int>(k));
    for (int a = 0; a < kNumAlphas; ++a) {
      const double alpha = Alpha(a);
      int64_t num_matches = 0;
      for (size_t i = 0; i < n; ++i) {
        if (col[i] < 0) continue;
        const double s = f.Sim(i, col[i]);
        if (s < alpha - kEps) continue;
        ++num_matches;
        loc_sum[a] += s;
        matches_count[a][{f.gt[i], f.tr[col[i]]}] += 1.0;
      }
      m.hota_tp[a] += static_cast<double>(num_matches);
      m.hota_fn[a] += static_cast<double>(static_cast<int64_t>(n) - num_matches);
      m.hota_fp[a] += static_cast<double>(static_cast<int64_t>(k) - num_matches);
    }
  }
  for (int a = 0; a < kNumAlphas; ++a) {
    double ass_a = 0, ass_re = 0, ass_pr = 0;
    for (const auto& [key, c] : matches_count[a]) {
      const double gc = gt_id_count[key.first];
      const double tc = tr_id_count[key.second];
      ass_a += c * (c / std::max(1.0, gc + tc - c));
      ass_re += c * (c / std::max(1.0, gc));
      ass_pr += c * (c / std::max(1.0, tc));
    }
    const double tp = std::max(1.0, m.hota_tp[a]);
    m.ass_a_alpha[a] = ass_a / tp;
    m.ass_re_alpha[a] = ass_re / tp;
    m.ass_pr_alpha[a] = ass_pr / tp;
    m.loc_a_alpha[a] = std::max(1e-10, loc_sum[a]) / std::max(1e-10, m.hota_tp[a]);
  }
}

double Mean(const AlphaArray& a) {
  double s = 0;
  for (double v : a) s += v;
  return s / kNumAlphas;
}

}  // namespace

absl::Status EvalOptions::Validate() const {
  if (!(iou_threshold > 0 && iou_threshold <= 1)) {
    return absl::InvalidArgumentError(
        absl::StrCat("iou_threshold is ", iou_threshold, ": must be in (0, 1]"));
  }
  if (!(ground_threshold_m > 0 && std::isfinite(ground_threshold_m))) {
    return absl::InvalidArgumentError(
        absl::StrCat("ground_threshold_m is ", ground_threshold_m, ": must be > 0"));
  }
  if (seq_length < 0) {
    return absl::InvalidArgumentError(absl::StrCat("seq_length is ", seq_length, ": must be >= 0"));
  }
  return absl::OkStatus();
}

void SequenceMetrics::Finalize() {
  const double gt = static_cast<double>(clr_tp + clr_fn);
  const double gt1 = std::max(1.0, gt);
  mota = (clr_tp - clr_fp - idsw) / gt1;
  motp = motp_sum / std::max(1.0, static_cast<double>(clr_tp));
  moda = (clr_tp - clr_fp) / gt1;
  motal = (clr_tp - clr_fp - (idsw > 0 ? std::log10(static_cast<double>(idsw)) : 0.0)) / gt1;
  smota = (motp_sum - clr_fp - idsw) / gt1;
  recall = clr_tp / gt1;
  precision = clr_tp / std::max(1.0, static_cast<double>(clr_tp + clr_fp));
  clr_f1 = clr_tp / std::max(1.0, clr_tp + 0.5 * clr_fn + 0.5 * clr_fp);
  const double ids = std::max(1.0, static_cast<double>(mt + pt + ml));
  mtr = mt / ids;
  ptr = pt / ids;
  mlr = ml / ids;
  fp_per_frame = clr_fp / std::max(1.0, static_cast<double>(num_frames));
  idr = idtp / std::max(1.0, static_cast<double>(idtp + idfn));
  idp = idtp / std::max(1.0, static_cast<double>(idtp + idfp));
  idf1 = idtp / std::max(1.0, idtp + 0.5 * idfp + 0.5 * idfn);
  for (int a = 0; a < kNumAlphas; ++a) {
    det_re_alpha[a] = hota_tp[a] / std::max(1.0, hota_tp[a] + hota_fn[a]);
    det_pr_alpha[a] = hota_tp[a] / std::max(1.0, hota_tp[a] + hota_fp[a]);
    det_a_alpha[a] = hota_tp[a] / std::max(1.0, hota_tp[a] + hota_fn[a] + hota_fp[a]);
    hota_alpha[a] = std::sqrt(det_a_alpha[a] * ass_a_alpha[a]);
    owta_alpha[a] = std::sqrt(det_re_alpha[a] * ass_a_alpha[a]);
  }
  hota = Mean(hota_alpha);
  det_a = Mean(det_a_alpha);
  ass_a = Mean(ass_a_alpha);
  loc_a = Mean(loc_a_alpha);
  det_re = Mean(det_re_alpha);
  det_pr = Mean(det_pr_alpha);
  ass_re = Mean(ass_re_alpha);
  ass_pr = Mean(ass_pr_alpha);
  owta = Mean(owta_alpha);
  hota0 = hota_alpha[0];
  loc_a0 = loc_a_alpha[0];
}

absl::StatusOr<SequenceMetrics> EvaluateSequence(const std::vector<MotRow>& gt_rows,
                                                 const std::vector<MotRow>& result_rows,
                                                 const EvalOptions& options) {
  MOANA_RETURN_IF_ERROR(options.Validate());
  MOANA_ASSIGN_OR_RETURN(const Prepared p, Prepare(gt_rows, result_rows, options));
  SequenceMetrics m;
  m.num_gt_dets = p.num_gt_dets;
  m.num_tracker_dets = p.num_tracker_dets;
  m.num_gt_ids = p.num_gt_ids;
  m.num_tracker_ids = p.num_tracker_ids;
  if (options.seq_length > 0) {
    m.num_frames = options.seq_length;
  } else {
    for (const MotRow& r : gt_rows) m.num_frames = std::max<int64_t>(m.num_frames, r.frame);
    for (const MotRow& r : result_rows) m.num_frames = std::max<int64_t>(m.num_frames, r.frame);
  }
  ComputeClear(p, options, m);
  ComputeIdentity(p, options, m);
  ComputeHota(p, m);
  if (p.num_gt_dets == 0 || p.num_tracker_dets == 0) {
    // TrackEval's CLEAR returns early for an empty side without its final
    // fields and with CLR_Frames 0; copy that so per-sequence numbers agree.
    m.num_frames = 0;
  }
  m.Finalize();
  if (p.num_gt_dets == 0 && p.num_tracker_dets > 0) {
    m.mota = m.moda = m.motal = m.smota = m.fp_per_frame = 0;
  }
  if (p.num_gt_dets == 0 || p.num_tracker_dets == 0) m.mlr = 1.0;
  return m;
}

SequenceMetrics Combine(const std::vector<SequenceMetrics>& sequences) {
  SequenceMetrics c;
  AlphaArray ass_a{}, ass_re{}, ass_pr{}, loc{};
  for (const SequenceMetrics& s : sequences) {
    c.num_frames += s.num_frames;
    c.num_gt_dets += s.num_gt_dets;
    c.num_tracker_dets += s.num_tracker_dets;
    c.num_gt_ids += s.num_gt_ids;
    c.num_tracker_ids += s.num_tracker_ids;
    c.clr_tp += s.clr_tp;
    c.clr_fn += s.clr_fn;
    c.clr_fp += s.clr_fp;
    c.idsw += s.idsw;
    c.frag += s.frag;
    c.mt += s.mt;
    c.pt += s.pt;
    c.ml += s.ml;
    c.motp_sum += s.motp_sum;
    c.idtp += s.idtp;
    c.idfn += s.idfn;
    c.idfp += s.idfp;
    for (int a = 0; a < kNumAlphas; ++a) {
      c.hota_tp[a] += s.hota_tp[a];
      c.hota_fn[a] += s.hota_fn[a];
      c.hota_fp[a] += s.hota_fp[a];
      ass_a[a] += s.ass_a_alpha[a] * s.hota_tp[a];
      ass_re[a] += s.ass_re_alpha[a] * s.hota_tp[a];
      ass_pr[a] += s.ass_pr_alpha[a] * s.hota_tp[a];
      loc[a] += s.loc_a_alpha[a] * s.hota_tp[a];
    }
  }
  for (int a = 0; a < kNumAlphas; ++a) {
    const double tp = std::max(1.0, c.hota_tp[a]);
    c.ass_a_alpha[a] = ass_a[a] / tp;
    c.ass_re_alpha[a] = ass_re[a] / tp;
    c.ass_pr_alpha[a] = ass_pr[a] / tp;
    c.loc_a_alpha[a] = std::max(1e-10, loc[a]) / std::max(1e-10, c.hota_tp[a]);
  }
  c.Finalize();
  return c;
}

std::string FormatTable(const std::vector<std::string>& names,
                        const std::vector<SequenceMetrics>& metrics) {
  size_t width = 8;
  for (const std::string& n : names) width = std::max(width, n.size());
  std::string out = absl::StrFormat(
      "%-*s %6s %6s %6s %6s %6s %6s %6s %6s %6s %6s %6s %4s %4s %4s %6s %6s %5s %5s %6s %6s\n",
      static_cast<int>(width), "Sequence", "HOTA", "DetA", "AssA", "LocA", "MOTA", "MOTP", "IDF1",
      "IDP", "IDR", "Rcll", "Prcn", "GT", "MT", "ML", "FP", "FN", "IDSW", "Frag", "GTDets",
      "Dets");
  for (size_t i = 0; i < names.size() && i < metrics.size(); ++i) {
    const SequenceMetrics& m = metrics[i];
    out += absl::StrFormat(
        "%-*s %6.1f %6.1f %6.1f %6.1f %6.1f %6.1f %6.1f %6.1f %6.1f %6.1f %6.1f %4d %4d %4d %6d "
        "%6d %5d %5d %6d %6d\n",
        static_cast<int>(width), names[i], 100 * m.hota, 100 * m.det_a, 100 * m.ass_a,
        100 * m.loc_a, 100 * m.mota, 100 * m.motp, 100 * m.idf1, 100 * m.idp, 100 * m.idr,
        100 * m.recall, 100 * m.precision, m.num_gt_ids, m.mt, m.ml, m.clr_fp, m.clr_fn, m.idsw,
        m.frag, m.num_gt_dets, m.num_tracker_dets);
  }
  return out;
}

namespace {

std::string Num(double v) {
  if (!std::isfinite(v)) return "null";
  return absl::StrFormat("%.6f", v);
}

}  // namespace

std::string MetricsToJson(const SequenceMetrics& m) {
  std::vector<std::pair<std::string, std::string>> kv;
  auto pct = [&](const char* k, double v) { kv.push_back({k, Num(100 * v)}); };
  auto cnt = [&](const char* k, int64_t v) { kv.push_back({k, absl::StrCat(v)}); };
  pct("HOTA", m.hota);
  pct("DetA", m.det_a);
  pct("AssA", m.ass_a);
  pct("DetRe", m.det_re);
  pct("DetPr", m.det_pr);
  pct("AssRe", m.ass_re);
  pct("AssPr", m.ass_pr);
  pct("LocA", m.loc_a);
  pct("OWTA", m.owta);
  pct("RHOTA", m.owta);  // newer TrackEval's name for OWTA
  pct("HOTA(0)", m.hota0);
  pct("LocA(0)", m.loc_a0);
  pct("HOTALocA(0)", m.hota0 * m.loc_a0);
  pct("MOTA", m.mota);
  pct("MOTP", m.motp);
  pct("MODA", m.moda);
  pct("CLR_Re", m.recall);
  pct("CLR_Pr", m.precision);
  pct("MTR", m.mtr);
  pct("PTR", m.ptr);
  pct("MLR", m.mlr);
  pct("sMOTA", m.smota);
  pct("CLR_F1", m.clr_f1);
  kv.push_back({"FP_per_frame", Num(m.fp_per_frame)});
  pct("MOTAL", m.motal);
  kv.push_back({"MOTP_sum", Num(m.motp_sum)});
  cnt("CLR_TP", m.clr_tp);
  cnt("CLR_FN", m.clr_fn);
  cnt("CLR_FP", m.clr_fp);
  cnt("IDSW", m.idsw);
  cnt("MT", m.mt);
  cnt("PT", m.pt);
  cnt("ML", m.ml);
  cnt("Frag", m.frag);
  cnt("CLR_Frames", m.num_frames);
  pct("IDF1", m.idf1);
  pct("IDR", m.idr);
  pct("IDP", m.idp);
  cnt("IDTP", m.idtp);
  cnt("IDFN", m.idfn);
  cnt("IDFP", m.idfp);
  cnt("Dets", m.num_tracker_dets);
  cnt("GT_Dets", m.num_gt_dets);
  cnt("IDs", m.num_tracker_ids);
  cnt("GT_IDs", m.num_gt_ids);
  // Plain aliases.
  pct("Recall", m.recall);
  pct("Precision", m.precision);
  cnt("FP", m.clr_fp);
  cnt("FN", m.clr_fn);
  cnt("num_gt", m.num_gt_dets);
  cnt("num_dets", m.num_tracker_dets);
  std::string out = "{";
  for (size_t i = 0; i < kv.size(); ++i) {
    absl::StrAppend(&out, i ? ", " : "", "\"", kv[i].first, "\": ", kv[i].second);
  }
  out += "}";
  return out;
}

namespace {

std::string JsonString(const std::string& s) {
  std::string out = "\"";
  for (char ch : s) {
    const unsigned char c = static_cast<unsigned char>(ch);
    if (c == '"' || c == '\\') {
      out += '\\';
      out += ch;
    } else if (c < 0x20) {
      out += absl::StrFormat("\\u%04x", c);
    } else {
      out += ch;
    }
  }
  return out + "\"";
}

}  // namespace

std::string ToJson(const std::vector<std::string>& names,
                   const std::vector<SequenceMetrics>& metrics,
                   const SequenceMetrics& combined, bool ground_plane) {
  std::string out =
      absl::StrCat("{\"mode\": \"", ground_plane ? "ground" : "2d", "\", \"sequences\": {");
  for (size_t i = 0; i < names.size() && i < metrics.size(); ++i) {
    absl::StrAppend(&out, i ? ", " : "", JsonString(names[i]), ": ", MetricsToJson(metrics[i]));
  }
  absl::StrAppend(&out, "}, \"COMBINED\": ", MetricsToJson(combined), "}\n");
  return out;
}

}  // namespace moana::core::eval
