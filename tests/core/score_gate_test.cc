#include "core/tracker/score_gate.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

namespace moana::core {
namespace {

TEST(ScoreGateTest, EmptyWindowAndZeroQuantileAreNoLimit) {
  ScoreGate gate(10);
  EXPECT_EQ(gate.Quantile(0.5), -std::numeric_limits<double>::infinity());
  gate.Add({3, 1, 2});
  EXPECT_EQ(gate.Quantile(0), -std::numeric_limits<double>::infinity());
}

TEST(ScoreGateTest, QuantileIsTheElementAtFloorRank) {
  ScoreGate gate(100);
  std::vector<double> s;
  for (int i = 10; i >= 0; --i) s.push_back(i);  // 0..10, added in reverse
  gate.Add(s);
  EXPECT_EQ(gate.Quantile(0.1), 1);   // rank floor(0.1 x 10) = 1
  EXPECT_EQ(gate.Quantile(0.25), 2);  // rank 2
  EXPECT_EQ(gate.Quantile(0.5), 5);
  EXPECT_EQ(gate.Quantile(1.0), 10);
  EXPECT_EQ(gate.Quantile(7.0), 10);  // clamped
}

TEST(ScoreGateTest, ForgetsTheOldestBeyondTheWindow) {
  ScoreGate gate(4);
  gate.Add({100, 100, 100, 100});
  gate.Add({1, 2, 3});
  // Window: 100, 1, 2, 3.
  EXPECT_EQ(gate.size(), 4u);
  EXPECT_EQ(gate.Quantile(0.5), 2);
  EXPECT_EQ(gate.Recent(), (std::vector<double>{100, 1, 2, 3}));
  gate.Add({4});
  EXPECT_EQ(gate.Recent(), (std::vector<double>{1, 2, 3, 4}));
  EXPECT_EQ(gate.Quantile(1.0), 4);
}

TEST(ScoreGateTest, AnIncreasingRescalingGivesTheSameDecisions) {
  // Whatever the detector's scale, a score passes a quantile limit exactly
  // when its rescaled self passes the rescaled limit.
  ScoreGate raw(50), prob(50);
  uint32_t x = 12345;
  for (int i = 0; i < 500; ++i) {
    x = x * 1103515245u + 12345u;
    const double s = (x >> 8) % 1200 / 10.0;  // ACF-like 0..120
    const double p = 1 / (1 + std::exp(-(s - 60) / 12));
    raw.Add({s});
    prob.Add({p});
    for (double q : {0.1, 0.2, 0.5}) {
      EXPECT_EQ(s >= raw.Quantile(q), p >= prob.Quantile(q)) << "score " << s << " q " << q;
    }
  }
}

TEST(ScoreGateTest, RestoreContinuesExactly) {
  ScoreGate a(8);
  a.Add({5, 3, 9, 1, 7, 2, 8, 6, 4, 0});
  ScoreGate b(8);
  b.Restore(a.Recent());
  for (double s : {11.0, -1.0, 3.5}) {
    a.Add({s});
    b.Add({s});
    EXPECT_EQ(a.Recent(), b.Recent());
    EXPECT_EQ(a.Quantile(0.3), b.Quantile(0.3));
  }
}

}  // namespace
}  // namespace moana::core
