// The web API's arithmetic on stored points (server/http/track_math.h):
// summaries, decimation, interpolation at an instant, occupancy and heat map.
#include "server/http/track_math.h"

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace moana::http {
namespace {

storage::PointRecord P(int64_t track, int64_t t_us, double x, double y) {
  storage::PointRecord p;
  p.track_id = track;
  p.timestamp_us = t_us;
  p.frame_index = t_us / 100000 + 1;
  p.ground_x_m = x;
  p.ground_y_m = y;
  return p;
}

TEST(TrackMathTest, SummaryHasExtentPathLengthAndMeanSpeed) {
  const std::vector<storage::PointRecord> pts = {P(7, 0, 0, 0), P(7, 1'000'000, 3, 4),
                                                 P(7, 2'000'000, 3, 0)};
  const TrackSummary s = Summarize("cam", pts);
  EXPECT_EQ(s.track_id, 7);
  EXPECT_EQ(s.point_count, 3);
  EXPECT_DOUBLE_EQ(s.path_length_m, 9.0);  // 5 + 4
  EXPECT_DOUBLE_EQ(s.duration_s(), 2.0);
  EXPECT_DOUBLE_EQ(s.mean_speed_mps, 4.5);
  EXPECT_DOUBLE_EQ(s.last_x_m, 3);
  EXPECT_DOUBLE_EQ(s.max_y_m, 4);
}

TEST(TrackMathTest, OnePointHasNoSpeed) {
  const std::vector<storage::PointRecord> pts = {P(1, 5, 1, 1)};
  EXPECT_DOUBLE_EQ(Summarize("cam", pts).mean_speed_mps, 0);
}

TEST(TrackMathTest, DecimationKeepsTheEndsAndTheBudget) {
  std::vector<storage::PointRecord> pts;
  for (int i = 0; i < 101; ++i) pts.push_back(P(1, i, i, 0));
  const std::vector<storage::PointRecord> d = Decimate(pts, 11);
  ASSERT_EQ(d.size(), 11u);
  EXPECT_EQ(d.front().timestamp_us, 0);
  EXPECT_EQ(d.back().timestamp_us, 100);
  EXPECT_EQ(d[5].timestamp_us, 50) << "evenly spaced";
  EXPECT_EQ(Decimate(pts, 500).size(), 101u) << "fewer points come back unchanged";
}

TEST(TrackMathTest, PositionIsInterpolatedButNotAcrossLongGaps) {
  const std::vector<storage::PointRecord> pts = {P(1, 0, 0, 0), P(1, 1'000'000, 2, 0),
                                                 P(1, 10'000'000, 2, 9)};
  std::optional<Position> mid = PositionAt(pts, 250'000, 2'000'000);
  ASSERT_TRUE(mid.has_value());
  EXPECT_DOUBLE_EQ(mid->x_m, 0.5);
  EXPECT_DOUBLE_EQ(mid->speed_mps, 2.0);
  EXPECT_FALSE(PositionAt(pts, 5'000'000, 2'000'000).has_value()) << "inside a 9 s gap";
  ASSERT_TRUE(PositionAt(pts, 10'000'000, 2'000'000).has_value()) << "exactly on a point";
  EXPECT_FALSE(PositionAt(pts, -1, 2'000'000).has_value()) << "before the track";
  EXPECT_FALSE(PositionAt(pts, 10'000'001, 2'000'000).has_value()) << "after the track";
}

TEST(TrackMathTest, OccupancyCountsDistinctTracksPerBin) {
  std::vector<storage::StoredPoint> pts = {
      {"a", P(1, 0, 0, 0)}, {"a", P(1, 50, 0, 0)}, {"a", P(2, 60, 0, 0)},
      {"b", P(1, 70, 0, 0)}, {"a", P(1, 150, 0, 0)}};
  EXPECT_THAT(Occupancy(pts, 0, 100, 3), ::testing::ElementsAre(3, 1, 0))
      << "track 1 of stream b is another person than track 1 of a";
}

TEST(TrackMathTest, HeatmapBinsPointsInsideTheBox) {
  std::vector<storage::StoredPoint> pts = {{"a", P(1, 0, 0.5, 0.5)}, {"a", P(1, 1, 1.5, 0.5)},
                                           {"a", P(1, 2, 1.5, 0.6)}, {"a", P(1, 3, 2.0, 1.0)},
                                           {"a", P(1, 4, 9, 9)}};
  const Heatmap h = MakeHeatmap(pts, {0, 0, 2, 1}, 1.0);
  EXPECT_EQ(h.cols, 2);
  EXPECT_EQ(h.rows, 1);
  EXPECT_THAT(h.counts, ::testing::ElementsAre(1, 3)) << "the max edge belongs to the last cell";
}

}  // namespace
}  // namespace moana::http
