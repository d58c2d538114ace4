// Fuzz target: a trajectory query as QueryTrajectories passes it to the
// store: stream ids, time window, rectangle, polygon, track id, page size
// and the opaque page token (decoded by the store), then the pages that
// follow its next_page_token.
//
// Input: the query's fields in order (fuzz::Input), then the page token.
#include <cmath>
#include <cstdint>
#include <string>

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "storage/polygon.h"
#include "tests/fuzz/fuzz_store.h"
#include "tests/fuzz/fuzz_support.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  moana::storage::TrackStore& store = moana::fuzz::FuzzStore();
  moana::fuzz::Input in(data, size);
  moana::storage::PointQuery q;
  const uint8_t flags = in.Byte();
  if (flags & 1) q.stream_ids.push_back("cam-1");
  if (flags & 2) q.stream_ids.push_back(in.Bytes(40));
  if (q.stream_ids.empty()) q.site = (flags & 4) ? "lab" : in.Bytes(20);
  if (flags & 8) q.start_us = moana::fuzz::kStoreT0Us + static_cast<int32_t>(in.U32());
  if (flags & 16) q.end_us = static_cast<int64_t>(in.U64());
  if (flags & 32) {
    q.rect = moana::storage::GroundRect{in.Number(), in.Number(), in.Number(), in.Number()};
  }
  if (flags & 64) {
    const int n = in.Byte() % 8;
    for (int i = 0; i < n; ++i) q.polygon.push_back({in.Number(), in.Number()});
  }
  if (flags & 128) q.track_id = static_cast<int8_t>(in.Byte());
  q.page_size = static_cast<int32_t>(in.U32() % 200) - 10;
  // The token: random bytes, base64 of random bytes, or (choice 2) a real
  // token of this query with the rest of the input appended.
  const uint8_t token_kind = in.Byte() % 3;
  const std::string rest = in.Rest();
  if (token_kind == 0) q.page_token = rest;
  if (token_kind == 1) q.page_token = absl::WebSafeBase64Escape(rest);
  const auto kInvalid = absl::StatusCode::kInvalidArgument;
  const auto kNotFound = absl::StatusCode::kNotFound;
  for (int page_no = 0; page_no < 4; ++page_no) {
    absl::StatusOr<moana::storage::PointPage> page = store.QueryPoints(q);
    moana::fuzz::CheckError(page.status(), "QueryPoints", {kInvalid, kNotFound});
    if (!page.ok()) return 0;
    for (const moana::storage::StoredPoint& p : page->points) {
      const int64_t ts = p.point.timestamp_us;
      moana::fuzz::Check(ts >= q.start_us && ts < q.end_us,
                         absl::StrCat("point at ", ts, " outside [", q.start_us, ", ", q.end_us, ")"));
      moana::fuzz::Check(!q.track_id || p.point.track_id == *q.track_id, "point of another track");
      if (q.rect) {
        moana::fuzz::Check(p.point.ground_x_m >= q.rect->min_x_m &&
                               p.point.ground_x_m <= q.rect->max_x_m &&
                               p.point.ground_y_m >= q.rect->min_y_m &&
                               p.point.ground_y_m <= q.rect->max_y_m,
                           "point outside the rectangle");
      }
    }
    moana::fuzz::Check(static_cast<int64_t>(page->points.size()) <= q.page_size,
                       "a page larger than page_size");
    if (page->next_page_token.empty()) return 0;
    if (token_kind == 2 && page_no == 0) {
      q.page_token = page->next_page_token + rest;
    } else {
      q.page_token = page->next_page_token;
    }
  }
  return 0;
}
