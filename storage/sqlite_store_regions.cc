// The region index (R*Tree table point_regions, schema version 4): how the
// writer keeps a box per (stream, track, 10 s bucket) of points, and how a
// region query finds the time spans worth reading.
#include "storage/sqlite_store_impl.h"

#include <algorithm>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "core/common/status_macros.h"

namespace moana::storage {

using internal::Connection;
using internal::ExtentPoint;
using internal::RegionBox;
using internal::RegionBucket;
using internal::RegionKey;
using internal::RegionRow;
using internal::Statement;
using internal::StatementResetter;
using internal::TimeSpan;

namespace internal {

void RegionBox::Add(int64_t t_us, double x, double y) {
  if (empty) {
    min_x = max_x = x;
    min_y = max_y = y;
    first_us = last_us = t_us;
    empty = false;
    return;
  }
  min_x = std::min(min_x, x);
  max_x = std::max(max_x, x);
  min_y = std::min(min_y, y);
  max_y = std::max(max_y, y);
  first_us = std::min(first_us, t_us);
  last_us = std::max(last_us, t_us);
}

bool RegionBox::Merge(const RegionBox& o) {
  if (o.empty) return false;
  if (empty) {
    *this = o;
    return true;
  }
  const RegionBox before = *this;
  Add(o.first_us, o.min_x, o.min_y);
  Add(o.last_us, o.max_x, o.max_y);
  return before.min_x != min_x || before.max_x != max_x || before.min_y != min_y ||
         before.max_y != max_y || before.first_us != first_us || before.last_us != last_us;
}

absl::StatusOr<std::vector<TimeSpan>> RegionSpans(Connection& db, int64_t key,
                                                  std::optional<int64_t> track, double min_x,
                                                  double max_x, double min_y, double max_y,
                                                  int64_t lo_us, int64_t end_us) {
  // The R*Tree's boxes are rounded outwards, so these conditions keep every
  // row that meets the region; the time bounds are widened by a second for
  // the same reason and the exact spans tested below.
  MOANA_ASSIGN_OR_RETURN(
      Statement * s,
      db.Cached(track ? "SELECT first_us, last_us FROM point_regions WHERE min_x <= ?1 AND "
                        "max_x >= ?2 AND min_y <= ?3 AND max_y >= ?4 AND min_t <= ?5 AND "
                        "max_t >= ?6 AND min_s <= ?7 AND max_s >= ?7 AND track_id = ?8"
                      : "SELECT first_us, last_us FROM point_regions WHERE min_x <= ?1 AND "
                        "max_x >= ?2 AND min_y <= ?3 AND max_y >= ?4 AND min_t <= ?5 AND "
                        "max_t >= ?6 AND min_s <= ?7 AND max_s >= ?7"));
  StatementResetter reset(s);
  s->BindDouble(1, max_x);
  s->BindDouble(2, min_x);
  s->BindDouble(3, max_y);
  s->BindDouble(4, min_y);
  s->BindDouble(5, static_cast<double>(end_us) / 1e6 + 1);
  s->BindDouble(6, static_cast<double>(lo_us) / 1e6 - 1);
  s->BindInt64(7, key);
  if (track) s->BindInt64(8, *track);
  std::vector<TimeSpan> spans;
  for (;;) {
    MOANA_ASSIGN_OR_RETURN(bool row, s->Step());
    if (!row) break;
    const TimeSpan span{std::max(lo_us, s->ColumnInt64(0)), s->ColumnInt64(1)};
    if (span.last_us < lo_us || span.first_us >= end_us) continue;
    spans.push_back(span);
  }
  std::sort(spans.begin(), spans.end(),
            [](const TimeSpan& a, const TimeSpan& b) { return a.first_us < b.first_us; });
  std::vector<TimeSpan> merged;
  for (const TimeSpan& span : spans) {
    if (!merged.empty() && span.first_us <= merged.back().last_us) {
      merged.back().last_us = std::max(merged.back().last_us, span.last_us);
    } else {
      merged.push_back(span);
    }
  }
  return merged;
}

absl::StatusOr<int64_t> DeleteOldRegionRows(Connection& db, int64_t key, int64_t cutoff_us,
                                            int64_t limit) {
  // An R*Tree cannot be changed by a statement that reads it (SQLITE_LOCKED):
  // the ids first, then the rows. max_t (seconds) is rounded up to a 32-bit
  // float, by at most 2^-23 of it: the index finds the rows up to a margin
  // past the cutoff, and last_us decides.
  MOANA_ASSIGN_OR_RETURN(
      Statement * find,
      db.Cached("SELECT id FROM point_regions WHERE max_t < ?2 / 1e6 + abs(?2 / 1e6) / 4194304 "
                "+ 1 AND min_s <= ?1 AND max_s >= ?1 AND last_us < ?2 LIMIT ?3"));
  std::vector<int64_t> ids;
  {
    StatementResetter reset(find);
    find->BindInt64(1, key);
    find->BindInt64(2, cutoff_us);
    find->BindInt64(3, limit);
    for (;;) {
      MOANA_ASSIGN_OR_RETURN(bool row, find->Step());
      if (!row) break;
      ids.push_back(find->ColumnInt64(0));
    }
  }
  MOANA_ASSIGN_OR_RETURN(Statement * del, db.Cached("DELETE FROM point_regions WHERE id = ?1"));
  for (int64_t id : ids) {
    del->BindInt64(1, id);
    MOANA_RETURN_IF_ERROR(del->Run());
  }
  return static_cast<int64_t>(ids.size());
}

}  // namespace internal

namespace {

// Binds ?1..?6 (the box and its span in seconds) of the point_regions
// statements; the seconds are rounded outwards by the R*Tree itself.
void BindRegionBox(Statement* s, const RegionBox& b) {
  s->BindDouble(1, b.min_x);
  s->BindDouble(2, b.max_x);
  s->BindDouble(3, b.min_y);
  s->BindDouble(4, b.max_y);
  s->BindDouble(5, static_cast<double>(b.first_us) / 1e6);
  s->BindDouble(6, static_cast<double>(b.last_us) / 1e6);
}

// Inserts a point_regions row for the track's points in `box`; returns its id.
absl::StatusOr<int64_t> InsertRegionRow(Connection& db, int64_t key, int64_t track,
                                        const RegionBox& box) {
  MOANA_ASSIGN_OR_RETURN(
      Statement * insert,
      db.Cached("INSERT INTO point_regions(min_x, max_x, min_y, max_y, min_t, max_t, min_s, "
                "max_s, track_id, first_us, last_us) VALUES(?1, ?2, ?3, ?4, ?5, ?6, ?7, ?7, ?8, "
                "?9, ?10)"));
  BindRegionBox(insert, box);
  insert->BindInt64(7, key);
  insert->BindInt64(8, track);
  insert->BindInt64(9, box.first_us);
  insert->BindInt64(10, box.last_us);
  MOANA_RETURN_IF_ERROR(insert->Run());
  return db.QueryInt64("SELECT last_insert_rowid()");
}

}  // namespace

namespace internal {

absl::Status FillPointRegions(Connection& db) {
  // Table order is (stream, ts_us, track_id): a stream's buckets come in
  // time order, so the boxes of a bucket are complete when the next starts.
  MOANA_ASSIGN_OR_RETURN(
      Statement * s, db.Cached("SELECT stream, ts_us, track_id, ground_x, ground_y FROM points "
                               "ORDER BY stream, ts_us, track_id"));
  absl::flat_hash_map<int64_t, RegionBox> boxes;  // by track, of the current bucket
  int64_t stream = 0, bucket = 0;
  auto flush = [&]() -> absl::Status {
    for (const auto& [track, box] : boxes) {
      MOANA_RETURN_IF_ERROR(InsertRegionRow(db, stream, track, box).status());
    }
    boxes.clear();
    return absl::OkStatus();
  };
  StatementResetter reset(s);
  for (;;) {
    MOANA_ASSIGN_OR_RETURN(bool row, s->Step());
    if (!row) break;
    const int64_t ts_us = s->ColumnInt64(1);
    if (s->ColumnInt64(0) != stream || RegionBucket(ts_us) != bucket) {
      MOANA_RETURN_IF_ERROR(flush());
      stream = s->ColumnInt64(0);
      bucket = RegionBucket(ts_us);
    }
    boxes[s->ColumnInt64(2)].Add(ts_us, s->ColumnDouble(3), s->ColumnDouble(4));
  }
  return flush();
}

}  // namespace internal

absl::Status SqliteTrackStore::Impl::WriteRegions(int64_t key, int64_t track,
                                                  const std::vector<ExtentPoint>& points) {
  Connection& db = *writer_;
  MOANA_ASSIGN_OR_RETURN(
      Statement * update,
      db.Cached("UPDATE point_regions SET min_x = ?1, max_x = ?2, min_y = ?3, max_y = ?4, "
                "min_t = ?5, max_t = ?6, first_us = ?9, last_us = ?10 WHERE id = ?11"));
  size_t i = 0;
  while (i < points.size()) {
    // The run of points in one bucket (the points are in time order).
    const int64_t bucket = RegionBucket(points[i].t_us);
    RegionBox box;
    for (; i < points.size() && RegionBucket(points[i].t_us) == bucket; ++i) {
      box.Add(points[i].t_us, points[i].ground_x, points[i].ground_y);
    }
    const RegionKey rk{key, track, bucket};
    auto cached = region_cache_.find(rk);
    if (cached != region_cache_.end()) {
      if (!cached->second.box.Merge(box)) continue;
      BindRegionBox(update, cached->second.box);
      update->BindInt64(9, cached->second.box.first_us);
      update->BindInt64(10, cached->second.box.last_us);
      update->BindInt64(11, cached->second.id);
      MOANA_RETURN_IF_ERROR(update->Run());
      if (db.Changes() > 0) continue;
      // Retention deleted the row: the points get a new one.
      box = cached->second.box;
      region_cache_.erase(cached);
    }
    MOANA_ASSIGN_OR_RETURN(int64_t id, InsertRegionRow(db, key, track, box));
    if (region_cache_.size() >= kMaxCachedRegions) region_cache_.clear();
    region_cache_[rk] = RegionRow{id, box};
  }
  return absl::OkStatus();
}

}  // namespace moana::storage
