#include "server/http/track_math.h"

#include <algorithm>
#include <cmath>
#include <set>

namespace moana::http {

TrackSummary Summarize(const std::string& stream_id,
                       absl::Span<const storage::PointRecord> points) {
  TrackSummary s;
  s.stream_id = stream_id;
  if (points.empty()) return s;
  const storage::PointRecord& first = points.front();
  const storage::PointRecord& last = points.back();
  s.track_id = first.track_id;
  s.start_us = first.timestamp_us;
  s.end_us = last.timestamp_us;
  s.point_count = static_cast<int64_t>(points.size());
  s.first_x_m = first.ground_x_m;
  s.first_y_m = first.ground_y_m;
  s.last_x_m = last.ground_x_m;
  s.last_y_m = last.ground_y_m;
  s.min_x_m = s.max_x_m = first.ground_x_m;
  s.min_y_m = s.max_y_m = first.ground_y_m;
  for (size_t i = 1; i < points.size(); ++i) {
    const storage::PointRecord& p = points[i];
    s.path_length_m += std::hypot(p.ground_x_m - points[i - 1].ground_x_m,
                                  p.ground_y_m - points[i - 1].ground_y_m);
    s.min_x_m = std::min(s.min_x_m, p.ground_x_m);
    s.max_x_m = std::max(s.max_x_m, p.ground_x_m);
    s.min_y_m = std::min(s.min_y_m, p.ground_y_m);
    s.max_y_m = std::max(s.max_y_m, p.ground_y_m);
  }
  if (s.end_us > s.start_us) s.mean_speed_mps = s.path_length_m / s.duration_s();
  return s;
}

std::vector<storage::PointRecord> Decimate(absl::Span<const storage::PointRecord> points,
                                           int max_points) {
  max_points = std::max(2, max_points);
  if (static_cast<int>(points.size()) <= max_points) {
    return std::vector<storage::PointRecord>(points.begin(), points.end());
  }
  std::vector<storage::PointRecord> out;
  out.reserve(max_points);
  const double step = static_cast<double>(points.size() - 1) / (max_points - 1);
  for (int i = 0; i < max_points; ++i) {
    out.push_back(points[static_cast<size_t>(std::llround(i * step))]);
  }
  return out;
}

std::optional<Position> PositionAt(absl::Span<const storage::PointRecord> points, int64_t t_us,
                                   int64_t max_gap_us) {
  if (points.empty() || t_us < points.front().timestamp_us || t_us > points.back().timestamp_us) {
    return std::nullopt;
  }
  auto it = std::lower_bound(
      points.begin(), points.end(), t_us,
      [](const storage::PointRecord& p, int64_t t) { return p.timestamp_us < t; });
  if (it == points.begin()) {
    Position p{it->ground_x_m, it->ground_y_m, 0};
    if (points.size() > 1) {
      const auto& b = points[1];
      const double dt = (b.timestamp_us - it->timestamp_us) / 1e6;
      if (dt > 0) {
        p.speed_mps = std::hypot(b.ground_x_m - it->ground_x_m, b.ground_y_m - it->ground_y_m) / dt;
      }
    }
    return p;
  }
  const storage::PointRecord& b = *it;
  const storage::PointRecord& a = *(it - 1);
  const int64_t gap = b.timestamp_us - a.timestamp_us;
  if (gap > max_gap_us && b.timestamp_us != t_us) return std::nullopt;
  const double f = gap > 0 ? static_cast<double>(t_us - a.timestamp_us) / gap : 1.0;
  Position p;
  p.x_m = a.ground_x_m + f * (b.ground_x_m - a.ground_x_m);
  p.y_m = a.ground_y_m + f * (b.ground_y_m - a.ground_y_m);
  if (gap > 0) {
    p.speed_mps = std::hypot(b.ground_x_m - a.ground_x_m, b.ground_y_m - a.ground_y_m) / (gap / 1e6);
  }
  return p;
}

std::vector<int64_t> Occupancy(absl::Span<const storage::StoredPoint> points, int64_t start_us,
                               int64_t bin_us, int bins) {
  std::vector<std::set<std::pair<std::string, int64_t>>> seen(std::max(0, bins));
  for (const storage::StoredPoint& sp : points) {
    if (sp.point.timestamp_us < start_us || bin_us <= 0) continue;
    const int64_t bin = (sp.point.timestamp_us - start_us) / bin_us;
    if (bin >= bins) continue;
    seen[static_cast<size_t>(bin)].insert({sp.stream_id, sp.point.track_id});
  }
  std::vector<int64_t> out;
  out.reserve(seen.size());
  for (const auto& s : seen) out.push_back(static_cast<int64_t>(s.size()));
  return out;
}

Heatmap MakeHeatmap(absl::Span<const storage::StoredPoint> points, const storage::GroundRect& rect,
                    double cell_m) {
  Heatmap h;
  h.rect = rect;
  h.cell_m = cell_m;
  h.cols = std::max(1, static_cast<int>(std::ceil((rect.max_x_m - rect.min_x_m) / cell_m)));
  h.rows = std::max(1, static_cast<int>(std::ceil((rect.max_y_m - rect.min_y_m) / cell_m)));
  h.counts.assign(static_cast<size_t>(h.cols) * h.rows, 0);
  for (const storage::StoredPoint& sp : points) {
    const double x = sp.point.ground_x_m, y = sp.point.ground_y_m;
    if (x < rect.min_x_m || x > rect.max_x_m || y < rect.min_y_m || y > rect.max_y_m) continue;
    const int col = std::min(h.cols - 1, static_cast<int>((x - rect.min_x_m) / cell_m));
    const int row = std::min(h.rows - 1, static_cast<int>((y - rect.min_y_m) / cell_m));
    ++h.counts[static_cast<size_t>(row) * h.cols + col];
  }
  return h;
}

}  // namespace moana::http
