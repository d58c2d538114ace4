#include "core/common/assignment.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <numeric>

#include "core/common/random.h"

namespace moana::core {
namespace {

// Exhaustive minimum over permutations, for small matrices.
double BruteForceBest(const Eigen::MatrixXd& c, int* best_matches) {
  const int n = static_cast<int>(c.rows());
  std::vector<int> perm(c.cols());
  std::iota(perm.begin(), perm.end(), 0);
  double best = 1e300;
  *best_matches = -1;
  do {
    int matches = 0;
    double total = 0;
    for (int r = 0; r < n; ++r) {
      if (std::isfinite(c(r, perm[r]))) {
        ++matches;
        total += c(r, perm[r]);
      }
    }
    if (matches > *best_matches || (matches == *best_matches && total < best - 1e-12)) {
      *best_matches = matches;
      best = total;
    }
  } while (std::next_permutation(perm.begin(), perm.end()));
  return best;
}

TEST(HungarianTest, SolvesSmallSquareCase) {
  Eigen::MatrixXd c(3, 3);
  c << 4, 1, 3,
       2, 0, 5,
       3, 2, 2;
  // Optimal: (0,1)=1, (1,0)=2, (2,2)=2 -> 5.
  const std::vector<int> m = SolveAssignment(c);
  EXPECT_EQ(m, (std::vector<int>{1, 0, 2}));
}

TEST(HungarianTest, HandlesRectangularBothWays) {
  Eigen::MatrixXd wide(2, 3);
  wide << 5, 1, 9,
          1, 2, 9;
  EXPECT_EQ(SolveAssignment(wide), (std::vector<int>{1, 0}));
  Eigen::MatrixXd tall = wide.transpose();
  EXPECT_EQ(SolveAssignment(tall), (std::vector<int>{1, 0, -1}));
}

TEST(HungarianTest, NeverUsesForbiddenPairsAndMaximisesMatches) {
  Eigen::MatrixXd c(2, 2);
  // Row 0 may only take column 0; taking (1,0) would be cheaper but leaves
  // row 0 unmatched, so the solver must prefer two matches.
  c << 10, kForbidden,
       1, 10;
  EXPECT_EQ(SolveAssignment(c), (std::vector<int>{0, 1}));
  Eigen::MatrixXd none = Eigen::MatrixXd::Constant(2, 3, kForbidden);
  EXPECT_EQ(SolveAssignment(none), (std::vector<int>{-1, -1}));
  Eigen::MatrixXd empty(0, 4);
  EXPECT_TRUE(SolveAssignment(empty).empty());
}

TEST(HungarianTest, MatchesBruteForceOnRandomMatrices) {
  common::Rng rng(7);
  for (int trial = 0; trial < 200; ++trial) {
    const int n = 1 + static_cast<int>(rng.Below(5));
    const int m = n + static_cast<int>(rng.Below(3));
    Eigen::MatrixXd c(n, m);
    for (int r = 0; r < n; ++r) {
      for (int k = 0; k < m; ++k) {
        c(r, k) = rng.Uniform() < 0.25 ? kForbidden : std::floor(rng.Uniform() * 20) - 5;
      }
    }
    int best_matches = 0;
    const double best = BruteForceBest(c, &best_matches);
    const std::vector<int> got = SolveAssignment(c);
    int matches = 0;
    double total = 0;
    std::vector<int> used(m, 0);
    for (int r = 0; r < n; ++r) {
      if (got[r] < 0) continue;
      ASSERT_TRUE(std::isfinite(c(r, got[r])));
      ASSERT_EQ(used[got[r]]++, 0);
      ++matches;
      total += c(r, got[r]);
    }
    EXPECT_EQ(matches, best_matches) << "trial " << trial;
    if (matches == best_matches) {
      EXPECT_NEAR(total, best, 1e-9) << "trial " << trial;
    }
  }
}

}  // namespace
}  // namespace moana::core
