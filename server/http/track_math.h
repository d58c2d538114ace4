// What the web API computes from stored trajectory points: a track's summary
// (extent, path length, mean speed), decimation to a point budget, the
// position at an instant, and occupancy / heat-map aggregates. Plain functions
// on storage records, no I/O, so that each one is tested on its own.
#ifndef MOANA_SERVER_HTTP_TRACK_MATH_H_
#define MOANA_SERVER_HTTP_TRACK_MATH_H_

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "absl/types/span.h"
#include "storage/track_store.h"

namespace moana::http {

struct TrackSummary {
  std::string stream_id;
  int64_t track_id = 0;
  int64_t start_us = 0, end_us = 0;
  int64_t point_count = 0;
  double path_length_m = 0;  // sum of the ground-plane steps between points
  double first_x_m = 0, first_y_m = 0, last_x_m = 0, last_y_m = 0;
  double mean_speed_mps = 0;  // path length / duration (0 for one point)
  double min_x_m = 0, min_y_m = 0, max_x_m = 0, max_y_m = 0;  // bounding box

  double duration_s() const { return (end_us - start_us) / 1e6; }
};

// Summary of one track's points, which must be non-empty and in time order.
TrackSummary Summarize(const std::string& stream_id, absl::Span<const storage::PointRecord> points);

// At most `max_points` (>= 2) of `points`, always keeping the first and the
// last, the rest evenly spaced by index. Fewer points come back unchanged.
std::vector<storage::PointRecord> Decimate(absl::Span<const storage::PointRecord> points,
                                           int max_points);

// Ground position at `t_us`, linear between the two stored points around it;
// nullopt outside [first, last] or inside a gap longer than `max_gap_us`
// (the track was not seen then: interpolating across it would invent a walk).
struct Position {
  double x_m = 0, y_m = 0;
  double speed_mps = 0;  // of the segment the instant falls in
};
std::optional<Position> PositionAt(absl::Span<const storage::PointRecord> points, int64_t t_us,
                                   int64_t max_gap_us);

// Distinct tracks with a point in each bin [start + i*bin, start + (i+1)*bin).
std::vector<int64_t> Occupancy(absl::Span<const storage::StoredPoint> points, int64_t start_us,
                               int64_t bin_us, int bins);

// Points per ground cell of `cell_m` metres inside `rect`, row-major from
// (min_x, min_y): counts[row * cols + col]. Points outside are not counted.
struct Heatmap {
  storage::GroundRect rect;
  double cell_m = 1;
  int cols = 0, rows = 0;
  std::vector<int64_t> counts;
};
Heatmap MakeHeatmap(absl::Span<const storage::StoredPoint> points, const storage::GroundRect& rect,
                    double cell_m);

}  // namespace moana::http

#endif  // MOANA_SERVER_HTTP_TRACK_MATH_H_
