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

// Tracking-quality findings over tracks' points (stats/quality). Points
// are in view space: `metric` says whether a point is ground metres or
// image pixels (the image foot point); steps and distances are only taken
// between points of the same space. In image space, distances are measured
// in box heights (a person's height in the image), so that one threshold
// fits near and far.
struct QualityOptions {
  int64_t short_points = 10;       // a track with fewer points is short
  double gap_s = 1.0;              // a step longer than this is a gap (a fragment break)
  double max_speed_mps = 7.0;      // ground: a faster step is a jump (a sprint is ~7 m/s)
  double max_speed_heights = 4.0;  // image: box heights per second (7 m/s of a 1.75 m person)
  double switch_gap_s = 2.0;       // a track starting this soon after another ended ...
  double switch_dist_m = 2.0;      // ... this close (ground) ...
  double switch_dist_heights = 1.0;  // ... or this many of the ended track's last box heights
};

struct QualityTrack {
  std::string stream_id;
  int64_t track_id = 0;
  absl::Span<const storage::PointRecord> points;  // in time order, view space, non-empty
};

struct QualityReport {
  struct Short {
    const QualityTrack* track;
  };
  // A break inside a track: a step longer than gap_s (kind "gap"), or a
  // run of interpolated points (kind "bridged": the tracker lost the person
  // and re-identified them, filling the gap).
  struct Fragment {
    const QualityTrack* track;
    const char* kind;
    int64_t from_us, to_us;
  };
  // A step faster than the speed limit.
  struct Jump {
    const QualityTrack* track;
    int64_t from_us, to_us;
    bool metric;
    double distance;  // metres or pixels
    double speed;     // m/s, or box heights per second
  };
  // `ended`'s last point and `started`'s first point close in space and
  // time: perhaps one person whose identity changed.
  struct Switch {
    const QualityTrack* ended;
    const QualityTrack* started;
    bool metric;
    double gap_s;
    double distance;  // metres or box heights
  };
  std::vector<Short> short_tracks;
  std::vector<Fragment> fragments;
  std::vector<Jump> jumps;
  std::vector<Switch> switches;
};

// Findings over `tracks` (which must outlive the report). Switches are
// looked for within a stream; each started track is matched to at most one
// ended track (the nearest).
QualityReport AssessQuality(absl::Span<const QualityTrack> tracks, const QualityOptions& options);

}  // namespace moana::http

#endif  // MOANA_SERVER_HTTP_TRACK_MATH_H_
