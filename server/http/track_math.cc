#include "server/http/track_math.h"

#include <algorithm>
#include <cmath>
#include <set>
#include <string_view>
#include <utility>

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

namespace {

double BoxHeight(const storage::PointRecord& p) { return std::max(1.0, p.box.height); }

}  // namespace

QualityReport AssessQuality(absl::Span<const QualityTrack> tracks, const QualityOptions& o) {
  QualityReport r;
  const int64_t gap_us = static_cast<int64_t>(std::llround(o.gap_s * 1e6));
  for (const QualityTrack& t : tracks) {
    const auto& pts = t.points;
    if (static_cast<int64_t>(pts.size()) < o.short_points) r.short_tracks.push_back({&t});
    size_t bridged_from = pts.size();  // start of the current run of interpolated points
    for (size_t i = 0; i < pts.size(); ++i) {
      const storage::PointRecord& b = pts[i];
      if (b.interpolated && bridged_from == pts.size()) bridged_from = i;
      if (!b.interpolated && bridged_from != pts.size()) {
        // The run's neighbours: the last point before it and this one.
        const int64_t from = pts[bridged_from > 0 ? bridged_from - 1 : 0].timestamp_us;
        r.fragments.push_back({&t, "bridged", from, b.timestamp_us});
        bridged_from = pts.size();
      }
      if (i == 0) continue;
      const storage::PointRecord& a = pts[i - 1];
      const int64_t dt_us = b.timestamp_us - a.timestamp_us;
      if (dt_us > gap_us) r.fragments.push_back({&t, "gap", a.timestamp_us, b.timestamp_us});
      if (dt_us <= 0 || a.metric != b.metric) continue;
      const double d = std::hypot(b.ground_x_m - a.ground_x_m, b.ground_y_m - a.ground_y_m);
      const double dt_s = dt_us / 1e6;
      const double speed = a.metric ? d / dt_s : d / ((BoxHeight(a) + BoxHeight(b)) / 2) / dt_s;
      if (speed > (a.metric ? o.max_speed_mps : o.max_speed_heights)) {
        r.jumps.push_back({&t, a.timestamp_us, b.timestamp_us, a.metric, d, speed});
      }
    }
  }
  const int64_t switch_us = static_cast<int64_t>(std::llround(o.switch_gap_s * 1e6));
  // Tracks by (stream, end time): the candidates for a started track are
  // the range that ended within switch_gap_s before its first point.
  std::vector<const QualityTrack*> by_end;
  by_end.reserve(tracks.size());
  for (const QualityTrack& t : tracks) by_end.push_back(&t);
  const auto end_key = [](const QualityTrack* t) {
    return std::make_pair(std::string_view(t->stream_id), t->points.back().timestamp_us);
  };
  std::sort(by_end.begin(), by_end.end(),
            [&](const QualityTrack* a, const QualityTrack* b) { return end_key(a) < end_key(b); });
  for (const QualityTrack& b : tracks) {
    const storage::PointRecord& first = b.points.front();
    const std::pair<std::string_view, int64_t> lo{b.stream_id, first.timestamp_us - switch_us};
    auto it = std::lower_bound(by_end.begin(), by_end.end(), lo,
                               [&](const QualityTrack* t, const std::pair<std::string_view, int64_t>& k) {
                                 return end_key(t) < k;
                               });
    bool found = false;
    QualityReport::Switch best{};
    for (; it != by_end.end() && (*it)->stream_id == b.stream_id; ++it) {
      const QualityTrack& a = **it;
      const storage::PointRecord& last = a.points.back();
      const int64_t gap = first.timestamp_us - last.timestamp_us;
      if (gap <= 0) break;  // sorted by end: the rest ended later
      if (gap > switch_us || last.metric != first.metric) continue;
      double d = std::hypot(first.ground_x_m - last.ground_x_m, first.ground_y_m - last.ground_y_m);
      if (!last.metric) d /= BoxHeight(last);
      if (d > (last.metric ? o.switch_dist_m : o.switch_dist_heights)) continue;
      if (!found || d < best.distance) best = {&a, &b, last.metric, gap / 1e6, d};
      found = true;
    }
    if (found) r.switches.push_back(best);
  }
  return r;
}

}  // namespace moana::http
