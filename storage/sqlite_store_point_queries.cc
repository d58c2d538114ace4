// SqliteTrackStore::Impl: point queries (QueryPoints: streams x time window
// x region x track, merged in (ts, stream, track) order, paged by opaque
// tokens) and a whole track's points (GetTrackPoints).
#include "storage/sqlite_store_impl.h"

#include <algorithm>
#include <optional>
#include <string>
#include <vector>

#include "absl/strings/escaping.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "core/common/status_macros.h"
#include "storage/polygon.h"
#include "storage/quoted_input.h"

namespace moana::storage {

using internal::CheckStreamId;
using internal::Connection;
using internal::Finite;
using internal::RegionSpans;
using internal::Statement;
using internal::StatementResetter;
using internal::TimeSpan;
using internal::kFlagInterpolated;
using internal::kFlagMetric;
using internal::kMaxI64;
using internal::kMinI64;

namespace {

// Even-odd rule (crossing number) on the ground plane.
bool InsidePolygon(const std::vector<GroundVertex>& poly, double x, double y) {
  bool inside = false;
  for (size_t i = 0, j = poly.size() - 1; i < poly.size(); j = i++) {
    const double xi = poly[i].x_m, yi = poly[i].y_m, xj = poly[j].x_m, yj = poly[j].y_m;
    if ((yi > y) != (yj > y) && x < (xj - xi) * (y - yi) / (yj - yi) + xi) inside = !inside;
  }
  return inside;
}

// FNV-1a's step, but not common::Fnv1a64: this offset basis is FNV's
// (14695981039346656037) short of its last digit. Page tokens that clients
// hold carry the value, so it stays as it is.
uint64_t Fnv1a(absl::string_view s) {
  uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

// A digest of the filters of a query (not of its page size or token), so that
// a token is not used with another query by mistake.
uint64_t QueryFingerprint(const PointQuery& q) {
  std::vector<std::string> ids = q.stream_ids;
  std::sort(ids.begin(), ids.end());
  std::string text = absl::StrCat(absl::StrJoin(ids, "\x1f"), "|", q.site, "|", q.start_us, "|",
                                  q.end_us, "|");
  if (q.rect) {
    absl::StrAppend(&text, q.rect->min_x_m, ",", q.rect->min_y_m, ",", q.rect->max_x_m, ",",
                    q.rect->max_y_m);
  }
  absl::StrAppend(&text, "|");
  for (const GroundVertex& v : q.polygon) absl::StrAppend(&text, v.x_m, ",", v.y_m, ";");
  absl::StrAppend(&text, "|", q.track_id ? *q.track_id : 0);
  return Fnv1a(text);
}

struct Cursor {
  int64_t ts_us = 0;
  int64_t stream_key = 0;
  int64_t track_id = 0;
};

std::string EncodeToken(const Cursor& c, uint64_t fingerprint) {
  return absl::WebSafeBase64Escape(
      absl::StrCat("v1:", c.ts_us, ":", c.stream_key, ":", c.track_id, ":", fingerprint));
}

absl::StatusOr<Cursor> DecodeToken(const std::string& token, uint64_t fingerprint) {
  std::string raw;
  const absl::Status bad = absl::InvalidArgumentError(
      absl::StrCat("page_token ", QuoteInput(token), " is not a token of this store"));
  if (!absl::WebSafeBase64Unescape(token, &raw)) return bad;
  std::vector<std::string> parts = absl::StrSplit(raw, ':');
  Cursor c;
  uint64_t fp = 0;
  if (parts.size() != 5 || parts[0] != "v1" || !absl::SimpleAtoi(parts[1], &c.ts_us) ||
      !absl::SimpleAtoi(parts[2], &c.stream_key) || !absl::SimpleAtoi(parts[3], &c.track_id) ||
      !absl::SimpleAtoi(parts[4], &fp)) {
    return bad;
  }
  if (fp != fingerprint) {
    return absl::InvalidArgumentError(
        "page_token belongs to a query with other filters (streams, site, window, region or "
        "track)");
  }
  return c;
}

void ReadPoint(const Statement& s, PointRecord* p) {
  p->timestamp_us = s.ColumnInt64(0);
  p->track_id = s.ColumnInt64(1);
  p->frame_index = s.ColumnInt64(2);
  p->box.left = s.ColumnDouble(3);
  p->box.top = s.ColumnDouble(4);
  p->box.width = s.ColumnDouble(5);
  p->box.height = s.ColumnDouble(6);
  p->ground_x_m = s.ColumnDouble(7);
  p->ground_y_m = s.ColumnDouble(8);
  p->confidence = s.ColumnDouble(9);
  p->interpolated = (s.ColumnInt64(10) & kFlagInterpolated) != 0;
  p->metric = (s.ColumnInt64(10) & kFlagMetric) != 0;
}

constexpr const char kPointColumns[] =
    "ts_us, track_id, frame, box_left, box_top, box_width, box_height, ground_x, ground_y, "
    "confidence, flags";

// The filters of a point query that do not need the database.
absl::Status CheckPointQuery(const PointQuery& q) {
  if (q.page_size < 1 || q.page_size > 100000) {
    return absl::InvalidArgumentError(
        absl::StrCat("page_size is ", q.page_size, " (must be in 1..100000)"));
  }
  if (q.start_us >= q.end_us) {
    return absl::InvalidArgumentError(absl::StrCat("the time window is empty: start_us ",
                                                   q.start_us, " >= end_us ", q.end_us));
  }
  if (q.stream_ids.empty() && q.site.empty()) {
    return absl::InvalidArgumentError("a point query needs stream_ids or a site");
  }
  for (size_t i = 0; i < q.stream_ids.size(); ++i) {
    MOANA_RETURN_IF_ERROR(CheckStreamId(q.stream_ids[i], absl::StrCat("stream_ids[", i, "]")));
  }
  if (q.track_id && *q.track_id <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("track_id is ", *q.track_id, " (must be > 0)"));
  }
  return absl::OkStatus();
}

// The ground box a query's points must lie in: its rect intersected with its
// polygon's bounding box (the polygon itself is tested point by point).
struct Region {
  bool any = false;  // false: no rect and no polygon
  double min_x = -HUGE_VAL, min_y = -HUGE_VAL, max_x = HUGE_VAL, max_y = HUGE_VAL;
  bool empty() const { return min_x > max_x || min_y > max_y; }
};

absl::StatusOr<Region> QueryRegion(const PointQuery& q) {
  Region region;
  if (q.rect) {
    const GroundRect& r = *q.rect;
    if (!Finite(r.min_x_m) || !Finite(r.min_y_m) || !Finite(r.max_x_m) || !Finite(r.max_y_m) ||
        r.min_x_m > r.max_x_m || r.min_y_m > r.max_y_m) {
      return absl::InvalidArgumentError(absl::StrCat(
          "rect (", r.min_x_m, ", ", r.min_y_m, ")-(", r.max_x_m, ", ", r.max_y_m,
          ") is not finite with min <= max"));
    }
    region = {true, r.min_x_m, r.min_y_m, r.max_x_m, r.max_y_m};
  }
  if (!q.polygon.empty()) {
    MOANA_RETURN_IF_ERROR(CheckSimplePolygon(q.polygon, "polygon"));
    double px0 = HUGE_VAL, py0 = HUGE_VAL, px1 = -HUGE_VAL, py1 = -HUGE_VAL;
    for (size_t i = 0; i < q.polygon.size(); ++i) {
      const GroundVertex& v = q.polygon[i];
      if (!Finite(v.x_m) || !Finite(v.y_m)) {
        return absl::InvalidArgumentError(absl::StrCat("polygon[", i, "] is not finite"));
      }
      px0 = std::min(px0, v.x_m);
      py0 = std::min(py0, v.y_m);
      px1 = std::max(px1, v.x_m);
      py1 = std::max(py1, v.y_m);
    }
    region.min_x = std::max(region.min_x, px0);
    region.min_y = std::max(region.min_y, py0);
    region.max_x = std::min(region.max_x, px1);
    region.max_y = std::min(region.max_y, py1);
    region.any = true;
  }
  return region;
}

// The SQL of one stream's points in (ts_us, track_id) order from a cursor:
// ?1 stream key, ?2 ?3 the first (ts, track) excluded below, ?4 end_us,
// ?5..?8 the region (min_x, max_x, min_y, max_y), ?9 the track. With the
// region index ?4 ends the time span being read instead: one upper bound, so
// that SQLite's range scan of the primary key stops there.
std::string PointQuerySql(bool region, bool track) {
  std::string sql = absl::StrCat("SELECT ", kPointColumns,
                                 " FROM points WHERE stream = ?1 AND ts_us >= ?2 AND "
                                 "(ts_us > ?2 OR track_id > ?3) AND ts_us < ?4");
  if (region) {
    absl::StrAppend(&sql,
                    " AND ground_x >= ?5 AND ground_x <= ?6 AND ground_y >= ?7 AND "
                    "ground_y <= ?8");
  }
  if (track) absl::StrAppend(&sql, " AND track_id = ?9");
  absl::StrAppend(&sql, " ORDER BY ts_us, track_id");
  return sql;
}

// One stream's rows of a point query, read ahead by one.
struct Source {
  Statement* stmt = nullptr;
  int64_t key = 0;
  const std::string* id = nullptr;
  bool has_row = false;
  PointRecord row;
  // With the region index: the time spans of the stream still to read
  // after the one the statement reads.
  std::vector<TimeSpan> spans;
  size_t next_span = 0;
};

// Binds the source's statement for its rows after (lo_ts, lo_track) up to
// hi_ts (inclusive) and before the window's end.
void BindSource(const PointQuery& q, const Region& region, int64_t lo_ts, int64_t lo_track,
                int64_t hi_ts, Source& src) {
  src.stmt->Reset();
  src.stmt->BindInt64(1, src.key);
  src.stmt->BindInt64(2, lo_ts);
  src.stmt->BindInt64(3, lo_track);
  src.stmt->BindInt64(4, hi_ts < q.end_us ? hi_ts + 1 : q.end_us);
  if (region.any) {
    src.stmt->BindDouble(5, region.min_x);
    src.stmt->BindDouble(6, region.max_x);
    src.stmt->BindDouble(7, region.min_y);
    src.stmt->BindDouble(8, region.max_y);
  }
  if (q.track_id) src.stmt->BindInt64(9, *q.track_id);
}

// Advances a source to its next row that passes the polygon, going on to
// its next time span when one ends.
absl::Status Advance(const PointQuery& q, const Region& region, Source& src) {
  for (;;) {
    MOANA_ASSIGN_OR_RETURN(bool row, src.stmt->Step());
    src.has_row = row;
    if (!row) {
      if (src.next_span >= src.spans.size()) return absl::OkStatus();
      const TimeSpan& span = src.spans[src.next_span++];
      BindSource(q, region, span.first_us, kMinI64, span.last_us, src);
      continue;
    }
    ReadPoint(*src.stmt, &src.row);
    if (q.polygon.empty() || InsidePolygon(q.polygon, src.row.ground_x_m, src.row.ground_y_m)) {
      return absl::OkStatus();
    }
  }
}

// Binds a source's statement for the rows after `cursor` (none: from the
// window's start) and reads its first row. A stream with nothing after the
// cursor is left without a row. With `use_index` (and a region), only the
// time spans the region index gives are read.
absl::Status StartSource(Connection& conn, const PointQuery& q, const Region& region,
                         bool use_index, const std::optional<Cursor>& cursor, Source& src) {
  int64_t lo_ts = q.start_us, lo_track = kMinI64;
  if (cursor) {
    if (src.key < cursor->stream_key) {
      if (cursor->ts_us == kMaxI64) return absl::OkStatus();
      lo_ts = cursor->ts_us + 1;
    } else if (src.key == cursor->stream_key) {
      lo_ts = cursor->ts_us;
      lo_track = cursor->track_id;
    } else {
      lo_ts = cursor->ts_us;
    }
    lo_ts = std::max(lo_ts, q.start_us);
  }
  if (!region.any || !use_index) {
    BindSource(q, region, lo_ts, lo_track, kMaxI64, src);
    return Advance(q, region, src);
  }
  MOANA_ASSIGN_OR_RETURN(src.spans, RegionSpans(conn, src.key, q.track_id, region.min_x,
                                                region.max_x, region.min_y, region.max_y,
                                                lo_ts, q.end_us));
  if (src.spans.empty()) return absl::OkStatus();
  // The first span starts at the cursor only when it was clipped to it.
  const TimeSpan& first = src.spans[0];
  BindSource(q, region, first.first_us, first.first_us == lo_ts ? lo_track : kMinI64,
             first.last_us, src);
  src.next_span = 1;
  return Advance(q, region, src);
}

// Merges the sources into `page` in (ts, stream key, track) order up to
// q.page_size points; sets the next page's token when more are left.
absl::Status MergeSources(const PointQuery& q, const Region& region, uint64_t fingerprint,
                          const std::vector<std::pair<int64_t, std::string>>& streams,
                          std::vector<Source>& sources, PointPage* page) {
  page->points.reserve(q.page_size);
  for (;;) {
    // Sources are in key order, so the first minimum by (ts, track) wins ties
    // of the timestamp in stream order.
    Source* best = nullptr;
    for (Source& src : sources) {
      if (!src.has_row) continue;
      if (best == nullptr || src.row.timestamp_us < best->row.timestamp_us) best = &src;
    }
    if (best == nullptr) return absl::OkStatus();
    if (static_cast<int32_t>(page->points.size()) == q.page_size) {
      const StoredPoint& last = page->points.back();
      Cursor c{last.point.timestamp_us, 0, last.point.track_id};
      for (const auto& [key, id] : streams) {
        if (id == last.stream_id) c.stream_key = key;
      }
      page->next_page_token = EncodeToken(c, fingerprint);
      return absl::OkStatus();
    }
    page->points.push_back(StoredPoint{*best->id, best->row});
    MOANA_RETURN_IF_ERROR(Advance(q, region, *best));
  }
}

}  // namespace

absl::StatusOr<std::vector<std::pair<int64_t, std::string>>>
SqliteTrackStore::Impl::QueryStreams(Connection* conn, const PointQuery& q) {
  std::vector<std::pair<int64_t, std::string>> streams;
  if (!q.stream_ids.empty()) {
    for (const std::string& id : q.stream_ids) {
      MOANA_ASSIGN_OR_RETURN(int64_t key, LookupKey(conn, id));
      streams.emplace_back(key, id);
    }
  } else {
    MOANA_ASSIGN_OR_RETURN(
        Statement * s,
        conn->Cached("SELECT stream_key, stream_id FROM streams WHERE site = ?1 "
                     "ORDER BY stream_key"));
    StatementResetter reset(s);
    s->BindText(1, q.site);
    for (;;) {
      MOANA_ASSIGN_OR_RETURN(bool row, s->Step());
      if (!row) break;
      streams.emplace_back(s->ColumnInt64(0), s->ColumnText(1));
    }
  }
  std::sort(streams.begin(), streams.end());
  streams.erase(std::unique(streams.begin(), streams.end()), streams.end());
  return streams;
}

absl::StatusOr<PointPage> SqliteTrackStore::Impl::QueryPoints(const PointQuery& q) {
  MOANA_RETURN_IF_ERROR(CheckPointQuery(q));
  MOANA_ASSIGN_OR_RETURN(const Region region, QueryRegion(q));
  const uint64_t fingerprint = QueryFingerprint(q);
  std::optional<Cursor> cursor;
  if (!q.page_token.empty()) {
    MOANA_ASSIGN_OR_RETURN(cursor, DecodeToken(q.page_token, fingerprint));
  }

  MOANA_ASSIGN_OR_RETURN(Lease conn, Borrow());
  MOANA_ASSIGN_OR_RETURN(const auto streams, QueryStreams(conn.get(), q));
  PointPage page;
  if (streams.empty() || region.empty()) return page;

  const std::string sql = PointQuerySql(region.any, q.track_id.has_value());
  std::vector<Source> sources(streams.size());
  std::vector<std::unique_ptr<StatementResetter>> resetters;
  for (size_t i = 0; i < streams.size(); ++i) {
    Source& src = sources[i];
    src.key = streams[i].first;
    src.id = &streams[i].second;
    MOANA_ASSIGN_OR_RETURN(src.stmt, conn->Cached(sql, static_cast<int>(i)));
    resetters.push_back(std::make_unique<StatementResetter>(src.stmt));
    MOANA_RETURN_IF_ERROR(
        StartSource(*conn.get(), q, region, options_.use_region_index, cursor, src));
  }
  MOANA_RETURN_IF_ERROR(MergeSources(q, region, fingerprint, streams, sources, &page));
  return page;
}

absl::StatusOr<std::vector<PointRecord>> SqliteTrackStore::Impl::GetTrackPoints(
    absl::string_view stream_id, int64_t track_id) {
  MOANA_ASSIGN_OR_RETURN(TrackInfo info, GetTrack(stream_id, track_id));
  MOANA_ASSIGN_OR_RETURN(Lease conn, Borrow());
  MOANA_ASSIGN_OR_RETURN(int64_t key, LookupKey(conn.get(), stream_id));
  MOANA_ASSIGN_OR_RETURN(
      Statement * s,
      conn->Cached(absl::StrCat("SELECT ", kPointColumns,
                                " FROM points WHERE stream = ?1 AND ts_us >= ?3 AND ts_us <= ?4 "
                                "AND track_id = ?2 ORDER BY ts_us")));
  StatementResetter reset(s);
  s->BindInt64(1, key);
  s->BindInt64(2, track_id);
  s->BindInt64(3, info.first_seen_us);
  s->BindInt64(4, info.last_seen_us);
  std::vector<PointRecord> points;
  points.reserve(static_cast<size_t>(std::max<int64_t>(0, info.length)));
  for (;;) {
    MOANA_ASSIGN_OR_RETURN(bool row, s->Step());
    if (!row) break;
    ReadPoint(*s, &points.emplace_back());
  }
  return points;
}

}  // namespace moana::storage
