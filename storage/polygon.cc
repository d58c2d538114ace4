#include "storage/polygon.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"

namespace moana::storage {
namespace {

// Twice the signed area of triangle (a, b, c): > 0 counter-clockwise.
double Cross(const GroundVertex& a, const GroundVertex& b, const GroundVertex& c) {
  return (b.x_m - a.x_m) * (c.y_m - a.y_m) - (b.y_m - a.y_m) * (c.x_m - a.x_m);
}

int Sign(double v) { return v > 0 ? 1 : (v < 0 ? -1 : 0); }

// `p` on segment [a, b], given that the three are collinear.
bool OnSegment(const GroundVertex& a, const GroundVertex& b, const GroundVertex& p) {
  return std::min(a.x_m, b.x_m) <= p.x_m && p.x_m <= std::max(a.x_m, b.x_m) &&
         std::min(a.y_m, b.y_m) <= p.y_m && p.y_m <= std::max(a.y_m, b.y_m);
}

// Closed segments [a, b] and [c, d] share a point.
bool SegmentsMeet(const GroundVertex& a, const GroundVertex& b, const GroundVertex& c,
                  const GroundVertex& d) {
  const int d1 = Sign(Cross(c, d, a)), d2 = Sign(Cross(c, d, b));
  const int d3 = Sign(Cross(a, b, c)), d4 = Sign(Cross(a, b, d));
  if (d1 * d2 < 0 && d3 * d4 < 0) return true;
  return (d1 == 0 && OnSegment(c, d, a)) || (d2 == 0 && OnSegment(c, d, b)) ||
         (d3 == 0 && OnSegment(a, b, c)) || (d4 == 0 && OnSegment(a, b, d));
}

std::string Edge(absl::string_view field, size_t i, size_t n) {
  return absl::StrCat(field, "[", i, "]-", field, "[", (i + 1) % n, "]");
}

}  // namespace

absl::Status CheckSimplePolygon(absl::Span<const GroundVertex> polygon, absl::string_view field) {
  const size_t n = polygon.size();
  if (n == 0) return absl::OkStatus();
  if (n < 3 || n > kMaxPolygonVertices) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": has ", n, " vertices (3 to ",
                                                   kMaxPolygonVertices, ", or none)"));
  }
  for (size_t i = 0; i < n; ++i) {
    const GroundVertex& v = polygon[i];
    if (!std::isfinite(v.x_m) || !std::isfinite(v.y_m)) {
      return absl::InvalidArgumentError(absl::StrCat(field, "[", i, "]: must be finite"));
    }
    const GroundVertex& prev = polygon[(i + n - 1) % n];
    if (v.x_m == prev.x_m && v.y_m == prev.y_m) {
      return absl::InvalidArgumentError(absl::StrCat(field, "[", i, "] repeats ", field, "[",
                                                     (i + n - 1) % n, "]: not a simple polygon"));
    }
  }
  // All vertices on one line (the line from vertex 0 to the farthest one):
  // zero area, whatever else is wrong with the edges.
  size_t far = 0;
  double far_d2 = 0;
  for (size_t i = 1; i < n; ++i) {
    const double dx = polygon[i].x_m - polygon[0].x_m, dy = polygon[i].y_m - polygon[0].y_m;
    if (dx * dx + dy * dy > far_d2) {
      far_d2 = dx * dx + dy * dy;
      far = i;
    }
  }
  bool on_line = true;
  for (size_t i = 1; i < n && on_line; ++i) {
    on_line = std::fabs(Cross(polygon[0], polygon[far], polygon[i])) <= 1e-12 * far_d2;
  }
  if (on_line) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ": has zero area (its vertices lie on one line)"));
  }
  for (size_t i = 0; i < n; ++i) {
    const GroundVertex& a = polygon[i];
    const GroundVertex& b = polygon[(i + 1) % n];
    // The next edge shares b: they may only meet there, so it must not
    // fold back along this one.
    const GroundVertex& c = polygon[(i + 2) % n];
    if (Cross(a, b, c) == 0 &&
        (b.x_m - a.x_m) * (c.x_m - b.x_m) + (b.y_m - a.y_m) * (c.y_m - b.y_m) < 0) {
      return absl::InvalidArgumentError(absl::StrCat(field, ": edges ", Edge(field, i, n), " and ",
                                                     Edge(field, (i + 1) % n, n),
                                                     " overlap: not a simple polygon"));
    }
    for (size_t j = i + 2; j < n; ++j) {
      if (i == 0 && j == n - 1) continue;  // neighbours through vertex 0
      if (SegmentsMeet(a, b, polygon[j], polygon[(j + 1) % n])) {
        return absl::InvalidArgumentError(
            absl::StrCat(field, ": edges ", Edge(field, i, n), " and ", Edge(field, j, n),
                         " cross or touch: not a simple polygon"));
      }
    }
  }
  // A simple polygon whose area is still (near) zero: a sliver. The extent
  // makes "zero" independent of the units' scale.
  double area2 = 0, min_x = polygon[0].x_m, max_x = min_x, min_y = polygon[0].y_m, max_y = min_y;
  for (size_t i = 0; i < n; ++i) {
    const GroundVertex& a = polygon[i];
    const GroundVertex& b = polygon[(i + 1) % n];
    area2 += a.x_m * b.y_m - b.x_m * a.y_m;
    min_x = std::min(min_x, a.x_m);
    max_x = std::max(max_x, a.x_m);
    min_y = std::min(min_y, a.y_m);
    max_y = std::max(max_y, a.y_m);
  }
  const double extent = std::max(max_x - min_x, max_y - min_y);
  if (!(std::fabs(area2) > 1e-12 * extent * extent)) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": has zero area"));
  }
  return absl::OkStatus();
}

}  // namespace moana::storage
