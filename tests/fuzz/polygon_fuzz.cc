// Fuzz target: the ground-plane polygon a query may carry
// (storage::CheckSimplePolygon); store_query_fuzz.cc runs the query itself.
//
// Input: pairs of doubles (x, y), each a small value, an edge case or any bit
// pattern (fuzz::Input::Number).
#include <cmath>
#include <cstdint>
#include <vector>

#include "storage/polygon.h"
#include "tests/fuzz/fuzz_support.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  moana::fuzz::Input in(data, size);
  std::vector<moana::storage::GroundVertex> polygon;
  while (!in.empty() && polygon.size() < moana::storage::kMaxPolygonVertices + 2) {
    moana::storage::GroundVertex v;
    v.x_m = in.Number();
    v.y_m = in.Number();
    polygon.push_back(v);
  }
  const absl::Status s = moana::storage::CheckSimplePolygon(polygon, "query.polygon");
  moana::fuzz::CheckError(s, "CheckSimplePolygon", {absl::StatusCode::kInvalidArgument});
  if (!s.ok()) {
    moana::fuzz::Check(s.message().find("query.polygon") != absl::string_view::npos,
                       "CheckSimplePolygon's error does not name the field: " + s.ToString());
    return 0;
  }
  moana::fuzz::Check(polygon.empty() || polygon.size() >= 3, "accepted a polygon of 1 or 2 vertices");
  moana::fuzz::Check(polygon.size() <= moana::storage::kMaxPolygonVertices,
                     "accepted too many vertices");
  for (const moana::storage::GroundVertex& v : polygon) {
    moana::fuzz::Check(std::isfinite(v.x_m) && std::isfinite(v.y_m), "accepted a non-finite vertex");
  }
  return 0;
}
