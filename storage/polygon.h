// CheckSimplePolygon: whether a query's ground-plane polygon is one the
// point-in-polygon filter answers meaningfully: a simple polygon (no two
// edges crossing or touching, except neighbours at their shared vertex)
// of non-zero area, with a bounded vertex count (the check is O(n^2), the
// filter O(n) per point).
//
//   MOANA_RETURN_IF_ERROR(CheckSimplePolygon(query.polygon, "polygon"));
#ifndef MOANA_STORAGE_POLYGON_H_
#define MOANA_STORAGE_POLYGON_H_

#include <cstddef>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"
#include "absl/types/span.h"
#include "storage/track_store.h"

namespace moana::storage {

inline constexpr size_t kMaxPolygonVertices = 1000;

// OK for an empty polygon or a simple one of 3..kMaxPolygonVertices finite
// vertices, either winding. INVALID_ARGUMENT naming `field` (and the vertex
// or the two edges at fault) otherwise: too few or too many vertices, a
// vertex not finite, a vertex repeating its predecessor, two edges that
// cross, touch or overlap, zero area (all vertices on one line). Thread-safe.
absl::Status CheckSimplePolygon(absl::Span<const GroundVertex> polygon, absl::string_view field);

}  // namespace moana::storage

#endif  // MOANA_STORAGE_POLYGON_H_
