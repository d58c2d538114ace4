// Hand-computed cases for the MOTChallenge evaluator. Boxes are 10x10 unless
// said; people far apart have IoU 0 with each other. The expected numbers
// follow TrackEval's definitions (see core/eval/mot_metrics.h).
#include "core/eval/mot_metrics.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "core/eval/eval_command.h"
#include "core/eval/hungarian.h"
#include "core/mot/mot_io.h"
#include "tests/testing/status_matchers.h"

namespace moana::core::eval {
namespace {

using ::moana::testing::IsOk;
using ::moana::testing::StatusIs;
using ::testing::HasSubstr;

constexpr double kTol = 1e-9;

MotRow Row(int frame, int id, double left, double top = 0, double size = 10, double conf = 1) {
  MotRow r;
  r.frame = frame;
  r.id = id;
  r.box = Box{left, top, size, size};
  r.conf = conf;
  return r;
}

MotRow World(int frame, int id, double x, double y) {
  MotRow r = Row(frame, id, 100.0 * id, 0);
  r.world_x = x;
  r.world_y = y;
  r.world_z = 0;
  return r;
}

// ---------------------------------------------------------------- Hungarian

TEST(MinCostAssignmentTest, SolvesSquareWideAndTall) {
  // Square: the optimum 1 + 2 + 2 = 5 is not the greedy choice.
  const std::vector<double> square = {4, 1, 3,  //
                                      2, 0, 5,  //
                                      3, 2, 2};
  std::vector<int> col = MinCostAssignment(square, 3, 3);
  EXPECT_EQ(col, (std::vector<int>{1, 0, 2}));
  // Wide (2 x 3): rows take columns 2 and 0 (cost 1 + 1).
  col = MinCostAssignment({5, 9, 1, 1, 9, 5}, 2, 3);
  EXPECT_EQ(col, (std::vector<int>{2, 0}));
  // Tall (3 x 2): one row is left out.
  col = MinCostAssignment({5, 1, 1, 5, 9, 9}, 3, 2);
  EXPECT_EQ(col, (std::vector<int>{1, 0, -1}));
  EXPECT_TRUE(MinCostAssignment({}, 0, 4).empty());
  EXPECT_EQ(MinCostAssignment({}, 2, 0), (std::vector<int>{-1, -1}));
}

TEST(MinCostAssignmentTest, MatchesBruteForceOnRandomMatrices) {
  unsigned seed = 12345;
  auto next = [&]() {
    seed = seed * 1103515245u + 12345u;
    return static_cast<double>((seed >> 8) % 1000) / 10.0;
  };
  for (int trial = 0; trial < 200; ++trial) {
    const int rows = 1 + trial % 5;
    const int cols = 1 + (trial / 5) % 5;
    std::vector<double> cost(rows * cols);
    for (double& c : cost) c = next();
    const std::vector<int> col = MinCostAssignment(cost, rows, cols);
    double got = 0;
    int used = 0;
    for (int r = 0; r < rows; ++r) {
      if (col[r] >= 0) {
        got += cost[r * cols + col[r]];
        ++used;
      }
    }
    ASSERT_EQ(used, std::min(rows, cols));
    // Brute force over column permutations of the smaller side.
    std::vector<int> perm(std::max(rows, cols));
    for (size_t i = 0; i < perm.size(); ++i) perm[i] = static_cast<int>(i);
    double best = 1e18;
    do {
      double s = 0;
      if (rows <= cols) {
        for (int r = 0; r < rows; ++r) s += cost[r * cols + perm[r]];
      } else {
        for (int c = 0; c < cols; ++c) s += cost[perm[c] * cols + c];
      }
      best = std::min(best, s);
    } while (std::next_permutation(perm.begin(), perm.end()));
    EXPECT_NEAR(got, best, 1e-9) << "trial " << trial;
  }
}

// ---------------------------------------------------------------- 2D cases

TEST(EvaluateSequenceTest, PerfectResultScoresOneHundred) {
  // Two people over three frames; the result is the truth itself.
  std::vector<MotRow> gt;
  for (int t = 1; t <= 3; ++t) {
    gt.push_back(Row(t, 1, 0 + t));
    gt.push_back(Row(t, 2, 100 + t));
  }
  ASSERT_OK_AND_ASSIGN(SequenceMetrics m, EvaluateSequence(gt, gt));
  EXPECT_EQ(m.clr_tp, 6);
  EXPECT_EQ(m.clr_fn, 0);
  EXPECT_EQ(m.clr_fp, 0);
  EXPECT_EQ(m.idsw, 0);
  EXPECT_EQ(m.frag, 0);
  EXPECT_EQ(m.mt, 2);
  EXPECT_EQ(m.ml, 0);
  EXPECT_NEAR(m.mota, 1.0, kTol);
  EXPECT_NEAR(m.motp, 1.0, kTol);
  EXPECT_NEAR(m.idf1, 1.0, kTol);
  EXPECT_NEAR(m.hota, 1.0, kTol);
  EXPECT_NEAR(m.det_a, 1.0, kTol);
  EXPECT_NEAR(m.ass_a, 1.0, kTol);
  EXPECT_NEAR(m.loc_a, 1.0, kTol);
  EXPECT_EQ(m.num_gt_ids, 2);
  EXPECT_EQ(m.num_tracker_ids, 2);
}

TEST(EvaluateSequenceTest, OneIdSwitch) {
  // gt 1 at x=0 in frames 1-4; the tracker calls it 10 in frames 1-2 and 11
  // in frames 3-4.
  //   CLEAR: TP 4, IDSW 1 (frame 3), MOTA = (4 - 0 - 1) / 4 = 0.75, Frag 0.
  //   Identity: overlaps (1,10) = 2, (1,11) = 2; IDTP 2, IDFN 2, IDFP 2,
  //     IDF1 = 2 / (2 + 1 + 1) = 0.5.
  //   HOTA: every alpha TP 4 -> DetA 1; AssA = (2*2/(4+2-2) + 2*2/(4+2-2)) / 4
  //     = 0.5; HOTA = sqrt(0.5).
  std::vector<MotRow> gt, res;
  for (int t = 1; t <= 4; ++t) {
    gt.push_back(Row(t, 1, 0));
    res.push_back(Row(t, t <= 2 ? 10 : 11, 0));
  }
  ASSERT_OK_AND_ASSIGN(SequenceMetrics m, EvaluateSequence(gt, res));
  EXPECT_EQ(m.clr_tp, 4);
  EXPECT_EQ(m.idsw, 1);
  EXPECT_EQ(m.frag, 0);
  EXPECT_NEAR(m.mota, 0.75, kTol);
  EXPECT_EQ(m.idtp, 2);
  EXPECT_EQ(m.idfn, 2);
  EXPECT_EQ(m.idfp, 2);
  EXPECT_NEAR(m.idf1, 0.5, kTol);
  EXPECT_NEAR(m.idp, 0.5, kTol);
  EXPECT_NEAR(m.idr, 0.5, kTol);
  EXPECT_NEAR(m.det_a, 1.0, kTol);
  EXPECT_NEAR(m.ass_a, 0.5, kTol);
  EXPECT_NEAR(m.hota, std::sqrt(0.5), kTol);
}

TEST(EvaluateSequenceTest, SwitchingBackIsAnotherIdSwitch) {
  // Tracker ids 10, 11, 10 on one gt: IDSW compares with the last matched id,
  // so frames 2 and 3 both count.
  std::vector<MotRow> gt = {Row(1, 1, 0), Row(2, 1, 0), Row(3, 1, 0)};
  std::vector<MotRow> res = {Row(1, 10, 0), Row(2, 11, 0), Row(3, 10, 0)};
  ASSERT_OK_AND_ASSIGN(SequenceMetrics m, EvaluateSequence(gt, res));
  EXPECT_EQ(m.idsw, 2);
}

TEST(EvaluateSequenceTest, OneFragmentation) {
  // gt 1 at x=0 in frames 1-5; tracker 10 covers it in frames 1, 2, 4, 5; in
  // frame 3 the only tracker box (id 20) is far away.
  //   CLEAR: TP 4, FN 1, FP 1, IDSW 0 (10 resumes), Frag = 2 segments - 1 = 1,
  //     MOTA = (4 - 1 - 0) / 5 = 0.6. Tracked 4/5 = 0.8 is not > 0.8: PT 1.
  //   Identity: IDTP 4, IDFN 1, IDFP 1, IDF1 = 4 / (4 + 0.5 + 0.5) = 0.8.
  //   HOTA: TP 4, FN 1, FP 1 at every alpha: DetA = 4/6; AssA =
  //     4 * (4 / (5 + 4 - 4)) / 4 = 0.8; HOTA = sqrt(4/6 * 0.8).
  std::vector<MotRow> gt, res;
  for (int t = 1; t <= 5; ++t) {
    gt.push_back(Row(t, 1, 0));
    res.push_back(t == 3 ? Row(t, 20, 500) : Row(t, 10, 0));
  }
  ASSERT_OK_AND_ASSIGN(SequenceMetrics m, EvaluateSequence(gt, res));
  EXPECT_EQ(m.clr_tp, 4);
  EXPECT_EQ(m.clr_fn, 1);
  EXPECT_EQ(m.clr_fp, 1);
  EXPECT_EQ(m.idsw, 0);
  EXPECT_EQ(m.frag, 1);
  EXPECT_EQ(m.mt, 0);
  EXPECT_EQ(m.pt, 1);
  EXPECT_EQ(m.ml, 0);
  EXPECT_NEAR(m.mota, 0.6, kTol);
  EXPECT_NEAR(m.idf1, 0.8, kTol);
  EXPECT_NEAR(m.det_a, 4.0 / 6.0, kTol);
  EXPECT_NEAR(m.ass_a, 0.8, kTol);
  EXPECT_NEAR(m.hota, std::sqrt(4.0 / 6.0 * 0.8), kTol);
}

TEST(EvaluateSequenceTest, FrameWithoutTrackerBoxesKeepsCorrespondence) {
  // As TrackEval: a frame with gt but no tracker box at all is skipped for
  // the frame-to-frame state, so the gap does not make a fragment.
  std::vector<MotRow> gt, res;
  for (int t = 1; t <= 5; ++t) {
    gt.push_back(Row(t, 1, 0));
    if (t != 3) res.push_back(Row(t, 10, 0));
  }
  ASSERT_OK_AND_ASSIGN(SequenceMetrics m, EvaluateSequence(gt, res));
  EXPECT_EQ(m.clr_fn, 1);
  EXPECT_EQ(m.frag, 0);
  // HOTA still counts gt 1's frame 3 in its id total (5): DetA = 4 / 5,
  // AssA = 4 * (4 / (5 + 4 - 4)) / 4 = 0.8.
  EXPECT_NEAR(m.det_a, 0.8, kTol);
  EXPECT_NEAR(m.ass_a, 0.8, kTol);
}

TEST(EvaluateSequenceTest, ResultWithoutGroundTruthFollowsTrackEval) {
  // No gt at all: TrackEval's CLEAR reports MOTA 0 (not -FP) and MLR 1.
  ASSERT_OK_AND_ASSIGN(SequenceMetrics m, EvaluateSequence({}, {Row(1, 10, 0)}));
  EXPECT_EQ(m.clr_fp, 1);
  EXPECT_EQ(m.idfp, 1);
  EXPECT_NEAR(m.mota, 0.0, kTol);
  EXPECT_NEAR(m.mlr, 1.0, kTol);
  EXPECT_NEAR(m.hota, 0.0, kTol);
  EXPECT_NEAR(m.loc_a, 1.0, kTol);
}

TEST(EvaluateSequenceTest, FalsePositive) {
  // gt 1 in frames 1-2, matched by tracker 10; tracker 11 far away in frame 1.
  //   TP 2, FP 1, MOTA = (2 - 1) / 2 = 0.5, Precision 2/3, Recall 1.
  //   IDTP 2, IDFP 1, IDF1 = 2 / (2 + 0.5) = 0.8.
  //   HOTA: DetA = 2/3, AssA = 1.
  std::vector<MotRow> gt = {Row(1, 1, 0), Row(2, 1, 0)};
  std::vector<MotRow> res = {Row(1, 10, 0), Row(1, 11, 300), Row(2, 10, 0)};
  ASSERT_OK_AND_ASSIGN(SequenceMetrics m, EvaluateSequence(gt, res));
  EXPECT_EQ(m.clr_fp, 1);
  EXPECT_EQ(m.clr_fn, 0);
  EXPECT_NEAR(m.mota, 0.5, kTol);
  EXPECT_NEAR(m.precision, 2.0 / 3.0, kTol);
  EXPECT_NEAR(m.recall, 1.0, kTol);
  EXPECT_NEAR(m.idf1, 0.8, kTol);
  EXPECT_NEAR(m.det_a, 2.0 / 3.0, kTol);
  EXPECT_NEAR(m.ass_a, 1.0, kTol);
}

TEST(EvaluateSequenceTest, Miss) {
  // gt 1 and 2 in frames 1-2; only gt 1 is tracked.
  //   TP 2, FN 2, MOTA 0.5, Recall 0.5, MT 1 (gt 1), ML 1 (gt 2).
  //   IDTP 2, IDFN 2, IDF1 = 2 / (2 + 1) = 2/3.
  std::vector<MotRow> gt = {Row(1, 1, 0), Row(1, 2, 200), Row(2, 1, 0), Row(2, 2, 200)};
  std::vector<MotRow> res = {Row(1, 10, 0), Row(2, 10, 0)};
  ASSERT_OK_AND_ASSIGN(SequenceMetrics m, EvaluateSequence(gt, res));
  EXPECT_EQ(m.clr_fn, 2);
  EXPECT_EQ(m.clr_fp, 0);
  EXPECT_NEAR(m.mota, 0.5, kTol);
  EXPECT_NEAR(m.recall, 0.5, kTol);
  EXPECT_EQ(m.mt, 1);
  EXPECT_EQ(m.ml, 1);
  EXPECT_NEAR(m.mtr, 0.5, kTol);
  EXPECT_NEAR(m.idf1, 2.0 / 3.0, kTol);
  EXPECT_NEAR(m.det_a, 0.5, kTol);
}

TEST(EvaluateSequenceTest, TwoPeopleCrossingWithSwappedIds) {
  // gt 1 walks right (x = 0, 40, 80, 120), gt 2 walks left (120, 80, 40, 0).
  // Tracker 10 follows gt 1 in frames 1-2 and gt 2 in frames 3-4; tracker 11
  // the other way round. In frame 3 the boxes are 40 px apart (IoU 0), so the
  // previous correspondences cannot be kept.
  //   CLEAR: TP 8, IDSW 2, MOTA = (8 - 2) / 8 = 0.75.
  //   Identity: each of the four (gt, tracker) pairs overlaps 2 frames; IDTP
  //     4, IDF1 = 4 / 8 = 0.5.
  //   HOTA: DetA 1; each pair c = 2, A = 2 / (4 + 4 - 2) = 1/3, AssA =
  //     4 * 2 * (1/3) / 8 = 1/3; HOTA = sqrt(1/3).
  std::vector<MotRow> gt, res;
  const double x1[4] = {0, 40, 80, 120};
  for (int t = 1; t <= 4; ++t) {
    const double a = x1[t - 1];
    const double b = 120 - a;
    gt.push_back(Row(t, 1, a));
    gt.push_back(Row(t, 2, b));
    res.push_back(Row(t, 10, t <= 2 ? a : b));
    res.push_back(Row(t, 11, t <= 2 ? b : a));
  }
  ASSERT_OK_AND_ASSIGN(SequenceMetrics m, EvaluateSequence(gt, res));
  EXPECT_EQ(m.clr_tp, 8);
  EXPECT_EQ(m.idsw, 2);
  EXPECT_NEAR(m.mota, 0.75, kTol);
  EXPECT_EQ(m.idtp, 4);
  EXPECT_NEAR(m.idf1, 0.5, kTol);
  EXPECT_NEAR(m.ass_a, 1.0 / 3.0, kTol);
  EXPECT_NEAR(m.hota, std::sqrt(1.0 / 3.0), kTol);
}

TEST(EvaluateSequenceTest, KeepsPreviousMatchWhileStillAboveThreshold) {
  // Frame 1: tracker 10 on gt 1. Frame 2: tracker 10 is shifted 2.5 px
  // (IoU 75 / 125 = 0.6) and tracker 11 sits exactly on gt 1 (IoU 1). The
  // previous match is kept: IDSW 0, FP 1 (tracker 11), MOTP = (1 + 0.6) / 2.
  std::vector<MotRow> gt = {Row(1, 1, 0), Row(2, 1, 0)};
  std::vector<MotRow> res = {Row(1, 10, 0), Row(2, 10, 2.5), Row(2, 11, 0)};
  ASSERT_OK_AND_ASSIGN(SequenceMetrics m, EvaluateSequence(gt, res));
  EXPECT_EQ(m.idsw, 0);
  EXPECT_EQ(m.clr_fp, 1);
  EXPECT_NEAR(m.motp, 0.8, kTol);
}

TEST(EvaluateSequenceTest, IouThresholdIsInclusive) {
  // Shift 10/3 px: IoU = (20/3) / (40/3) = 0.5 exactly (up to rounding):
  // a match. Shift 3.5 px: IoU 6.5 / 13.5 < 0.5: FN + FP.
  std::vector<MotRow> gt = {Row(1, 1, 0)};
  ASSERT_OK_AND_ASSIGN(SequenceMetrics in, EvaluateSequence(gt, {Row(1, 10, 10.0 / 3.0)}));
  EXPECT_EQ(in.clr_tp, 1);
  ASSERT_OK_AND_ASSIGN(SequenceMetrics out, EvaluateSequence(gt, {Row(1, 10, 3.5)}));
  EXPECT_EQ(out.clr_tp, 0);
  EXPECT_EQ(out.clr_fn, 1);
  EXPECT_EQ(out.clr_fp, 1);
}

TEST(EvaluateSequenceTest, IgnoresConfZeroGroundTruth) {
  // gt 2 has conf 0 (MOT15 "ignore"): it is removed; as TrackEval does for
  // MOT15, a tracker box on it is still a false positive.
  std::vector<MotRow> gt = {Row(1, 1, 0), Row(1, 2, 200, 0, 10, 0),  //
                            Row(2, 1, 0), Row(2, 2, 200, 0, 10, 0)};
  ASSERT_OK_AND_ASSIGN(SequenceMetrics only_1,
                       EvaluateSequence(gt, {Row(1, 10, 0), Row(2, 10, 0)}));
  EXPECT_EQ(only_1.num_gt_dets, 2);
  EXPECT_EQ(only_1.num_gt_ids, 1);
  EXPECT_NEAR(only_1.mota, 1.0, kTol);
  EXPECT_NEAR(only_1.hota, 1.0, kTol);
  ASSERT_OK_AND_ASSIGN(
      SequenceMetrics both,
      EvaluateSequence(gt, {Row(1, 10, 0), Row(1, 11, 200), Row(2, 10, 0), Row(2, 11, 200)}));
  EXPECT_EQ(both.clr_fp, 2);
  EXPECT_EQ(both.clr_tp, 2);
}

TEST(EvaluateSequenceTest, Mot17ClassesRemoveDistractorMatchesAndNonPedestrians) {
  // gt 1 pedestrian (class 1), gt 2 static person (class 7, a distractor),
  // gt 3 car (class 3). Tracker boxes on all three: the one on the
  // distractor is removed, the one on the car stays as a false positive.
  auto with_class = [](MotRow r, int c) {
    r.class_id = c;
    r.visibility = 1;
    return r;
  };
  std::vector<MotRow> gt = {with_class(Row(1, 1, 0), 1), with_class(Row(1, 2, 100), 7),
                            with_class(Row(1, 3, 200), 3)};
  std::vector<MotRow> res = {Row(1, 10, 0), Row(1, 11, 100), Row(1, 12, 200)};
  ASSERT_OK_AND_ASSIGN(SequenceMetrics m, EvaluateSequence(gt, res));
  EXPECT_EQ(m.num_gt_dets, 1);
  EXPECT_EQ(m.num_tracker_dets, 2);
  EXPECT_EQ(m.clr_tp, 1);
  EXPECT_EQ(m.clr_fp, 1);
}

// ---------------------------------------------------------------- ground plane

TEST(EvaluateSequenceTest, GroundPlaneMatchesWithinOneMetre) {
  // gt 1 at (0, 0) in frames 1-2; the result is 0.32 m off: similarity 0.68.
  //   CLEAR: TP 2, MOTP 0.68, MOTA 1.
  //   HOTA: alphas 0.05 .. 0.65 (13 of 19) match, HOTA_alpha 1; the other 6
  //     have no TP (HOTA_alpha 0, LocA_alpha 1 by TrackEval's convention):
  //     HOTA = 13/19, LocA = (13 * 0.68 + 6) / 19.
  EvalOptions ground;
  ground.ground_plane = true;
  std::vector<MotRow> gt = {World(1, 1, 0, 0), World(2, 1, 0, 0)};
  std::vector<MotRow> near = {World(1, 10, 0.32, 0), World(2, 10, 0, -0.32)};
  // The image boxes of the result are far from the gt's: only world counts.
  for (MotRow& r : near) r.box.left += 1000;
  ASSERT_OK_AND_ASSIGN(SequenceMetrics m, EvaluateSequence(gt, near, ground));
  EXPECT_EQ(m.clr_tp, 2);
  EXPECT_NEAR(m.mota, 1.0, kTol);
  EXPECT_NEAR(m.motp, 0.68, 1e-12);
  EXPECT_NEAR(m.hota, 13.0 / 19.0, 1e-12);
  EXPECT_NEAR(m.loc_a, (13 * 0.68 + 6) / 19.0, 1e-12);

  std::vector<MotRow> far = {World(1, 10, 1.2, 0), World(2, 10, 0, 0.7)};
  ASSERT_OK_AND_ASSIGN(SequenceMetrics f, EvaluateSequence(gt, far, ground));
  // Frame 1: 1.2 m -> FN + FP; frame 2: 0.7 m -> TP.
  EXPECT_EQ(f.clr_tp, 1);
  EXPECT_EQ(f.clr_fn, 1);
  EXPECT_EQ(f.clr_fp, 1);
  EXPECT_NEAR(f.mota, (1 - 1) / 2.0, kTol);
}

TEST(EvaluateSequenceTest, GroundPlaneNeedsWorldCoordinates) {
  EvalOptions ground;
  ground.ground_plane = true;
  std::vector<MotRow> gt = {World(1, 1, 0, 0)};
  EXPECT_THAT(EvaluateSequence(gt, {Row(1, 10, 0)}, ground),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("result row (frame 1, id 10) has no world")));
  EXPECT_THAT(EvaluateSequence({Row(1, 1, 0)}, gt, ground),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("ground truth row")));
}

TEST(EvaluateSequenceTest, RejectsFramesBeyondSeqLengthAndBadOptions) {
  EvalOptions o;
  o.seq_length = 2;
  EXPECT_THAT(EvaluateSequence({Row(1, 1, 0)}, {Row(3, 10, 0)}, o),
              StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("frame 3")));
  o.seq_length = 0;
  o.iou_threshold = 1.5;
  EXPECT_THAT(EvaluateSequence({}, {}, o),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("iou_threshold")));
  EXPECT_THAT(EvaluateSequence({Row(1, 1, 0), Row(1, 1, 50)}, {}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("twice")));
}

TEST(EvaluateSequenceTest, EmptyResultIsAllMisses) {
  std::vector<MotRow> gt = {Row(1, 1, 0), Row(2, 1, 0)};
  ASSERT_OK_AND_ASSIGN(SequenceMetrics m, EvaluateSequence(gt, {}));
  EXPECT_EQ(m.clr_fn, 2);
  EXPECT_EQ(m.ml, 1);
  EXPECT_NEAR(m.mota, 0.0, kTol);
  EXPECT_NEAR(m.hota, 0.0, kTol);
  EXPECT_NEAR(m.idf1, 0.0, kTol);
}

// ---------------------------------------------------------------- combined

TEST(CombineTest, SumsCountsAndWeightsAssociationByTruePositives) {
  // A: perfect, 2 dets. B: the one-ID-switch case, 4 dets.
  //   MOTA = (6 - 0 - 1) / 6 = 5/6. IDTP 2 + 2, IDFN 0 + 2, IDFP 0 + 2:
  //   IDF1 = 4 / (4 + 1 + 1) = 2/3. HOTA: TP 6, DetA 1; AssA = (1 * 2 +
  //   0.5 * 4) / 6 = 2/3; HOTA = sqrt(2/3).
  std::vector<MotRow> a = {Row(1, 1, 0), Row(2, 1, 0)};
  std::vector<MotRow> b_gt, b_res;
  for (int t = 1; t <= 4; ++t) {
    b_gt.push_back(Row(t, 1, 0));
    b_res.push_back(Row(t, t <= 2 ? 10 : 11, 0));
  }
  ASSERT_OK_AND_ASSIGN(SequenceMetrics ma, EvaluateSequence(a, a));
  ASSERT_OK_AND_ASSIGN(SequenceMetrics mb, EvaluateSequence(b_gt, b_res));
  const SequenceMetrics c = Combine({ma, mb});
  EXPECT_EQ(c.clr_tp, 6);
  EXPECT_EQ(c.idsw, 1);
  EXPECT_EQ(c.num_gt_ids, 2);
  EXPECT_NEAR(c.mota, 5.0 / 6.0, kTol);
  EXPECT_NEAR(c.idf1, 2.0 / 3.0, kTol);
  EXPECT_NEAR(c.ass_a, 2.0 / 3.0, kTol);
  EXPECT_NEAR(c.hota, std::sqrt(2.0 / 3.0), kTol);
  // One sequence combined is itself.
  const SequenceMetrics one = Combine({mb});
  EXPECT_NEAR(one.hota, mb.hota, kTol);
  EXPECT_NEAR(one.loc_a, mb.loc_a, kTol);
  EXPECT_NEAR(one.mota, mb.mota, kTol);
}

TEST(FormatTest, TableAndJsonNameTheMetrics) {
  std::vector<MotRow> gt = {Row(1, 1, 0), Row(2, 1, 0)};
  ASSERT_OK_AND_ASSIGN(SequenceMetrics m, EvaluateSequence(gt, gt));
  const std::string table = FormatTable({"SEQ", "COMBINED"}, {m, m});
  EXPECT_THAT(table, HasSubstr("HOTA"));
  EXPECT_THAT(table, HasSubstr("COMBINED"));
  EXPECT_THAT(table, HasSubstr("100.0"));
  const std::string json = ToJson({"SEQ"}, {m}, m, false);
  EXPECT_THAT(json, HasSubstr("\"mode\": \"2d\""));
  EXPECT_THAT(json, HasSubstr("\"SEQ\": {\"HOTA\": 100.000000"));
  EXPECT_THAT(json, HasSubstr("\"MOTA\": 100.000000"));
  EXPECT_THAT(json, HasSubstr("\"IDSW\": 0"));
  EXPECT_THAT(json, HasSubstr("\"COMBINED\": {"));
  EXPECT_THAT(json, HasSubstr("\"num_gt\": 2"));
}

// ---------------------------------------------------------------- command

class EvalCommandTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::path(MOANA_TEST_TMPDIR) /
           ("eval_cmd_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_ / "SEQ" / "gt");
    SeqInfo info;
    info.name = "SEQ";
    info.frame_rate = 10;
    info.seq_length = 3;
    info.im_width = 640;
    info.im_height = 480;
    ASSERT_OK(WriteSeqInfo((dir_ / "SEQ" / "seqinfo.ini").string(), info));
    Write("SEQ/gt/gt.txt", "1,1,0,0,10,10,1,-1,-1,-1\n2,1,0,0,10,10,1,-1,-1,-1\n");
  }
  void Write(const std::string& rel, const std::string& text) {
    std::ofstream((dir_ / rel).string(), std::ios::binary) << text;
  }
  int Run(std::vector<std::string> args, std::string* out_text, std::string* err_text) {
    std::vector<const char*> argv;
    for (const std::string& a : args) argv.push_back(a.c_str());
    std::FILE* out = std::tmpfile();
    std::FILE* err = std::tmpfile();
    const int rc = RunEvalCommand(static_cast<int>(argv.size()), argv.data(), out, err);
    auto slurp = [](std::FILE* f) {
      std::string s;
      std::rewind(f);
      char buf[4096];
      size_t n;
      while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) s.append(buf, n);
      std::fclose(f);
      return s;
    };
    *out_text = slurp(out);
    *err_text = slurp(err);
    return rc;
  }
  std::filesystem::path dir_;
};

TEST_F(EvalCommandTest, PrintsTableAndJson) {
  Write("res.txt", "1,5,0,0,10,10,1,-1,-1,-1\n2,5,0,0,10,10,1,-1,-1,-1\n");
  std::string out, err;
  EXPECT_EQ(Run({(dir_ / "SEQ").string(), (dir_ / "res.txt").string()}, &out, &err), 0) << err;
  EXPECT_THAT(out, HasSubstr("SEQ"));
  EXPECT_THAT(out, HasSubstr("COMBINED"));
  EXPECT_EQ(Run({(dir_ / "SEQ").string(), (dir_ / "res.txt").string(), "--json"}, &out, &err), 0);
  EXPECT_THAT(out, HasSubstr("\"MOTA\": 100.000000"));
  // The --seqs / --results-dir form.
  std::filesystem::create_directories(dir_ / "results");
  Write("results/SEQ.txt", "1,5,0,0,10,10,1,-1,-1,-1\n");
  EXPECT_EQ(Run({"--seqs", (dir_ / "SEQ").string() + "," + (dir_ / "SEQ").string(),
                 "--results-dir", (dir_ / "results").string(), "--json"},
                &out, &err),
            0)
      << err;
  EXPECT_THAT(out, HasSubstr("\"MOTA\": 50.000000"));  // per sequence 1 of 2
}

TEST_F(EvalCommandTest, BadInputExitsTwoNamingFileAndLine) {
  std::string out, err;
  EXPECT_EQ(Run({(dir_ / "SEQ").string(), (dir_ / "missing.txt").string()}, &out, &err), 2);
  EXPECT_THAT(err, HasSubstr("missing.txt"));
  Write("bad.txt", "1,5,0,0,10,10,1,-1,-1,-1\n2,5,0,0,abc,10,1,-1,-1,-1\n");
  EXPECT_EQ(Run({(dir_ / "SEQ").string(), (dir_ / "bad.txt").string()}, &out, &err), 2);
  EXPECT_THAT(err, HasSubstr("bad.txt:2: field 5 (bb_width)"));
  Write("late.txt", "1,5,0,0,10,10,1,-1,-1,-1\n4,5,0,0,10,10,1,-1,-1,-1\n");
  EXPECT_EQ(Run({(dir_ / "SEQ").string(), (dir_ / "late.txt").string()}, &out, &err), 2);
  EXPECT_THAT(err, HasSubstr("late.txt:2: field 1 (frame) is 4"));
  // Ground mode without world coordinates names the gt file.
  Write("res.txt", "1,5,0,0,10,10,1,1,1,0\n");
  EXPECT_EQ(Run({(dir_ / "SEQ").string(), (dir_ / "res.txt").string(), "--ground"}, &out, &err),
            2);
  EXPECT_THAT(err, HasSubstr("gt.txt: ground truth row (frame 1, id 1) has no world"));
  EXPECT_EQ(Run({(dir_ / "SEQ").string()}, &out, &err), 2);
  EXPECT_THAT(err, HasSubstr("usage"));
  EXPECT_EQ(Run({"--seqs", "a,b", "--results", "x"}, &out, &err), 2);
  EXPECT_EQ(Run({(dir_ / "SEQ").string(), (dir_ / "res.txt").string(), "--bogus", "1"}, &out,
                &err),
            2);
}

// ---------------------------------------------------------------- real data

class RealDataTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const std::string dir = std::string(MOANA_DATA_DIR) + "/PETS09-S2L1";
    if (!std::filesystem::exists(dir + "/gt/gt.txt")) {
      GTEST_SKIP() << "MOTChallenge data not found at " << dir << " (MOANA_DATA_DIR)";
    }
    absl::StatusOr<std::vector<MotRow>> gt = ReadMotFile(dir + "/gt/gt.txt", MotFileKind::kGroundTruth);
    ASSERT_THAT(gt, IsOk());
    gt_ = *gt;
    for (const MotRow& r : gt_) {
      if (r.conf != 0) scored_.push_back(r);
    }
  }
  std::vector<MotRow> gt_;
  std::vector<MotRow> scored_;  // gt rows that count (conf != 0)
};

TEST_F(RealDataTest, GroundTruthAgainstItselfIsPerfect) {
  for (bool ground : {false, true}) {
    EvalOptions o;
    o.ground_plane = ground;
    o.seq_length = 795;
    ASSERT_OK_AND_ASSIGN(SequenceMetrics m, EvaluateSequence(gt_, scored_, o));
    EXPECT_EQ(m.num_gt_dets, 4476);
    EXPECT_EQ(m.num_gt_ids, 19);
    EXPECT_NEAR(m.mota, 1.0, kTol);
    EXPECT_NEAR(m.motp, 1.0, kTol);
    EXPECT_NEAR(m.idf1, 1.0, kTol);
    EXPECT_NEAR(m.hota, 1.0, kTol);
    EXPECT_EQ(m.idsw, 0);
    EXPECT_EQ(m.mt, 19);
  }
}

TEST_F(RealDataTest, PerturbedCopyGivesHandComputableCounts) {
  // Drop every 10th scored row (file order) and, from frame 300 on, swap the
  // ids of tracks 9 and 13 (at frame 300 they are 115 px apart, so neither
  // box can keep the other's correspondence). Every other box is exact, so:
  //   FN = dropped rows, FP = 0, IDSW = 2 (one per swapped track),
  //   MOTA = 1 - (FN + 2) / 4476.
  std::vector<MotRow> res;
  int64_t dropped = 0;
  for (size_t i = 0; i < scored_.size(); ++i) {
    if (i % 10 == 9) {
      ++dropped;
      continue;
    }
    MotRow r = scored_[i];
    if (r.frame >= 300 && (r.id == 9 || r.id == 13)) r.id = r.id == 9 ? 13 : 9;
    res.push_back(r);
  }
  ASSERT_EQ(dropped, 447);
  EvalOptions o;
  o.seq_length = 795;
  ASSERT_OK_AND_ASSIGN(SequenceMetrics m, EvaluateSequence(gt_, res, o));
  EXPECT_EQ(m.clr_fn, dropped);
  EXPECT_EQ(m.clr_fp, 0);
  EXPECT_EQ(m.idsw, 2);
  EXPECT_NEAR(m.mota, 1.0 - (dropped + 2.0) / 4476.0, kTol);
  EXPECT_NEAR(m.motp, 1.0, kTol);
}

}  // namespace
}  // namespace moana::core::eval
