#include "storage/sqlite_track_store.h"

#include <pthread.h>

#include <algorithm>
#include <cmath>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <filesystem>
#include <limits>
#include <mutex>
#include <thread>
#include <utility>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/container/flat_hash_map.h"
#include "absl/container/flat_hash_set.h"
#include "absl/strings/escaping.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/synchronization/mutex.h"
#include "core/common/logging.h"
#include "core/common/status_macros.h"
#include "storage/polygon.h"
#include "storage/sqlite_connection.h"
#include "storage/sqlite_schema.h"
#include "storage/quoted_input.h"

namespace moana::storage {

using internal::Connection;
using internal::Statement;
using internal::StatementResetter;

namespace {

constexpr int64_t kMinI64 = std::numeric_limits<int64_t>::min();
constexpr int64_t kMaxI64 = std::numeric_limits<int64_t>::max();
constexpr int kFlagInterpolated = 1;
constexpr int kFlagMetric = 2;
constexpr size_t kMaxStreamIdBytes = 256;
constexpr size_t kMaxFailuresKept = 1024;

bool Finite(double v) { return std::isfinite(v); }

absl::Status CheckStreamId(absl::string_view id, absl::string_view field) {
  if (id.empty()) return absl::InvalidArgumentError(absl::StrCat(field, " is empty"));
  if (id.size() > kMaxStreamIdBytes) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " has ", id.size(), " bytes (at most ", kMaxStreamIdBytes, ")"));
  }
  return absl::OkStatus();
}

absl::Status CheckPoint(const PointRecord& p, size_t index) {
  auto bad = [&](absl::string_view field) {
    return absl::InvalidArgumentError(absl::StrCat("points[", index, "].", field,
                                                   " is not finite"));
  };
  if (p.track_id <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("points[", index, "].track_id is ", p.track_id, " (must be > 0)"));
  }
  if (!Finite(p.box.left)) return bad("box.left");
  if (!Finite(p.box.top)) return bad("box.top");
  if (!Finite(p.box.width)) return bad("box.width");
  if (!Finite(p.box.height)) return bad("box.height");
  if (!Finite(p.ground_x_m)) return bad("ground_x_m");
  if (!Finite(p.ground_y_m)) return bad("ground_y_m");
  if (!Finite(p.confidence)) return bad("confidence");
  return absl::OkStatus();
}

// Even-odd rule (crossing number) on the ground plane.
bool InsidePolygon(const std::vector<GroundVertex>& poly, double x, double y) {
  bool inside = false;
  for (size_t i = 0, j = poly.size() - 1; i < poly.size(); j = i++) {
    const double xi = poly[i].x_m, yi = poly[i].y_m, xj = poly[j].x_m, yj = poly[j].y_m;
    if ((yi > y) != (yj > y) && x < (xj - xi) * (y - yi) / (yj - yi) + xi) inside = !inside;
  }
  return inside;
}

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

TrackInfo ReadTrack(const Statement& s, absl::string_view stream_id) {
  TrackInfo t;
  t.stream_id = std::string(stream_id);
  t.track_id = s.ColumnInt64(0);
  t.first_seen_us = s.ColumnInt64(1);
  t.last_seen_us = s.ColumnInt64(2);
  t.state = static_cast<TrackState>(s.ColumnInt64(3));
  t.length = s.ColumnInt64(4);
  return t;
}

StreamInfo ReadStream(const Statement& s) {
  // Columns: stream_id, site, camera_id, calibration, options, frame_rate_hz,
  // image_width, image_height, opened_at_us, closed_at_us, self_calibration.
  StreamInfo info;
  info.stream_id = s.ColumnText(0);
  info.site = s.ColumnText(1);
  info.camera_id = s.ColumnText(2);
  info.calibration = s.ColumnText(3);
  info.options = s.ColumnBlob(4);
  info.frame_rate_hz = s.ColumnDouble(5);
  info.image_width = static_cast<int32_t>(s.ColumnInt64(6));
  info.image_height = static_cast<int32_t>(s.ColumnInt64(7));
  info.opened_at_us = s.ColumnInt64(8);
  if (!s.ColumnIsNull(9)) info.closed_at_us = s.ColumnInt64(9);
  info.self_calibration = s.ColumnText(10);
  return info;
}

constexpr const char kStreamColumns[] =
    "stream_id, site, camera_id, calibration, options, frame_rate_hz, image_width, "
    "image_height, opened_at_us, closed_at_us, self_calibration";

// ---------------------------------------------------------------------------
// Track summaries (table track_extents, schema version 3).

// What a point adds to its track's extents.
struct ExtentPoint {
  int64_t t_us = 0;
  double ground_x = 0, ground_y = 0;  // the ground columns
  double foot_x = 0, foot_y = 0;      // the box's foot point
  bool metric = false;
};

ExtentPoint ExtentPointOf(const PointRecord& p) {
  return {p.timestamp_us, p.ground_x_m, p.ground_y_m, p.box.foot_x(), p.box.foot_y(), p.metric};
}

// A track's extents in the three planes (TrackSummaryRecord);
// plane[2].point_count == 0: no metric point.
struct Extents {
  TrackExtent plane[3];
  void Add(const ExtentPoint& p) {
    plane[0].Extend(p.t_us, p.ground_x, p.ground_y);
    plane[1].Extend(p.t_us, p.foot_x, p.foot_y);
    if (p.metric) plane[2].Extend(p.t_us, p.ground_x, p.ground_y);
  }
};

// A batch's effect on one track: its summary row's update and the points
// it wrote (for the extents).
struct TrackAgg {
  TrackInfo info;
  std::vector<ExtentPoint> points;
};
using TrackAggMap = absl::flat_hash_map<std::pair<int64_t, int64_t>, TrackAgg>;

constexpr const char kExtentColumns[] =
    "plane, point_count, first_us, last_us, path_length, first_x, first_y, last_x, last_y, "
    "min_x, min_y, max_x, max_y, max_speed";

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

// One queued write.
struct Op {
  enum class Kind {
    kOpenStream,
    kCloseStream,
    kPoints,
    kTrackState,
    kGallery,
    kSnapshot,
    kSelfCalibration,
  };
  Kind kind = Kind::kPoints;
  Ticket ticket = 0;
  std::string stream_id;
  StreamInfo info;
  std::vector<PointRecord> points;
  int64_t track_id = 0;
  TrackState state = TrackState::kActive;
  int64_t timestamp_us = 0;
  GalleryEntry gallery;
  SnapshotRecord snapshot;
  std::string text;  // kSelfCalibration
  int64_t queued_bytes = 0;  // QueuedBytes(*this), set by Enqueue
};

// The approximate memory a queued write holds (SqliteTrackStoreOptions::
// max_queue_bytes): the Op itself, its points and its strings and blobs.
int64_t QueuedBytes(const Op& op) {
  const size_t n = sizeof(Op) + op.points.size() * sizeof(PointRecord) + op.stream_id.size() +
                   op.info.stream_id.size() + op.info.site.size() + op.info.camera_id.size() +
                   op.info.calibration.size() + op.info.self_calibration.size() +
                   op.info.options.size() + op.gallery.model.size() + op.snapshot.blob.size() +
                   op.text.size();
  return static_cast<int64_t>(n);
}

// RecordErrorLocked logs at most one error this often.
constexpr absl::Duration kErrorLogInterval = absl::Seconds(10);

struct Failure {
  Ticket lo = 0;  // inclusive range of tickets
  Ticket hi = 0;
  absl::Status status;
};

}  // namespace

absl::Status SqliteTrackStoreOptions::Validate() const {
  auto bad = [](absl::string_view field, auto value, absl::string_view want) {
    return absl::InvalidArgumentError(
        absl::StrCat("SqliteTrackStoreOptions.", field, " is ", value, " (", want, ")"));
  };
  if (path.empty()) return absl::InvalidArgumentError("SqliteTrackStoreOptions.path is empty");
  if (max_queue_points < 1) return bad("max_queue_points", max_queue_points, "must be >= 1");
  if (max_queue_items < 1) return bad("max_queue_items", max_queue_items, "must be >= 1");
  if (max_queue_bytes < 1) return bad("max_queue_bytes", max_queue_bytes, "must be >= 1");
  if (max_gallery_entries_per_track < 1) {
    return bad("max_gallery_entries_per_track", max_gallery_entries_per_track, "must be >= 1");
  }
  if (enqueue_wait < absl::ZeroDuration()) {
    return bad("enqueue_wait", absl::FormatDuration(enqueue_wait), "must be >= 0");
  }
  if (batch_max_points < 1) return bad("batch_max_points", batch_max_points, "must be >= 1");
  if (batch_max_items < 1) return bad("batch_max_items", batch_max_items, "must be >= 1");
  if (batch_max_delay < absl::ZeroDuration()) {
    return bad("batch_max_delay", absl::FormatDuration(batch_max_delay), "must be >= 0");
  }
  if (max_batch_attempts < 1) return bad("max_batch_attempts", max_batch_attempts, "must be >= 1");
  if (retry_backoff < absl::ZeroDuration()) {
    return bad("retry_backoff", absl::FormatDuration(retry_backoff), "must be >= 0");
  }
  if (read_connections < 1 || read_connections > 64) {
    return bad("read_connections", read_connections, "must be in 1..64");
  }
  if (busy_timeout < absl::ZeroDuration()) {
    return bad("busy_timeout", absl::FormatDuration(busy_timeout), "must be >= 0");
  }
  if (cache_size_kib < 0) return bad("cache_size_kib", cache_size_kib, "must be >= 0");
  if (query_time_limit < absl::ZeroDuration()) {
    return bad("query_time_limit", absl::FormatDuration(query_time_limit), "must be >= 0");
  }
  if (retention < absl::ZeroDuration()) {
    return bad("retention", absl::FormatDuration(retention), "must be >= 0");
  }
  if (retention_interval <= absl::ZeroDuration()) {
    return bad("retention_interval", absl::FormatDuration(retention_interval), "must be > 0");
  }
  if (retention_batch_rows < 1) {
    return bad("retention_batch_rows", retention_batch_rows, "must be >= 1");
  }
  if (max_page_count < 0) return bad("max_page_count", max_page_count, "must be >= 0");
  return absl::OkStatus();
}

class SqliteTrackStore::Impl {
 public:
  explicit Impl(const SqliteTrackStoreOptions& options)
      : options_(options), memory_(options.path == ":memory:") {}
  ~Impl() { (void)Close(absl::Now() + absl::Seconds(10)); }

  absl::Status Init();

  absl::StatusOr<Ticket> Enqueue(Op op, size_t weight);
  absl::Status WaitDurable(Ticket ticket, absl::Time deadline);
  absl::Status Flush(absl::Time deadline);
  absl::Status Close(absl::Time deadline);
  Ticket durable_through() const {
    absl::MutexLock l(&mu_);
    return durable_through_;
  }
  absl::StatusOr<int64_t> DurableFrameIndex(absl::string_view stream_id) const;
  StoreHealth health() const;
  bool IsKnownStream(absl::string_view id) const {
    absl::MutexLock l(&mu_);
    return known_streams_.contains(id);
  }
  absl::StatusOr<int64_t> RunRetention(absl::Time deadline);

  // Queries.
  absl::StatusOr<PointPage> QueryPoints(const PointQuery& query);
  absl::StatusOr<std::vector<PointRecord>> GetTrackPoints(absl::string_view stream_id,
                                                          int64_t track_id);
  absl::StatusOr<TrackInfo> GetTrack(absl::string_view stream_id, int64_t track_id);
  absl::StatusOr<std::vector<TrackInfo>> TracksActiveAt(absl::string_view stream_id,
                                                        int64_t timestamp_us);
  absl::StatusOr<std::vector<TrackSummaryRecord>> TrackSummaries(absl::string_view stream_id);
  absl::StatusOr<std::vector<GalleryEntry>> GetGallery(absl::string_view stream_id,
                                                       int64_t track_id);
  absl::StatusOr<std::vector<StreamInfo>> ListStreams(absl::string_view site);
  absl::StatusOr<StreamInfo> GetStream(absl::string_view stream_id);
  absl::StatusOr<SnapshotRecord> LatestSnapshot(absl::string_view stream_id);
  absl::StatusOr<int64_t> DatabaseBytes();

  const SqliteTrackStoreOptions& options() const { return options_; }

 private:
  // A borrowed query connection; returned to the pool (or the writer lock
  // released, for :memory:) when destroyed.
  class Lease {
   public:
    Lease(Impl* impl, Connection* conn, std::unique_lock<std::mutex> memory_lock)
        : impl_(impl), conn_(conn), memory_lock_(std::move(memory_lock)) {}
    Lease(Lease&& o) noexcept
        : impl_(o.impl_), conn_(o.conn_), memory_lock_(std::move(o.memory_lock_)) {
      o.conn_ = nullptr;
    }
    Lease& operator=(Lease&&) = delete;
    ~Lease() {
      if (conn_ != nullptr) conn_->StopTimeLimit();
      if (conn_ != nullptr && !impl_->memory_) impl_->ReturnReader(conn_);
    }
    Connection* operator->() const { return conn_; }
    Connection* get() const { return conn_; }

   private:
    Impl* impl_;
    Connection* conn_;
    std::unique_lock<std::mutex> memory_lock_;
  };

  absl::Status CheckAndMigrate();
  absl::Status ConfigureWriter();
  absl::StatusOr<Lease> Borrow();
  void ReturnReader(Connection* conn);
  std::unique_lock<std::mutex> LockWriterDb() {
    return memory_ ? std::unique_lock<std::mutex>(memory_db_mu_) : std::unique_lock<std::mutex>();
  }
  // The stream's key as the query connection sees it; NOT_FOUND when absent.
  absl::StatusOr<int64_t> LookupKey(Connection* conn, absl::string_view stream_id);

  // Writer thread.
  void WriterLoop();
  void CommitBatch(std::vector<Op>& batch);
  // OK while the file at options_.path is the database the writer has
  // open. Once it is not (deleted, or replaced by another file, while the
  // server runs; SQLite would go on writing to the unlinked file, and a
  // restart would find nothing), saves what was committed (SaveOpenCopy) and
  // fails for good with DATA_LOSS saying where it went.
  absl::Status CheckFileInPlace();
  // VACUUM INTO `path` from the open database. `at_old_path`: `path` is
  // options_.path, whose WAL and shared-memory files (the old database's)
  // are removed first.
  absl::Status SaveOpenCopy(const std::string& path, bool at_old_path);
  // Records that `op`'s points (if it has any) were not stored.
  void NoteLostPoints(const Op& op);
  absl::Status ApplyBatch(std::vector<Op>& batch,
                          std::vector<std::pair<Ticket, absl::Status>>* op_errors,
                          absl::flat_hash_map<std::string, int64_t>* frames, int64_t* points);
  absl::Status ApplyOp(Op& op, std::vector<std::pair<Ticket, absl::Status>>* op_errors,
                       absl::flat_hash_map<std::string, int64_t>* frames, int64_t* points,
                       TrackAggMap* agg);
  absl::Status WriteTrackSummaries(
      TrackAggMap* agg);
  absl::Status LoadStreamKeys();
  void RetentionStep();
  absl::StatusOr<int64_t> DeleteOldRows(int table, int64_t stream_key, int64_t cutoff_us);
  // Makes again, in one transaction, the summaries of up to
  // retention_batch_rows tracks of the stream after *after_track (by id)
  // that have points on both sides of the cutoff (those before it just
  // deleted); advances *after_track; returns how many.
  absl::StatusOr<int64_t> ResummarizeCutTracks(int64_t stream_key, int64_t cutoff_us,
                                               int64_t* after_track);
  static constexpr int kResummarize = 4;
  bool RetentionDueLocked() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  void RecordErrorLocked(const absl::Status& s) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status FailureSinceLocked(Ticket after, Ticket through) const
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Time Clock() const { return options_.clock ? options_.clock() : absl::Now(); }

  const SqliteTrackStoreOptions options_;
  const bool memory_;

  std::unique_ptr<Connection> writer_;  // used by the writer thread (and Init)
  std::mutex memory_db_mu_;              // :memory: only: serializes writer_ users

  std::mutex pool_mu_;
  std::condition_variable pool_cv_;
  std::vector<std::unique_ptr<Connection>> readers_;  // owned, all of them
  std::vector<Connection*> free_readers_;
  bool readers_closed_ = false;

  // Writer-thread state.
  absl::flat_hash_map<std::string, int64_t> stream_keys_;
  // Writer thread only. Per stream, the first frame whose points could not
  // be stored (their write failed): a snapshot of that frame or a later one
  // is not stored, because a resume from it would skip the lost points; a
  // resume from an older snapshot tracks and writes them again. Cleared when
  // the stream's close is committed (it then starts afresh).
  absl::flat_hash_map<std::string, int64_t> lost_from_frame_;
  // Writer thread only. The committed extents of recently written tracks
  // (what track_extents holds for them), so that a batch need not read
  // them back; cleared when a transaction rolls back or retention changes
  // the table, and when it reaches kMaxCachedExtents tracks.
  absl::flat_hash_map<std::pair<int64_t, int64_t>, Extents> extents_cache_;
  static constexpr size_t kMaxCachedExtents = 100'000;
  // Writer thread only. Not OK once the file at options_.path is no longer
  // the database the writer has open (CheckFileInPlace): every later batch
  // fails with it.
  absl::Status file_moved_;
  struct RetentionWork {
    // 0 points, 1 galleries, 2 tracks, 3 track_extents, kResummarize: the
    // summaries of tracks whose older points were deleted, made again.
    int table = 0;
    int64_t stream_key = 0;
    int64_t after_track = 0;  // kResummarize: the last track done
  };
  std::vector<RetentionWork> retention_work_;
  size_t retention_next_ = 0;
  int64_t retention_cutoff_us_ = 0;
  int64_t retention_pass_deleted_ = 0;

  std::thread writer_thread_;

  mutable absl::Mutex mu_;
  absl::CondVar work_cv_;     // writer: work arrived / flush / stop
  absl::CondVar room_cv_;     // producers: room in the queue
  absl::CondVar durable_cv_;  // waiters: durable_through_ advanced, retention pass done
  std::deque<Op> queue_ ABSL_GUARDED_BY(mu_);
  int64_t queued_points_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t queued_bytes_ ABSL_GUARDED_BY(mu_) = 0;  // sum of the queued ops' queued_bytes
  Ticket next_ticket_ ABSL_GUARDED_BY(mu_) = 0;  // last issued
  Ticket durable_through_ ABSL_GUARDED_BY(mu_) = 0;
  Ticket flush_through_ ABSL_GUARDED_BY(mu_) = 0;
  Ticket flush_reported_through_ ABSL_GUARDED_BY(mu_) = 0;
  bool accepting_ ABSL_GUARDED_BY(mu_) = false;
  bool stop_ ABSL_GUARDED_BY(mu_) = false;
  bool closed_ ABSL_GUARDED_BY(mu_) = false;
  absl::Status close_status_ ABSL_GUARDED_BY(mu_);
  absl::Time close_deadline_ ABSL_GUARDED_BY(mu_) = absl::InfiniteFuture();
  absl::flat_hash_set<std::string> known_streams_ ABSL_GUARDED_BY(mu_);
  absl::flat_hash_map<std::string, int64_t> durable_frame_ ABSL_GUARDED_BY(mu_);
  std::deque<Failure> failures_ ABSL_GUARDED_BY(mu_);
  StoreHealth health_ ABSL_GUARDED_BY(mu_);
  absl::Time last_error_logged_ ABSL_GUARDED_BY(mu_) = absl::InfinitePast();
  int64_t errors_not_logged_ ABSL_GUARDED_BY(mu_) = 0;
  bool retention_requested_ ABSL_GUARDED_BY(mu_) = false;
  bool retention_active_ ABSL_GUARDED_BY(mu_) = false;
  int64_t retention_passes_started_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t retention_passes_done_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t retention_last_deleted_ ABSL_GUARDED_BY(mu_) = 0;
  absl::Time next_retention_ ABSL_GUARDED_BY(mu_) = absl::InfiniteFuture();
};

// ---------------------------------------------------------------------------
// Opening.

absl::Status SqliteTrackStore::Impl::Init() {
  if (static_cast<size_t>(kSchemaVersion) != internal::Migrations().size()) {
    return absl::InternalError("kSchemaVersion does not match the number of migrations");
  }
  MOANA_ASSIGN_OR_RETURN(writer_, Connection::Open(options_.path,
                                                   Connection::Mode::kReadWriteCreate,
                                                   options_.busy_timeout));
  MOANA_RETURN_IF_ERROR(CheckAndMigrate());
  MOANA_RETURN_IF_ERROR(ConfigureWriter());
  MOANA_RETURN_IF_ERROR(LoadStreamKeys());
  // A :memory: store's queries use the writer's connection: the limit is
  // armed only while a query holds it (Borrow .. ~Lease).
  if (memory_) {
    writer_->SetTimeLimit(options_.query_time_limit, options_.query_time_limit_name,
                          options_.query_clock);
  }
  if (!memory_) {
    for (int i = 0; i < options_.read_connections; ++i) {
      MOANA_ASSIGN_OR_RETURN(std::unique_ptr<Connection> reader,
                             Connection::Open(options_.path, Connection::Mode::kReadOnly,
                                              options_.busy_timeout));
      MOANA_RETURN_IF_ERROR(reader->Execute(absl::StrCat(
          "PRAGMA query_only = ON; PRAGMA cache_size = -", options_.cache_size_kib, ";")));
      reader->SetTimeLimit(options_.query_time_limit, options_.query_time_limit_name,
                           options_.query_clock);
      free_readers_.push_back(reader.get());
      readers_.push_back(std::move(reader));
    }
  }
  {
    absl::MutexLock l(&mu_);
    for (const auto& [id, key] : stream_keys_) known_streams_.insert(id);
    accepting_ = true;
    if (options_.retention > absl::ZeroDuration()) {
      next_retention_ = absl::Now() + options_.retention_interval;
    }
  }
  writer_thread_ = std::thread([this] {
    // Named, so that a profile or load_bench can tell the store's CPU time
    // (/proc/PID/task/TID/comm) from the rest.
    pthread_setname_np(pthread_self(), "moana-writer");
    WriterLoop();
  });
  return absl::OkStatus();
}

absl::Status SqliteTrackStore::Impl::CheckAndMigrate() {
  Connection& db = *writer_;
  // The first read of the file: a file that is not a database fails here.
  MOANA_ASSIGN_OR_RETURN(int64_t app_id, db.QueryInt64("PRAGMA application_id"));
  MOANA_ASSIGN_OR_RETURN(int64_t version, db.QueryInt64("PRAGMA user_version"));
  if (app_id == 0 && version == 0) {
    MOANA_ASSIGN_OR_RETURN(Statement * s,
                           db.Cached("SELECT name FROM sqlite_master WHERE type = 'table' "
                                     "ORDER BY name"));
    StatementResetter reset(s);
    std::vector<std::string> tables;
    for (;;) {
      MOANA_ASSIGN_OR_RETURN(bool row, s->Step());
      if (!row) break;
      tables.push_back(s->ColumnText(0));
    }
    if (!tables.empty()) {
      return absl::FailedPreconditionError(absl::StrCat(
          options_.path, ": not a moana track database: it has tables (",
          absl::StrJoin(tables, ", "), ") but no moana application_id and schema version 0"));
    }
  } else if (app_id != kApplicationId) {
    return absl::FailedPreconditionError(absl::StrCat(
        options_.path, ": not a moana track database: application_id is ", app_id,
        " (expected ", kApplicationId, "), user_version ", version));
  } else if (version > kSchemaVersion) {
    return absl::FailedPreconditionError(absl::StrCat(
        options_.path, ": database schema version ", version,
        " is newer than this build supports (", kSchemaVersion,
        "); open it with a newer moana-server"));
  } else if (version < 0) {
    return absl::FailedPreconditionError(
        absl::StrCat(options_.path, ": invalid schema version ", version));
  }
  // WAL first, so that the migrations are already journaled that way.
  if (!memory_) {
    MOANA_ASSIGN_OR_RETURN(Statement * s, db.Cached("PRAGMA journal_mode = WAL"));
    StatementResetter reset(s);
    MOANA_ASSIGN_OR_RETURN(bool row, s->Step());
    const std::string mode = row ? s->ColumnText(0) : "";
    if (mode != "wal") {
      return absl::FailedPreconditionError(absl::StrCat(
          options_.path, ": cannot switch the database to WAL mode (journal_mode is \"", mode,
          "\"); is the folder on a file system without shared memory?"));
    }
  }
  const auto migrations = internal::Migrations();
  for (int64_t v = version + 1; v <= kSchemaVersion; ++v) {
    MOANA_RETURN_IF_ERROR(db.Execute("BEGIN IMMEDIATE"));
    absl::Status s = db.Execute(migrations[v - 1]);
    // Version 3's table is filled from the stored points, which SQL alone
    // cannot do in the writer's exact arithmetic.
    if (s.ok() && v == 3) s = FillTrackExtents(db);
    if (s.ok()) {
      s = db.Execute(absl::StrCat("PRAGMA application_id = ", kApplicationId,
                                  "; PRAGMA user_version = ", v, ";"));
    }
    if (s.ok()) s = db.Execute("COMMIT");
    if (!s.ok()) {
      (void)db.Execute("ROLLBACK");
      return absl::Status(s.code(), absl::StrCat("migrating to schema version ", v, ": ",
                                                 s.message()));
    }
    MOANA_LOG(INFO) << options_.path << ": schema migrated to version " << v;
  }
  return absl::OkStatus();
}

absl::Status SqliteTrackStore::Impl::ConfigureWriter() {
  std::string sql = absl::StrCat("PRAGMA synchronous = NORMAL; PRAGMA temp_store = MEMORY; "
                                 "PRAGMA cache_size = -",
                                 options_.cache_size_kib, ";");
  if (options_.max_page_count > 0) {
    absl::StrAppend(&sql, "PRAGMA max_page_count = ", options_.max_page_count, ";");
  }
  return writer_->Execute(sql);
}

absl::Status SqliteTrackStore::Impl::LoadStreamKeys() {
  stream_keys_.clear();
  MOANA_ASSIGN_OR_RETURN(Statement * s,
                         writer_->Cached("SELECT stream_id, stream_key FROM streams"));
  StatementResetter reset(s);
  for (;;) {
    MOANA_ASSIGN_OR_RETURN(bool row, s->Step());
    if (!row) break;
    stream_keys_[s->ColumnText(0)] = s->ColumnInt64(1);
  }
  return absl::OkStatus();
}

// ---------------------------------------------------------------------------
// Queue.

absl::StatusOr<Ticket> SqliteTrackStore::Impl::Enqueue(Op op, size_t weight) {
  absl::MutexLock l(&mu_);
  if (!accepting_) {
    return absl::UnavailableError(absl::StrCat(options_.path, ": the track store is closed"));
  }
  if (!health_.writer_status.ok()) return health_.writer_status;
  if (op.kind != Op::Kind::kOpenStream && !known_streams_.contains(op.stream_id)) {
    return absl::NotFoundError(absl::StrCat("stream_id ", QuoteInput(op.stream_id),
                                            " is not open in the track store"));
  }
  const int64_t w = static_cast<int64_t>(weight);
  op.queued_bytes = QueuedBytes(op);
  const int64_t b = op.queued_bytes;
  auto has_room = [&]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    // An oversized write is admitted into an empty queue, so it is never
    // refused for good.
    return queue_.empty() ||
           (static_cast<int64_t>(queue_.size()) < options_.max_queue_items &&
            queued_points_ + w <= options_.max_queue_points &&
            queued_bytes_ + b <= options_.max_queue_bytes);
  };
  if (!has_room() && options_.enqueue_wait > absl::ZeroDuration()) {
    const absl::Time deadline = absl::Now() + options_.enqueue_wait;
    while (!has_room() && accepting_ && absl::Now() < deadline) {
      room_cv_.WaitWithDeadline(&mu_, deadline);
    }
    if (!accepting_) {
      return absl::UnavailableError(absl::StrCat(options_.path, ": the track store is closed"));
    }
  }
  if (!has_room()) {
    ++health_.rejected_full;
    std::string why = absl::StrCat(options_.path, ": the write queue is full (", queue_.size(),
                                   " writes, ", queued_points_, " points, ", queued_bytes_,
                                   " bytes waiting; max_queue_bytes ", options_.max_queue_bytes,
                                   ")");
    if (!health_.last_error.ok()) {
      absl::StrAppend(&why, "; last write error: ", health_.last_error.message());
    }
    return absl::ResourceExhaustedError(why);
  }
  if (op.kind == Op::Kind::kOpenStream) known_streams_.insert(op.stream_id);
  const bool was_empty = queue_.empty();
  op.ticket = ++next_ticket_;
  const Ticket ticket = op.ticket;
  queued_points_ += w;
  queued_bytes_ += b;
  queue_.push_back(std::move(op));
  if (was_empty || queued_points_ >= options_.batch_max_points ||
      static_cast<int64_t>(queue_.size()) >= options_.batch_max_items) {
    work_cv_.Signal();
  }
  return ticket;
}

absl::Status SqliteTrackStore::Impl::FailureSinceLocked(Ticket after, Ticket through) const {
  for (auto it = failures_.rbegin(); it != failures_.rend(); ++it) {
    if (it->hi > after && it->lo <= through) return it->status;
  }
  return absl::OkStatus();
}

absl::Status SqliteTrackStore::Impl::WaitDurable(Ticket ticket, absl::Time deadline) {
  absl::MutexLock l(&mu_);
  if (ticket <= 0 || ticket > next_ticket_) {
    return absl::InvalidArgumentError(absl::StrCat("ticket ", ticket, " was never issued"));
  }
  while (durable_through_ < ticket) {
    if (durable_cv_.WaitWithDeadline(&mu_, deadline) && durable_through_ < ticket) {
      return absl::DeadlineExceededError(absl::StrCat(
          options_.path, ": ticket ", ticket, " not yet committed (committed through ",
          durable_through_, ")"));
    }
  }
  for (auto it = failures_.rbegin(); it != failures_.rend(); ++it) {
    if (it->lo <= ticket && ticket <= it->hi) return it->status;
  }
  return absl::OkStatus();
}

absl::Status SqliteTrackStore::Impl::Flush(absl::Time deadline) {
  absl::MutexLock l(&mu_);
  const Ticket target = next_ticket_;
  flush_through_ = std::max(flush_through_, target);
  work_cv_.Signal();
  while (durable_through_ < target) {
    if (durable_cv_.WaitWithDeadline(&mu_, deadline) && durable_through_ < target) {
      return absl::DeadlineExceededError(
          absl::StrCat(options_.path, ": flush not finished by its deadline (",
                       target - durable_through_, " writes not yet committed)"));
    }
  }
  absl::Status s = FailureSinceLocked(flush_reported_through_, target);
  flush_reported_through_ = std::max(flush_reported_through_, target);
  return s;
}

absl::Status SqliteTrackStore::Impl::Close(absl::Time deadline) {
  {
    absl::MutexLock l(&mu_);
    if (closed_) return close_status_;
    closed_ = true;
    if (writer_thread_.joinable()) {
      accepting_ = false;
      stop_ = true;
      flush_through_ = next_ticket_;
      close_deadline_ = deadline;
      work_cv_.Signal();
      room_cv_.SignalAll();
      durable_cv_.SignalAll();
    }
  }
  if (writer_thread_.joinable()) writer_thread_.join();
  {
    std::unique_lock<std::mutex> l(pool_mu_);
    readers_closed_ = true;
    pool_cv_.wait(l, [&] { return free_readers_.size() == readers_.size(); });
    free_readers_.clear();
    readers_.clear();
  }
  {
    auto lock = LockWriterDb();
    if (writer_ != nullptr && !memory_) {
      // Leaves no WAL behind when nothing else has the file open.
      (void)writer_->Execute("PRAGMA wal_checkpoint(TRUNCATE)");
    }
    writer_.reset();
  }
  absl::MutexLock l(&mu_);
  health_.writer_status = absl::UnavailableError(absl::StrCat(options_.path, ": closed"));
  if (!close_status_.ok()) return close_status_;
  close_status_ = FailureSinceLocked(flush_reported_through_, next_ticket_);
  return close_status_;
}

void SqliteTrackStore::Impl::RecordErrorLocked(const absl::Status& s) {
  health_.last_error = s;
  health_.last_error_time = absl::Now();
  // At most one line per kErrorLogInterval: a full disk fails every write,
  // and the log is often on the same disk.
  if (health_.last_error_time - last_error_logged_ < kErrorLogInterval) {
    ++errors_not_logged_;
    return;
  }
  last_error_logged_ = health_.last_error_time;
  MOANA_LOG(ERROR) << "track store: " << s.ToString()
                   << (errors_not_logged_ > 0
                           ? absl::StrCat(" (", errors_not_logged_, " more errors not logged)")
                           : std::string());
  errors_not_logged_ = 0;
}

absl::StatusOr<int64_t> SqliteTrackStore::Impl::DurableFrameIndex(
    absl::string_view stream_id) const {
  absl::MutexLock l(&mu_);
  if (!known_streams_.contains(stream_id)) {
    return absl::NotFoundError(absl::StrCat("stream_id ", QuoteInput(stream_id), " is not known"));
  }
  auto it = durable_frame_.find(stream_id);
  return it == durable_frame_.end() ? -1 : it->second;
}

StoreHealth SqliteTrackStore::Impl::health() const {
  absl::MutexLock l(&mu_);
  StoreHealth h = health_;
  h.queued_items = static_cast<int64_t>(queue_.size());
  h.queued_points = queued_points_;
  h.queued_bytes = queued_bytes_;
  h.durable_through = durable_through_;
  return h;
}

absl::StatusOr<int64_t> SqliteTrackStore::Impl::RunRetention(absl::Time deadline) {
  absl::MutexLock l(&mu_);
  if (options_.retention <= absl::ZeroDuration()) {
    return absl::FailedPreconditionError("retention is 0 (keep forever): nothing to delete");
  }
  if (stop_) return absl::UnavailableError(absl::StrCat(options_.path, ": closed"));
  const int64_t want = retention_passes_started_ + 1;
  retention_requested_ = true;
  work_cv_.Signal();
  while (retention_passes_done_ < want) {
    if (durable_cv_.WaitWithDeadline(&mu_, deadline) && retention_passes_done_ < want) {
      return absl::DeadlineExceededError(
          absl::StrCat(options_.path, ": retention pass not finished by its deadline"));
    }
    if (stop_ && retention_passes_done_ < want) {
      return absl::UnavailableError(absl::StrCat(options_.path, ": closed"));
    }
  }
  return retention_last_deleted_;
}

// ---------------------------------------------------------------------------
// Writer thread.

bool SqliteTrackStore::Impl::RetentionDueLocked() const {
  if (stop_ || options_.retention <= absl::ZeroDuration()) return false;
  return retention_active_ || retention_requested_ || absl::Now() >= next_retention_;
}

void SqliteTrackStore::Impl::WriterLoop() {
  for (;;) {
    std::vector<Op> batch;
    {
      absl::MutexLock l(&mu_);
      while (queue_.empty() && !stop_ && !RetentionDueLocked()) {
        work_cv_.WaitWithDeadline(&mu_, next_retention_);
      }
      if (queue_.empty() && stop_) break;
      if (stop_ && absl::Now() > close_deadline_) {
        // Close's deadline passed: report what is left instead of writing it.
        const Ticket lo = queue_.front().ticket, hi = queue_.back().ticket;
        health_.failed_items += static_cast<int64_t>(queue_.size());
        health_.failed_points += queued_points_;
        absl::Status s = absl::DeadlineExceededError(absl::StrCat(
            options_.path, ": the store was closed before ", queue_.size(),
            " queued writes could be committed"));
        RecordErrorLocked(s);
        failures_.push_back({lo, hi, s});
        close_status_ = s;
        queue_.clear();
        queued_points_ = 0;
        queued_bytes_ = 0;
        durable_through_ = hi;
        durable_cv_.SignalAll();
        break;
      }
      if (!queue_.empty()) {
        const absl::Time batch_deadline = absl::Now() + options_.batch_max_delay;
        while (!stop_ && flush_through_ < queue_.front().ticket &&
               queued_points_ < options_.batch_max_points &&
               static_cast<int64_t>(queue_.size()) < options_.batch_max_items &&
               absl::Now() < batch_deadline) {
          work_cv_.WaitWithDeadline(&mu_, batch_deadline);
        }
        int64_t points = 0;
        while (!queue_.empty() && static_cast<int>(batch.size()) < options_.batch_max_items &&
               (batch.empty() ||
                points + static_cast<int64_t>(queue_.front().points.size()) <=
                    options_.batch_max_points)) {
          points += static_cast<int64_t>(queue_.front().points.size());
          queued_bytes_ -= queue_.front().queued_bytes;
          batch.push_back(std::move(queue_.front()));
          queue_.pop_front();
        }
        queued_points_ -= points;
        room_cv_.SignalAll();
      }
    }
    if (!batch.empty()) CommitBatch(batch);
    bool retention = false;
    {
      absl::MutexLock l(&mu_);
      retention = RetentionDueLocked();
    }
    if (retention) RetentionStep();
  }
}

void SqliteTrackStore::Impl::CommitBatch(std::vector<Op>& batch) {
  std::vector<std::pair<Ticket, absl::Status>> op_errors;
  absl::flat_hash_map<std::string, int64_t> frames;
  int64_t points = 0;
  absl::Status status = CheckFileInPlace();
  for (int attempt = 1; file_moved_.ok() && attempt <= options_.max_batch_attempts; ++attempt) {
    op_errors.clear();
    frames.clear();
    points = 0;
    status = ApplyBatch(batch, &op_errors, &frames, &points);
    if (status.ok()) break;
    MOANA_LOG(WARNING) << "track store batch of " << batch.size() << " writes failed (attempt "
                       << attempt << " of " << options_.max_batch_attempts
                       << "): " << status.ToString();
    if (attempt < options_.max_batch_attempts) {
      absl::SleepFor(options_.retry_backoff);
    }
  }
  absl::MutexLock l(&mu_);
  const Ticket lo = batch.front().ticket, hi = batch.back().ticket;
  if (status.ok()) {
    ++health_.committed_batches;
    health_.committed_points += points;
    for (const auto& [id, frame] : frames) {
      auto [it, inserted] = durable_frame_.emplace(id, frame);
      if (!inserted) it->second = std::max(it->second, frame);
    }
    for (auto& [ticket, s] : op_errors) {
      ++health_.failed_items;
      RecordErrorLocked(s);
      failures_.push_back({ticket, ticket, s});
    }
    for (const Op& op : batch) {
      if (op.kind == Op::Kind::kCloseStream) lost_from_frame_.erase(op.stream_id);
    }
  } else {
    int64_t batch_points = 0;
    for (const Op& op : batch) {
      batch_points += static_cast<int64_t>(op.points.size());
      NoteLostPoints(op);
    }
    health_.failed_items += static_cast<int64_t>(batch.size());
    health_.failed_points += batch_points;
    RecordErrorLocked(status);
    failures_.push_back({lo, hi, status});
  }
  while (failures_.size() > kMaxFailuresKept) failures_.pop_front();
  durable_through_ = hi;
  durable_cv_.SignalAll();
}

void SqliteTrackStore::Impl::NoteLostPoints(const Op& op) {
  if (op.kind != Op::Kind::kPoints || op.points.empty()) return;
  int64_t first = op.points.front().frame_index;
  for (const PointRecord& p : op.points) first = std::min(first, p.frame_index);
  auto [it, inserted] = lost_from_frame_.emplace(op.stream_id, first);
  if (!inserted) it->second = std::min(it->second, first);
}

absl::Status SqliteTrackStore::Impl::CheckFileInPlace() {
  if (memory_ || !file_moved_.ok()) return file_moved_;
  absl::StatusOr<bool> moved;
  {
    auto lock = LockWriterDb();
    moved = writer_->FileHasMoved();
  }
  // When the check itself fails, the batch tries and reports its own error.
  if (!moved.ok() || !*moved) return absl::OkStatus();
  std::error_code ec;
  const bool taken = std::filesystem::exists(options_.path, ec) || ec;
  const std::string saved_to =
      taken ? absl::StrCat(options_.path, ".recovered-", absl::ToUnixSeconds(absl::Now()))
            : options_.path;
  const absl::Status saved = SaveOpenCopy(saved_to, /*at_old_path=*/!taken);
  file_moved_ = absl::DataLossError(absl::StrCat(
      options_.path, ": the database file was deleted or replaced while the store had it open; ",
      saved.ok() ? absl::StrCat("what was committed is saved in ", saved_to,
                                taken ? " (the file now at the path was left alone)"
                                      : " (the restarted server opens it)")
                 : absl::StrCat("what was committed could not be saved (", saved.message(), ")"),
      "; writes from now on are not stored: restart the server"));
  absl::MutexLock l(&mu_);
  health_.writer_status = file_moved_;
  RecordErrorLocked(file_moved_);
  return file_moved_;
}

absl::Status SqliteTrackStore::Impl::SaveOpenCopy(const std::string& path, bool at_old_path) {
  auto lock = LockWriterDb();
  // Written aside and renamed into place, so that no half-written file is
  // ever at `path`.
  const std::string aside = absl::StrCat(path, ".saving");
  std::error_code ec;
  std::filesystem::remove(aside, ec);
  (void)writer_->Execute("PRAGMA wal_checkpoint(TRUNCATE)");
  MOANA_ASSIGN_OR_RETURN(Statement * s, writer_->Cached("VACUUM INTO ?1"));
  s->BindText(1, aside);
  MOANA_RETURN_IF_ERROR(s->Run());
  if (at_old_path) {
    // The WAL and shared-memory files at the path are the old database's
    // (this connection keeps its own open): SQLite would replay that WAL
    // into the copy.
    std::filesystem::remove(absl::StrCat(path, "-wal"), ec);
    std::filesystem::remove(absl::StrCat(path, "-shm"), ec);
  }
  std::filesystem::rename(aside, path, ec);
  if (ec) {
    return absl::InternalError(absl::StrCat("renaming ", aside, " to ", path, ": ", ec.message()));
  }
  return absl::OkStatus();
}

absl::Status SqliteTrackStore::Impl::ApplyBatch(
    std::vector<Op>& batch, std::vector<std::pair<Ticket, absl::Status>>* op_errors,
    absl::flat_hash_map<std::string, int64_t>* frames, int64_t* points) {
  auto lock = LockWriterDb();
  Connection& db = *writer_;
  MOANA_RETURN_IF_ERROR(db.Execute("BEGIN IMMEDIATE"));
  TrackAggMap agg;
  absl::Status status;
  for (Op& op : batch) {
    // A state change creates the summary when there is none: write the
    // summaries of the points before it first.
    if (op.kind == Op::Kind::kTrackState) status = WriteTrackSummaries(&agg);
    if (status.ok()) status = ApplyOp(op, op_errors, frames, points, &agg);
    if (!status.ok()) break;
  }
  if (status.ok()) status = WriteTrackSummaries(&agg);
  if (status.ok()) status = db.Execute("COMMIT");
  if (!status.ok()) {
    (void)db.Execute("ROLLBACK");
    // What the cache took from the rolled-back transaction is gone again.
    extents_cache_.clear();
    // Keys handed out inside the rolled-back transaction are gone again.
    absl::Status reload = LoadStreamKeys();
    if (!reload.ok()) MOANA_LOG(ERROR) << reload.ToString();
  }
  return status;
}

namespace {

// Binds ?1..?12 of the points statements: stream key, then the point.
void BindPoint(Statement* s, int64_t key, const PointRecord& p) {
  s->BindInt64(1, key);
  s->BindInt64(2, p.timestamp_us);
  s->BindInt64(3, p.track_id);
  s->BindInt64(4, p.frame_index);
  s->BindDouble(5, p.box.left);
  s->BindDouble(6, p.box.top);
  s->BindDouble(7, p.box.width);
  s->BindDouble(8, p.box.height);
  s->BindDouble(9, p.ground_x_m);
  s->BindDouble(10, p.ground_y_m);
  s->BindDouble(11, p.confidence);
  s->BindInt64(12, (p.interpolated ? kFlagInterpolated : 0) | (p.metric ? kFlagMetric : 0));
}

}  // namespace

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

absl::Status SqliteTrackStore::Impl::ApplyOp(
    Op& op, std::vector<std::pair<Ticket, absl::Status>>* op_errors,
    absl::flat_hash_map<std::string, int64_t>* frames, int64_t* points,
    TrackAggMap* agg) {
  Connection& db = *writer_;
  int64_t key = 0;
  if (op.kind != Op::Kind::kOpenStream) {
    auto it = stream_keys_.find(op.stream_id);
    if (it == stream_keys_.end()) {
      // Its OpenStream failed to commit: this write cannot be stored, the
      // rest of the batch can.
      op_errors->emplace_back(
          op.ticket, absl::FailedPreconditionError(absl::StrCat(
                         options_.path, ": stream ", QuoteInput(op.stream_id),
                         " was never stored (its OpenStream failed); write dropped")));
      NoteLostPoints(op);
      return absl::OkStatus();
    }
    key = it->second;
  }
  switch (op.kind) {
    case Op::Kind::kOpenStream: {
      const StreamInfo& i = op.info;
      MOANA_ASSIGN_OR_RETURN(
          Statement * s,
          db.Cached("INSERT INTO streams(stream_id, site, camera_id, calibration, options, "
                    "frame_rate_hz, image_width, image_height, opened_at_us, closed_at_us, "
                    "self_calibration) VALUES(?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, NULL, ?10) "
                    "ON CONFLICT(stream_id) DO UPDATE SET site = excluded.site, "
                    "camera_id = excluded.camera_id, calibration = excluded.calibration, "
                    "options = excluded.options, frame_rate_hz = excluded.frame_rate_hz, "
                    "image_width = excluded.image_width, image_height = excluded.image_height, "
                    "opened_at_us = excluded.opened_at_us, closed_at_us = NULL, "
                    "self_calibration = excluded.self_calibration"));
      s->BindText(1, i.stream_id);
      s->BindText(2, i.site);
      s->BindText(3, i.camera_id);
      s->BindText(4, i.calibration);
      s->BindBlob(5, i.options);
      s->BindDouble(6, i.frame_rate_hz);
      s->BindInt64(7, i.image_width);
      s->BindInt64(8, i.image_height);
      s->BindInt64(9, i.opened_at_us);
      s->BindText(10, i.self_calibration);
      MOANA_RETURN_IF_ERROR(s->Run());
      MOANA_ASSIGN_OR_RETURN(Statement * k,
                             db.Cached("SELECT stream_key FROM streams WHERE stream_id = ?1"));
      StatementResetter reset(k);
      k->BindText(1, i.stream_id);
      MOANA_ASSIGN_OR_RETURN(bool row, k->Step());
      if (!row) return absl::InternalError("stream row vanished after its insert");
      stream_keys_[i.stream_id] = k->ColumnInt64(0);
      return absl::OkStatus();
    }
    case Op::Kind::kCloseStream: {
      MOANA_ASSIGN_OR_RETURN(
          Statement * s, db.Cached("UPDATE streams SET closed_at_us = ?2 WHERE stream_key = ?1"));
      s->BindInt64(1, key);
      s->BindInt64(2, op.timestamp_us);
      return s->Run();
    }
    case Op::Kind::kPoints: {
      // A point written again (frames processed again after a crash resume)
      // replaces the stored one and does not count towards the track's
      // length: the length is the number of stored points.
      MOANA_ASSIGN_OR_RETURN(
          Statement * insert,
          db.Cached("INSERT INTO points(stream, ts_us, track_id, frame, box_left, "
                    "box_top, box_width, box_height, ground_x, ground_y, confidence, flags) "
                    "VALUES(?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12) "
                    "ON CONFLICT(stream, ts_us, track_id) DO NOTHING"));
      MOANA_ASSIGN_OR_RETURN(
          Statement * update,
          db.Cached("UPDATE points SET frame = ?4, box_left = ?5, box_top = ?6, box_width = ?7, "
                    "box_height = ?8, ground_x = ?9, ground_y = ?10, confidence = ?11, "
                    "flags = ?12 WHERE stream = ?1 AND ts_us = ?2 AND track_id = ?3"));
      int64_t max_frame = kMinI64;
      for (const PointRecord& p : op.points) {
        BindPoint(insert, key, p);
        MOANA_RETURN_IF_ERROR(insert->Run());
        const bool is_new = db.Changes() > 0;
        if (!is_new) {
          BindPoint(update, key, p);
          MOANA_RETURN_IF_ERROR(update->Run());
        }
        auto [it, inserted] = agg->try_emplace({key, p.track_id});
        TrackInfo& t = it->second.info;
        it->second.points.push_back(ExtentPointOf(p));
        if (inserted) {
          t.first_seen_us = t.last_seen_us = p.timestamp_us;
        } else {
          t.first_seen_us = std::min(t.first_seen_us, p.timestamp_us);
          t.last_seen_us = std::max(t.last_seen_us, p.timestamp_us);
        }
        if (is_new) ++t.length;
        max_frame = std::max(max_frame, p.frame_index);
      }
      *points += static_cast<int64_t>(op.points.size());
      if (!op.points.empty()) {
        auto [it, inserted] = frames->emplace(op.stream_id, max_frame);
        if (!inserted) it->second = std::max(it->second, max_frame);
      }
      return absl::OkStatus();
    }
    case Op::Kind::kTrackState: {
      MOANA_ASSIGN_OR_RETURN(
          Statement * s,
          db.Cached("INSERT INTO tracks(stream, track_id, first_seen_us, last_seen_us, state, "
                    "length) VALUES(?1, ?2, ?3, ?3, ?4, 0) ON CONFLICT(stream, track_id) "
                    "DO UPDATE SET state = excluded.state"));
      s->BindInt64(1, key);
      s->BindInt64(2, op.track_id);
      s->BindInt64(3, op.timestamp_us);
      s->BindInt64(4, static_cast<int64_t>(op.state));
      return s->Run();
    }
    case Op::Kind::kGallery: {
      MOANA_ASSIGN_OR_RETURN(
          Statement * s,
          db.Cached("INSERT OR REPLACE INTO galleries(stream, track_id, updated_at_us, "
                    "format_version, model) VALUES(?1, ?2, ?3, ?4, ?5)"));
      s->BindInt64(1, key);
      s->BindInt64(2, op.gallery.track_id);
      s->BindInt64(3, op.gallery.updated_at_us);
      s->BindInt64(4, op.gallery.format_version);
      s->BindBlob(5, op.gallery.model);
      MOANA_RETURN_IF_ERROR(s->Run());
      // Keep the newest max_gallery_entries_per_track entries of the track
      // (the primary key (stream, track_id, updated_at_us) serves both).
      MOANA_ASSIGN_OR_RETURN(
          Statement * trim,
          db.Cached("DELETE FROM galleries WHERE stream = ?1 AND track_id = ?2 AND "
                    "updated_at_us < (SELECT updated_at_us FROM galleries WHERE stream = ?1 AND "
                    "track_id = ?2 ORDER BY updated_at_us DESC LIMIT 1 OFFSET ?3)"));
      trim->BindInt64(1, key);
      trim->BindInt64(2, op.gallery.track_id);
      trim->BindInt64(3, options_.max_gallery_entries_per_track - 1);
      return trim->Run();
    }
    case Op::Kind::kSnapshot: {
      if (auto lost = lost_from_frame_.find(op.stream_id);
          lost != lost_from_frame_.end() && op.snapshot.last_frame_index >= lost->second) {
        op_errors->emplace_back(
            op.ticket,
            absl::FailedPreconditionError(absl::StrCat(
                options_.path, ": snapshot of stream ", QuoteInput(op.stream_id), " at frame ",
                op.snapshot.last_frame_index, " not stored: points of frame ", lost->second,
                " could not be stored, and a resume from this snapshot would skip them")));
        return absl::OkStatus();
      }
      MOANA_ASSIGN_OR_RETURN(
          Statement * s,
          db.Cached("INSERT INTO snapshots(stream, last_frame_index, created_at_us, blob) "
                    "VALUES(?1, ?2, ?3, ?4) ON CONFLICT(stream) DO UPDATE SET "
                    "last_frame_index = excluded.last_frame_index, "
                    "created_at_us = excluded.created_at_us, blob = excluded.blob "
                    "WHERE excluded.last_frame_index >= snapshots.last_frame_index"));
      s->BindInt64(1, key);
      s->BindInt64(2, op.snapshot.last_frame_index);
      s->BindInt64(3, op.snapshot.created_at_us);
      s->BindBlob(4, op.snapshot.blob);
      return s->Run();
    }
    case Op::Kind::kSelfCalibration: {
      MOANA_ASSIGN_OR_RETURN(
          Statement * s,
          db.Cached("UPDATE streams SET self_calibration = ?2 WHERE stream_key = ?1"));
      s->BindInt64(1, key);
      s->BindText(2, op.text);
      return s->Run();
    }
  }
  return absl::InternalError("unknown write kind");
}

absl::StatusOr<int64_t> SqliteTrackStore::Impl::ResummarizeCutTracks(int64_t stream_key,
                                                                     int64_t cutoff_us,
                                                                     int64_t* after_track) {
  auto lock = LockWriterDb();
  Connection& db = *writer_;
  MOANA_RETURN_IF_ERROR(db.Execute("BEGIN IMMEDIATE"));
  absl::Status status;
  std::vector<int64_t> cut;
  {
    absl::StatusOr<Statement*> s =
        db.Cached("SELECT track_id FROM track_extents WHERE stream = ?1 AND plane = 0 AND "
                  "first_us < ?2 AND last_us >= ?2 AND track_id > ?4 ORDER BY track_id LIMIT ?3");
    status = s.status();
    if (status.ok()) {
      StatementResetter reset(*s);
      (*s)->BindInt64(1, stream_key);
      (*s)->BindInt64(2, cutoff_us);
      (*s)->BindInt64(3, options_.retention_batch_rows);
      (*s)->BindInt64(4, *after_track);
      for (;;) {
        absl::StatusOr<bool> row = (*s)->Step();
        if (!row.ok()) status = row.status();
        if (!row.ok() || !*row) break;
        cut.push_back((*s)->ColumnInt64(0));
      }
    }
  }
  for (size_t i = 0; status.ok() && i < cut.size(); ++i) {
    status = RecomputeExtents(db, stream_key, cut[i]);
  }
  if (status.ok()) status = db.Execute("COMMIT");
  if (!status.ok()) {
    (void)db.Execute("ROLLBACK");
    return status;
  }
  if (!cut.empty()) *after_track = cut.back();
  extents_cache_.clear();
  return static_cast<int64_t>(cut.size());
}

absl::StatusOr<int64_t> SqliteTrackStore::Impl::DeleteOldRows(int table, int64_t stream_key,
                                                              int64_t cutoff_us) {
  static constexpr const char* kSql[] = {
      "DELETE FROM points WHERE stream = ?1 AND (ts_us, track_id) IN (SELECT ts_us, track_id "
      "FROM points WHERE stream = ?1 AND ts_us < ?2 ORDER BY ts_us LIMIT ?3)",
      "DELETE FROM galleries WHERE rowid IN (SELECT rowid FROM galleries WHERE stream = ?1 AND "
      "updated_at_us < ?2 LIMIT ?3)",
      "DELETE FROM tracks WHERE rowid IN (SELECT rowid FROM tracks WHERE stream = ?1 AND "
      "last_seen_us < ?2 LIMIT ?3)",
      // A track's summary rows go when its last point is older than the cutoff.
      "DELETE FROM track_extents WHERE stream = ?1 AND track_id IN (SELECT track_id FROM "
      "track_extents WHERE stream = ?1 AND plane = 0 AND last_us < ?2 LIMIT ?3)",
  };
  auto lock = LockWriterDb();
  Connection& db = *writer_;
  MOANA_RETURN_IF_ERROR(db.Execute("BEGIN IMMEDIATE"));
  absl::StatusOr<Statement*> s = db.Cached(kSql[table]);
  absl::Status status = s.status();
  int64_t deleted = 0;
  if (status.ok()) {
    (*s)->BindInt64(1, stream_key);
    (*s)->BindInt64(2, cutoff_us);
    (*s)->BindInt64(3, options_.retention_batch_rows);
    status = (*s)->Run();
    deleted = db.Changes();
  }
  if (status.ok()) status = db.Execute("COMMIT");
  if (!status.ok()) {
    (void)db.Execute("ROLLBACK");
    return status;
  }
  if (table == 3 && deleted > 0) extents_cache_.clear();
  return deleted;
}

void SqliteTrackStore::Impl::RetentionStep() {
  bool start = false;
  {
    absl::MutexLock l(&mu_);
    if (!retention_active_) {
      retention_active_ = true;
      retention_requested_ = false;
      ++retention_passes_started_;
      start = true;
    }
  }
  if (start) {
    retention_cutoff_us_ = absl::ToUnixMicros(Clock() - options_.retention);
    retention_work_.clear();
    std::vector<int64_t> keys;
    for (const auto& [id, key] : stream_keys_) keys.push_back(key);
    std::sort(keys.begin(), keys.end());
    for (int table = 0; table <= kResummarize; ++table) {
      for (int64_t key : keys) retention_work_.push_back({table, key});
    }
    retention_next_ = 0;
    retention_pass_deleted_ = 0;
  }
  absl::Status status;
  if (retention_next_ < retention_work_.size()) {
    RetentionWork& w = retention_work_[retention_next_];
    absl::StatusOr<int64_t> deleted =
        w.table == kResummarize
            ? ResummarizeCutTracks(w.stream_key, retention_cutoff_us_, &w.after_track)
            : DeleteOldRows(w.table, w.stream_key, retention_cutoff_us_);
    if (deleted.ok() && w.table == kResummarize) {
      // Summaries made again, not rows deleted; the cursor (track id) goes
      // through the stream's tracks once.
      if (*deleted < options_.retention_batch_rows) ++retention_next_;
    } else if (deleted.ok()) {
      retention_pass_deleted_ += *deleted;
      if (*deleted < options_.retention_batch_rows) ++retention_next_;
    } else {
      status = deleted.status();
    }
  }
  if (!status.ok() || retention_next_ >= retention_work_.size()) {
    absl::MutexLock l(&mu_);
    if (!status.ok()) {
      RecordErrorLocked(absl::Status(status.code(),
                                     absl::StrCat("retention pass: ", status.message())));
    }
    retention_active_ = false;
    ++retention_passes_done_;
    retention_last_deleted_ = retention_pass_deleted_;
    health_.retention_deleted_rows += retention_pass_deleted_;
    next_retention_ = absl::Now() + options_.retention_interval;
    durable_cv_.SignalAll();
  }
}

// ---------------------------------------------------------------------------
// Queries.

absl::StatusOr<SqliteTrackStore::Impl::Lease> SqliteTrackStore::Impl::Borrow() {
  if (memory_) {
    std::unique_lock<std::mutex> lock(memory_db_mu_);
    if (writer_ == nullptr) {
      return absl::UnavailableError(absl::StrCat(options_.path, ": the track store is closed"));
    }
    writer_->StartTimeLimit();
    return Lease(this, writer_.get(), std::move(lock));
  }
  std::unique_lock<std::mutex> l(pool_mu_);
  pool_cv_.wait(l, [&] { return readers_closed_ || !free_readers_.empty(); });
  if (readers_closed_) {
    return absl::UnavailableError(absl::StrCat(options_.path, ": the track store is closed"));
  }
  Connection* c = free_readers_.back();
  free_readers_.pop_back();
  c->StartTimeLimit();
  return Lease(this, c, std::unique_lock<std::mutex>());
}

void SqliteTrackStore::Impl::ReturnReader(Connection* conn) {
  std::lock_guard<std::mutex> l(pool_mu_);
  free_readers_.push_back(conn);
  pool_cv_.notify_all();
}

absl::StatusOr<int64_t> SqliteTrackStore::Impl::LookupKey(Connection* conn,
                                                          absl::string_view stream_id) {
  MOANA_ASSIGN_OR_RETURN(Statement * s,
                         conn->Cached("SELECT stream_key FROM streams WHERE stream_id = ?1"));
  StatementResetter reset(s);
  s->BindText(1, stream_id);
  MOANA_ASSIGN_OR_RETURN(bool row, s->Step());
  if (!row) {
    return absl::NotFoundError(absl::StrCat("stream_id ", QuoteInput(stream_id),
                                            " has no stored data (unknown or not committed)"));
  }
  return s->ColumnInt64(0);
}

absl::StatusOr<PointPage> SqliteTrackStore::Impl::QueryPoints(const PointQuery& q) {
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
  double min_x = -HUGE_VAL, min_y = -HUGE_VAL, max_x = HUGE_VAL, max_y = HUGE_VAL;
  bool region = false;
  if (q.rect) {
    const GroundRect& r = *q.rect;
    if (!Finite(r.min_x_m) || !Finite(r.min_y_m) || !Finite(r.max_x_m) || !Finite(r.max_y_m) ||
        r.min_x_m > r.max_x_m || r.min_y_m > r.max_y_m) {
      return absl::InvalidArgumentError(absl::StrCat(
          "rect (", r.min_x_m, ", ", r.min_y_m, ")-(", r.max_x_m, ", ", r.max_y_m,
          ") is not finite with min <= max"));
    }
    min_x = r.min_x_m;
    min_y = r.min_y_m;
    max_x = r.max_x_m;
    max_y = r.max_y_m;
    region = true;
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
    min_x = std::max(min_x, px0);
    min_y = std::max(min_y, py0);
    max_x = std::min(max_x, px1);
    max_y = std::min(max_y, py1);
    region = true;
  }
  if (q.track_id && *q.track_id <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("track_id is ", *q.track_id, " (must be > 0)"));
  }
  const uint64_t fingerprint = QueryFingerprint(q);
  std::optional<Cursor> cursor;
  if (!q.page_token.empty()) {
    MOANA_ASSIGN_OR_RETURN(cursor, DecodeToken(q.page_token, fingerprint));
  }

  MOANA_ASSIGN_OR_RETURN(Lease conn, Borrow());
  // The streams, ordered by key.
  std::vector<std::pair<int64_t, std::string>> streams;
  if (!q.stream_ids.empty()) {
    for (const std::string& id : q.stream_ids) {
      MOANA_ASSIGN_OR_RETURN(int64_t key, LookupKey(conn.get(), id));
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

  PointPage page;
  if (streams.empty() || min_x > max_x || min_y > max_y) return page;

  std::string sql = absl::StrCat("SELECT ", kPointColumns,
                                 " FROM points WHERE stream = ?1 AND ts_us >= ?2 AND "
                                 "(ts_us > ?2 OR track_id > ?3) AND ts_us < ?4");
  if (region) {
    absl::StrAppend(&sql,
                    " AND ground_x >= ?5 AND ground_x <= ?6 AND ground_y >= ?7 AND "
                    "ground_y <= ?8");
  }
  if (q.track_id) absl::StrAppend(&sql, " AND track_id = ?9");
  absl::StrAppend(&sql, " ORDER BY ts_us, track_id");

  struct Source {
    Statement* stmt = nullptr;
    int64_t key = 0;
    const std::string* id = nullptr;
    bool has_row = false;
    PointRecord row;
  };
  std::vector<Source> sources(streams.size());
  std::vector<std::unique_ptr<StatementResetter>> resetters;
  // Advances a source to its next row that passes the polygon.
  auto advance = [&](Source& src) -> absl::Status {
    for (;;) {
      MOANA_ASSIGN_OR_RETURN(bool row, src.stmt->Step());
      src.has_row = row;
      if (!row) return absl::OkStatus();
      ReadPoint(*src.stmt, &src.row);
      if (q.polygon.empty() || InsidePolygon(q.polygon, src.row.ground_x_m, src.row.ground_y_m)) {
        return absl::OkStatus();
      }
    }
  };
  for (size_t i = 0; i < streams.size(); ++i) {
    Source& src = sources[i];
    src.key = streams[i].first;
    src.id = &streams[i].second;
    MOANA_ASSIGN_OR_RETURN(src.stmt, conn->Cached(sql, static_cast<int>(i)));
    resetters.push_back(std::make_unique<StatementResetter>(src.stmt));
    int64_t lo_ts = q.start_us, lo_track = kMinI64;
    if (cursor) {
      if (src.key < cursor->stream_key) {
        if (cursor->ts_us == kMaxI64) continue;  // nothing after
        lo_ts = cursor->ts_us + 1;
      } else if (src.key == cursor->stream_key) {
        lo_ts = cursor->ts_us;
        lo_track = cursor->track_id;
      } else {
        lo_ts = cursor->ts_us;
      }
      lo_ts = std::max(lo_ts, q.start_us);
    }
    src.stmt->BindInt64(1, src.key);
    src.stmt->BindInt64(2, lo_ts);
    src.stmt->BindInt64(3, lo_track);
    src.stmt->BindInt64(4, q.end_us);
    if (region) {
      src.stmt->BindDouble(5, min_x);
      src.stmt->BindDouble(6, max_x);
      src.stmt->BindDouble(7, min_y);
      src.stmt->BindDouble(8, max_y);
    }
    if (q.track_id) src.stmt->BindInt64(9, *q.track_id);
    MOANA_RETURN_IF_ERROR(advance(src));
  }
  page.points.reserve(q.page_size);
  for (;;) {
    // Sources are in key order, so the first minimum by (ts, track) wins ties
    // of the timestamp in stream order.
    Source* best = nullptr;
    for (Source& src : sources) {
      if (!src.has_row) continue;
      if (best == nullptr || src.row.timestamp_us < best->row.timestamp_us) {
        best = &src;
      }
    }
    if (best == nullptr) break;
    if (static_cast<int32_t>(page.points.size()) == q.page_size) {
      const StoredPoint& last = page.points.back();
      Cursor c{last.point.timestamp_us, 0, last.point.track_id};
      for (const auto& [key, id] : streams) {
        if (id == last.stream_id) c.stream_key = key;
      }
      page.next_page_token = EncodeToken(c, fingerprint);
      break;
    }
    page.points.push_back(StoredPoint{*best->id, best->row});
    MOANA_RETURN_IF_ERROR(advance(*best));
  }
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

absl::StatusOr<TrackInfo> SqliteTrackStore::Impl::GetTrack(absl::string_view stream_id,
                                                           int64_t track_id) {
  MOANA_ASSIGN_OR_RETURN(Lease conn, Borrow());
  MOANA_ASSIGN_OR_RETURN(int64_t key, LookupKey(conn.get(), stream_id));
  MOANA_ASSIGN_OR_RETURN(
      Statement * s,
      conn->Cached("SELECT track_id, first_seen_us, last_seen_us, state, length FROM tracks "
                   "WHERE stream = ?1 AND track_id = ?2"));
  StatementResetter reset(s);
  s->BindInt64(1, key);
  s->BindInt64(2, track_id);
  MOANA_ASSIGN_OR_RETURN(bool row, s->Step());
  if (!row) {
    return absl::NotFoundError(
        absl::StrCat("stream ", QuoteInput(stream_id), " has no track_id ", track_id));
  }
  return ReadTrack(*s, stream_id);
}

absl::StatusOr<std::vector<TrackInfo>> SqliteTrackStore::Impl::TracksActiveAt(
    absl::string_view stream_id, int64_t timestamp_us) {
  MOANA_ASSIGN_OR_RETURN(Lease conn, Borrow());
  MOANA_ASSIGN_OR_RETURN(int64_t key, LookupKey(conn.get(), stream_id));
  MOANA_ASSIGN_OR_RETURN(
      Statement * s,
      conn->Cached("SELECT track_id, first_seen_us, last_seen_us, state, length FROM tracks "
                   "WHERE stream = ?1 AND first_seen_us <= ?2 AND last_seen_us >= ?2 "
                   "ORDER BY track_id"));
  StatementResetter reset(s);
  s->BindInt64(1, key);
  s->BindInt64(2, timestamp_us);
  std::vector<TrackInfo> tracks;
  for (;;) {
    MOANA_ASSIGN_OR_RETURN(bool row, s->Step());
    if (!row) break;
    tracks.push_back(ReadTrack(*s, stream_id));
  }
  return tracks;
}

absl::StatusOr<std::vector<TrackSummaryRecord>> SqliteTrackStore::Impl::TrackSummaries(
    absl::string_view stream_id) {
  MOANA_ASSIGN_OR_RETURN(Lease conn, Borrow());
  MOANA_ASSIGN_OR_RETURN(int64_t key, LookupKey(conn.get(), stream_id));
  MOANA_ASSIGN_OR_RETURN(
      Statement * s,
      conn->Cached(absl::StrCat("SELECT track_id, ", kExtentColumns,
                                " FROM track_extents WHERE stream = ?1 ORDER BY track_id, plane")));
  StatementResetter reset(s);
  s->BindInt64(1, key);
  std::vector<TrackSummaryRecord> out;
  for (;;) {
    MOANA_ASSIGN_OR_RETURN(bool row, s->Step());
    if (!row) break;
    const int64_t track = s->ColumnInt64(0);
    if (out.empty() || out.back().track_id != track) out.emplace_back().track_id = track;
    TrackExtent e;
    const int plane = ReadExtent(*s, 1, &e);
    if (plane == 0) out.back().ground = e;
    if (plane == 1) out.back().image = e;
    if (plane == 2) out.back().metric = e;
  }
  return out;
}

absl::StatusOr<std::vector<GalleryEntry>> SqliteTrackStore::Impl::GetGallery(
    absl::string_view stream_id, int64_t track_id) {
  MOANA_ASSIGN_OR_RETURN(Lease conn, Borrow());
  MOANA_ASSIGN_OR_RETURN(int64_t key, LookupKey(conn.get(), stream_id));
  MOANA_ASSIGN_OR_RETURN(
      Statement * s,
      conn->Cached("SELECT track_id, updated_at_us, format_version, model FROM galleries "
                   "WHERE stream = ?1 AND track_id = ?2 ORDER BY updated_at_us"));
  StatementResetter reset(s);
  s->BindInt64(1, key);
  s->BindInt64(2, track_id);
  std::vector<GalleryEntry> entries;
  for (;;) {
    MOANA_ASSIGN_OR_RETURN(bool row, s->Step());
    if (!row) break;
    GalleryEntry& e = entries.emplace_back();
    e.track_id = s->ColumnInt64(0);
    e.updated_at_us = s->ColumnInt64(1);
    e.format_version = static_cast<int32_t>(s->ColumnInt64(2));
    e.model = s->ColumnBlob(3);
  }
  return entries;
}

absl::StatusOr<std::vector<StreamInfo>> SqliteTrackStore::Impl::ListStreams(
    absl::string_view site) {
  MOANA_ASSIGN_OR_RETURN(Lease conn, Borrow());
  MOANA_ASSIGN_OR_RETURN(
      Statement * s,
      conn->Cached(site.empty()
                       ? absl::StrCat("SELECT ", kStreamColumns,
                                      " FROM streams ORDER BY stream_key")
                       : absl::StrCat("SELECT ", kStreamColumns,
                                      " FROM streams WHERE site = ?1 ORDER BY stream_key")));
  StatementResetter reset(s);
  if (!site.empty()) s->BindText(1, site);
  std::vector<StreamInfo> streams;
  for (;;) {
    MOANA_ASSIGN_OR_RETURN(bool row, s->Step());
    if (!row) break;
    streams.push_back(ReadStream(*s));
  }
  return streams;
}

absl::StatusOr<StreamInfo> SqliteTrackStore::Impl::GetStream(absl::string_view stream_id) {
  MOANA_ASSIGN_OR_RETURN(Lease conn, Borrow());
  MOANA_ASSIGN_OR_RETURN(
      Statement * s,
      conn->Cached(absl::StrCat("SELECT ", kStreamColumns, " FROM streams WHERE stream_id = ?1")));
  StatementResetter reset(s);
  s->BindText(1, stream_id);
  MOANA_ASSIGN_OR_RETURN(bool row, s->Step());
  if (!row) {
    return absl::NotFoundError(absl::StrCat("stream_id ", QuoteInput(stream_id), " is not stored"));
  }
  return ReadStream(*s);
}

absl::StatusOr<SnapshotRecord> SqliteTrackStore::Impl::LatestSnapshot(
    absl::string_view stream_id) {
  MOANA_ASSIGN_OR_RETURN(Lease conn, Borrow());
  MOANA_ASSIGN_OR_RETURN(int64_t key, LookupKey(conn.get(), stream_id));
  MOANA_ASSIGN_OR_RETURN(
      Statement * s,
      conn->Cached("SELECT last_frame_index, created_at_us, blob FROM snapshots WHERE stream = ?1"));
  StatementResetter reset(s);
  s->BindInt64(1, key);
  MOANA_ASSIGN_OR_RETURN(bool row, s->Step());
  if (!row) {
    return absl::NotFoundError(absl::StrCat("stream ", QuoteInput(stream_id), " has no snapshot"));
  }
  SnapshotRecord r;
  r.last_frame_index = s->ColumnInt64(0);
  r.created_at_us = s->ColumnInt64(1);
  r.blob = s->ColumnBlob(2);
  return r;
}

absl::StatusOr<int64_t> SqliteTrackStore::Impl::DatabaseBytes() {
  MOANA_ASSIGN_OR_RETURN(Lease conn, Borrow());
  MOANA_ASSIGN_OR_RETURN(int64_t pages, conn->QueryInt64("PRAGMA page_count"));
  MOANA_ASSIGN_OR_RETURN(int64_t size, conn->QueryInt64("PRAGMA page_size"));
  return pages * size;
}

// ---------------------------------------------------------------------------
// Public wrapper.

absl::StatusOr<std::unique_ptr<SqliteTrackStore>> SqliteTrackStore::Open(
    const SqliteTrackStoreOptions& options) {
  MOANA_RETURN_IF_ERROR(options.Validate());
  auto impl = std::make_unique<Impl>(options);
  MOANA_RETURN_IF_ERROR(impl->Init());
  return std::unique_ptr<SqliteTrackStore>(new SqliteTrackStore(std::move(impl)));
}

SqliteTrackStore::SqliteTrackStore(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
SqliteTrackStore::~SqliteTrackStore() = default;

absl::StatusOr<Ticket> SqliteTrackStore::OpenStream(const StreamInfo& info) {
  MOANA_RETURN_IF_ERROR(CheckStreamId(info.stream_id, "stream_id"));
  if (!Finite(info.frame_rate_hz) || info.frame_rate_hz < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("frame_rate_hz is ", info.frame_rate_hz, " (must be finite and >= 0)"));
  }
  if (info.image_width < 0 || info.image_height < 0) {
    return absl::InvalidArgumentError(absl::StrCat("image size ", info.image_width, "x",
                                                   info.image_height, " is negative"));
  }
  Op op;
  op.kind = Op::Kind::kOpenStream;
  op.stream_id = info.stream_id;
  op.info = info;
  op.info.closed_at_us.reset();
  return impl_->Enqueue(std::move(op), 0);
}

absl::StatusOr<Ticket> SqliteTrackStore::CloseStream(absl::string_view stream_id,
                                                     int64_t closed_at_us) {
  MOANA_RETURN_IF_ERROR(CheckStreamId(stream_id, "stream_id"));
  Op op;
  op.kind = Op::Kind::kCloseStream;
  op.stream_id = std::string(stream_id);
  op.timestamp_us = closed_at_us;
  return impl_->Enqueue(std::move(op), 0);
}

absl::StatusOr<Ticket> SqliteTrackStore::AppendPoints(absl::string_view stream_id,
                                                      absl::Span<const PointRecord> points) {
  MOANA_RETURN_IF_ERROR(CheckStreamId(stream_id, "stream_id"));
  for (size_t i = 0; i < points.size(); ++i) MOANA_RETURN_IF_ERROR(CheckPoint(points[i], i));
  Op op;
  op.kind = Op::Kind::kPoints;
  op.stream_id = std::string(stream_id);
  op.points.assign(points.begin(), points.end());
  const size_t n = op.points.size();
  return impl_->Enqueue(std::move(op), n);
}

absl::StatusOr<Ticket> SqliteTrackStore::UpdateTrackState(absl::string_view stream_id,
                                                          int64_t track_id, TrackState state,
                                                          int64_t timestamp_us) {
  MOANA_RETURN_IF_ERROR(CheckStreamId(stream_id, "stream_id"));
  if (track_id <= 0) {
    return absl::InvalidArgumentError(absl::StrCat("track_id is ", track_id, " (must be > 0)"));
  }
  if (state != TrackState::kActive && state != TrackState::kLost &&
      state != TrackState::kDeleted) {
    return absl::InvalidArgumentError(
        absl::StrCat("state is ", static_cast<int32_t>(state), " (not a TrackState)"));
  }
  Op op;
  op.kind = Op::Kind::kTrackState;
  op.stream_id = std::string(stream_id);
  op.track_id = track_id;
  op.state = state;
  op.timestamp_us = timestamp_us;
  return impl_->Enqueue(std::move(op), 0);
}

absl::StatusOr<Ticket> SqliteTrackStore::PutGallery(absl::string_view stream_id,
                                                    const GalleryEntry& entry) {
  MOANA_RETURN_IF_ERROR(CheckStreamId(stream_id, "stream_id"));
  if (entry.track_id <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("gallery track_id is ", entry.track_id, " (must be > 0)"));
  }
  if (entry.model.empty()) return absl::InvalidArgumentError("gallery model is empty");
  Op op;
  op.kind = Op::Kind::kGallery;
  op.stream_id = std::string(stream_id);
  op.gallery = entry;
  return impl_->Enqueue(std::move(op), 0);
}

absl::StatusOr<Ticket> SqliteTrackStore::PutSnapshot(absl::string_view stream_id,
                                                     const SnapshotRecord& snapshot) {
  MOANA_RETURN_IF_ERROR(CheckStreamId(stream_id, "stream_id"));
  Op op;
  op.kind = Op::Kind::kSnapshot;
  op.stream_id = std::string(stream_id);
  op.snapshot = snapshot;
  return impl_->Enqueue(std::move(op), 0);
}

absl::StatusOr<Ticket> SqliteTrackStore::PutSelfCalibration(absl::string_view stream_id,
                                                            absl::string_view text) {
  MOANA_RETURN_IF_ERROR(CheckStreamId(stream_id, "stream_id"));
  constexpr size_t kMaxTextBytes = 1 << 20;
  if (text.size() > kMaxTextBytes) {
    return absl::InvalidArgumentError(absl::StrCat("self_calibration text is ", text.size(),
                                                   " bytes (at most ", kMaxTextBytes, ")"));
  }
  Op op;
  op.kind = Op::Kind::kSelfCalibration;
  op.stream_id = std::string(stream_id);
  op.text = std::string(text);
  return impl_->Enqueue(std::move(op), 0);
}

absl::Status SqliteTrackStore::WaitDurable(Ticket ticket, absl::Time deadline) {
  return impl_->WaitDurable(ticket, deadline);
}
absl::Status SqliteTrackStore::Flush(absl::Time deadline) { return impl_->Flush(deadline); }
Ticket SqliteTrackStore::durable_through() const { return impl_->durable_through(); }
absl::StatusOr<int64_t> SqliteTrackStore::DurableFrameIndex(absl::string_view stream_id) const {
  return impl_->DurableFrameIndex(stream_id);
}
StoreHealth SqliteTrackStore::health() const { return impl_->health(); }
absl::StatusOr<PointPage> SqliteTrackStore::QueryPoints(const PointQuery& query) {
  return impl_->QueryPoints(query);
}
absl::StatusOr<std::vector<PointRecord>> SqliteTrackStore::GetTrackPoints(
    absl::string_view stream_id, int64_t track_id) {
  return impl_->GetTrackPoints(stream_id, track_id);
}
absl::StatusOr<TrackInfo> SqliteTrackStore::GetTrack(absl::string_view stream_id,
                                                     int64_t track_id) {
  return impl_->GetTrack(stream_id, track_id);
}
absl::StatusOr<std::vector<TrackInfo>> SqliteTrackStore::TracksActiveAt(
    absl::string_view stream_id, int64_t timestamp_us) {
  return impl_->TracksActiveAt(stream_id, timestamp_us);
}
absl::StatusOr<std::vector<TrackSummaryRecord>> SqliteTrackStore::TrackSummaries(
    absl::string_view stream_id) {
  return impl_->TrackSummaries(stream_id);
}
absl::StatusOr<std::vector<GalleryEntry>> SqliteTrackStore::GetGallery(
    absl::string_view stream_id, int64_t track_id) {
  return impl_->GetGallery(stream_id, track_id);
}
absl::StatusOr<std::vector<StreamInfo>> SqliteTrackStore::ListStreams(absl::string_view site) {
  return impl_->ListStreams(site);
}
absl::StatusOr<StreamInfo> SqliteTrackStore::GetStream(absl::string_view stream_id) {
  return impl_->GetStream(stream_id);
}
absl::StatusOr<SnapshotRecord> SqliteTrackStore::LatestSnapshot(absl::string_view stream_id) {
  return impl_->LatestSnapshot(stream_id);
}
absl::Status SqliteTrackStore::Close(absl::Time deadline) { return impl_->Close(deadline); }
absl::StatusOr<int64_t> SqliteTrackStore::RunRetention(absl::Time deadline) {
  return impl_->RunRetention(deadline);
}
absl::StatusOr<int64_t> SqliteTrackStore::DatabaseBytes() { return impl_->DatabaseBytes(); }
const SqliteTrackStoreOptions& SqliteTrackStore::options() const { return impl_->options(); }

}  // namespace moana::storage
