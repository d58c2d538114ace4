// The per-track summaries of table track_extents (schema version 3): how
// the writer extends them batch by batch, reads them again from the points
// when it must, and how the migration fills them.
#include "storage/sqlite_store_impl.h"

#include <algorithm>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"

namespace moana::storage {

using internal::Connection;
using internal::ExtentPoint;
using internal::ExtentPointOf;
using internal::Extents;
using internal::FillTrackExtents;
using internal::ReadExtent;
using internal::RecomputeExtents;
using internal::Statement;
using internal::StatementResetter;
using internal::TrackAgg;
using internal::TrackAggMap;
using internal::kExtentColumns;
using internal::kFlagMetric;
using internal::kMaxI64;
using internal::kMinI64;

namespace {

absl::Status LoadExtents(Connection& db, int64_t key, int64_t track, Extents* e) {
  MOANA_ASSIGN_OR_RETURN(
      Statement * s, db.Cached(absl::StrCat("SELECT ", kExtentColumns, " FROM track_extents "
                                            "WHERE stream = ?1 AND track_id = ?2")));
  StatementResetter reset(s);
  s->BindInt64(1, key);
  s->BindInt64(2, track);
  for (;;) {
    MOANA_ASSIGN_OR_RETURN(bool row, s->Step());
    if (!row) break;
    TrackExtent x;
    const int plane = ReadExtent(*s, 0, &x);
    if (plane >= 0 && plane < 3) e->plane[plane] = x;
  }
  return absl::OkStatus();
}

// Replaces the track's rows with `e` (a plane without points: no row).
absl::Status StoreExtents(Connection& db, int64_t key, int64_t track, const Extents& e,
                          bool may_shrink) {
  MOANA_ASSIGN_OR_RETURN(
      Statement * put,
      db.Cached(absl::StrCat("INSERT OR REPLACE INTO track_extents(stream, track_id, ",
                             kExtentColumns, ") VALUES(?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, "
                             "?10, ?11, ?12, ?13, ?14, ?15, ?16)")));
  for (int plane = 0; plane < 3; ++plane) {
    const TrackExtent& x = e.plane[plane];
    if (x.point_count == 0) {
      if (!may_shrink) continue;
      MOANA_ASSIGN_OR_RETURN(Statement * del,
                             db.Cached("DELETE FROM track_extents WHERE stream = ?1 AND "
                                       "track_id = ?2 AND plane = ?3"));
      del->BindInt64(1, key);
      del->BindInt64(2, track);
      del->BindInt64(3, plane);
      MOANA_RETURN_IF_ERROR(del->Run());
      continue;
    }
    put->BindInt64(1, key);
    put->BindInt64(2, track);
    put->BindInt64(3, plane);
    put->BindInt64(4, x.point_count);
    put->BindInt64(5, x.first_us);
    put->BindInt64(6, x.last_us);
    put->BindDouble(7, x.path_length);
    put->BindDouble(8, x.first_x);
    put->BindDouble(9, x.first_y);
    put->BindDouble(10, x.last_x);
    put->BindDouble(11, x.last_y);
    put->BindDouble(12, x.min_x);
    put->BindDouble(13, x.min_y);
    put->BindDouble(14, x.max_x);
    put->BindDouble(15, x.max_y);
    put->BindDouble(16, x.max_speed);
    MOANA_RETURN_IF_ERROR(put->Run());
  }
  return absl::OkStatus();
}

// Point columns of the extents: ts_us, track_id, box (4), ground (2), flags.
constexpr const char kExtentPointColumns[] =
    "ts_us, track_id, box_left, box_top, box_width, box_height, ground_x, ground_y, flags";

ExtentPoint ReadExtentPoint(const Statement& s, int c) {
  PointRecord p;
  p.timestamp_us = s.ColumnInt64(c);
  p.box.left = s.ColumnDouble(c + 2);
  p.box.top = s.ColumnDouble(c + 3);
  p.box.width = s.ColumnDouble(c + 4);
  p.box.height = s.ColumnDouble(c + 5);
  p.ground_x_m = s.ColumnDouble(c + 6);
  p.ground_y_m = s.ColumnDouble(c + 7);
  p.metric = (s.ColumnInt64(c + 8) & kFlagMetric) != 0;
  return ExtentPointOf(p);
}

}  // namespace

namespace internal {

// Reads kExtentColumns starting at column `c`; returns the plane.
int ReadExtent(const Statement& s, int c, TrackExtent* e) {
  const int plane = static_cast<int>(s.ColumnInt64(c));
  e->point_count = s.ColumnInt64(c + 1);
  e->first_us = s.ColumnInt64(c + 2);
  e->last_us = s.ColumnInt64(c + 3);
  e->path_length = s.ColumnDouble(c + 4);
  e->first_x = s.ColumnDouble(c + 5);
  e->first_y = s.ColumnDouble(c + 6);
  e->last_x = s.ColumnDouble(c + 7);
  e->last_y = s.ColumnDouble(c + 8);
  e->min_x = s.ColumnDouble(c + 9);
  e->min_y = s.ColumnDouble(c + 10);
  e->max_x = s.ColumnDouble(c + 11);
  e->max_y = s.ColumnDouble(c + 12);
  e->max_speed = s.ColumnDouble(c + 13);
  return plane;
}

// The track's extents again from its stored points (after a point was
// rewritten or came before the stored ones).
absl::Status RecomputeExtents(Connection& db, int64_t key, int64_t track) {
  MOANA_ASSIGN_OR_RETURN(
      Statement * range, db.Cached("SELECT first_seen_us, last_seen_us FROM tracks "
                                   "WHERE stream = ?1 AND track_id = ?2"));
  int64_t first = kMinI64, last = kMaxI64;
  {
    StatementResetter reset(range);
    range->BindInt64(1, key);
    range->BindInt64(2, track);
    MOANA_ASSIGN_OR_RETURN(bool row, range->Step());
    if (row) {
      first = range->ColumnInt64(0);
      last = range->ColumnInt64(1);
    }
  }
  MOANA_ASSIGN_OR_RETURN(
      Statement * s,
      db.Cached(absl::StrCat("SELECT ", kExtentPointColumns,
                             " FROM points WHERE stream = ?1 AND ts_us >= ?3 AND ts_us <= ?4 "
                             "AND track_id = ?2 ORDER BY ts_us")));
  Extents e;
  {
    StatementResetter reset(s);
    s->BindInt64(1, key);
    s->BindInt64(2, track);
    s->BindInt64(3, first);
    s->BindInt64(4, last);
    for (;;) {
      MOANA_ASSIGN_OR_RETURN(bool row, s->Step());
      if (!row) break;
      e.Add(ReadExtentPoint(*s, 0));
    }
  }
  return StoreExtents(db, key, track, e, /*may_shrink=*/true);
}

// Fills track_extents from every stored point (the migration to version 3),
// in one pass in the table's order, inside the caller's transaction.
absl::Status FillTrackExtents(Connection& db) {
  MOANA_ASSIGN_OR_RETURN(
      Statement * s, db.Cached(absl::StrCat("SELECT stream, ", kExtentPointColumns,
                                            " FROM points ORDER BY stream, ts_us, track_id")));
  absl::flat_hash_map<std::pair<int64_t, int64_t>, Extents> all;
  {
    StatementResetter reset(s);
    for (;;) {
      MOANA_ASSIGN_OR_RETURN(bool row, s->Step());
      if (!row) break;
      all[{s->ColumnInt64(0), s->ColumnInt64(2)}].Add(ReadExtentPoint(*s, 1));
    }
  }
  for (const auto& [k, e] : all) {
    MOANA_RETURN_IF_ERROR(StoreExtents(db, k.first, k.second, e, /*may_shrink=*/false));
  }
  return absl::OkStatus();
}

}  // namespace internal

absl::Status SqliteTrackStore::Impl::WriteTrackSummaries(TrackAggMap* agg) {
  absl::Status status;
  if (!agg->empty()) {
    absl::StatusOr<Statement*> s = writer_->Cached(
        "INSERT INTO tracks(stream, track_id, first_seen_us, last_seen_us, state, length) "
        "VALUES(?1, ?2, ?3, ?4, 0, ?5) ON CONFLICT(stream, track_id) DO UPDATE SET "
        "first_seen_us = min(first_seen_us, excluded.first_seen_us), "
        "last_seen_us = max(last_seen_us, excluded.last_seen_us), "
        "length = length + excluded.length");
    status = s.status();
    for (auto it = agg->begin(); status.ok() && it != agg->end(); ++it) {
      const auto [key, track] = it->first;
      TrackAgg& a = it->second;
      (*s)->BindInt64(1, key);
      (*s)->BindInt64(2, track);
      (*s)->BindInt64(3, a.info.first_seen_us);
      (*s)->BindInt64(4, a.info.last_seen_us);
      (*s)->BindInt64(5, a.info.length);
      status = (*s)->Run();
      if (!status.ok() || a.points.empty()) continue;
      // The extents: extended by the batch's points when they all come
      // after the stored ones (the usual case), else read again from the
      // points. A point written again (a crash resume) is never after the
      // stored ones, nor after its first write in this batch, so it is
      // always read again: the count stays that of the stored points.
      std::stable_sort(a.points.begin(), a.points.end(),
                       [](const ExtentPoint& x, const ExtentPoint& y) { return x.t_us < y.t_us; });
      status = WriteRegions(key, track, a.points);
      if (!status.ok()) continue;
      bool recompute = false;
      Extents e;
      if (auto cached = extents_cache_.find(it->first); cached != extents_cache_.end()) {
        e = cached->second;
      } else {
        status = LoadExtents(*writer_, key, track, &e);
      }
      for (size_t i = 0; status.ok() && !recompute && i < a.points.size(); ++i) {
        if (e.plane[0].point_count > 0 && a.points[i].t_us <= e.plane[0].last_us) {
          recompute = true;
        } else {
          e.Add(a.points[i]);
        }
      }
      if (!status.ok()) continue;
      if (recompute) {
        extents_cache_.erase(it->first);
        status = RecomputeExtents(*writer_, key, track);
      } else {
        status = StoreExtents(*writer_, key, track, e, /*may_shrink=*/false);
        if (extents_cache_.size() >= kMaxCachedExtents) extents_cache_.clear();
        if (status.ok()) extents_cache_[it->first] = e;
      }
    }
  }
  agg->clear();
  return status;
}

}  // namespace moana::storage
