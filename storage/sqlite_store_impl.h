// The private parts of SqliteTrackStore, shared by its .cc files (not part
// of the storage API: only storage/sqlite_*.cc include it):
//  - the queued write (Op) and a failed range of tickets (Failure);
//  - the track summary types the writer keeps (Extents, TrackAgg) and the
//    helpers that read and write table track_extents;
//  - SqliteTrackStore::Impl, whose members are defined by concern in
//      sqlite_store_open.cc          opening, migrating, closing;
//      sqlite_store_queue.cc         the write queue, tickets, health;
//      sqlite_store_writer.cc        the writer thread and its batches;
//      sqlite_store_extents.cc       per-track summaries (track_extents);
//      sqlite_store_galleries.cc     appearance galleries;
//      sqlite_store_retention.cc     retention and saving a moved file;
//      sqlite_store_point_queries.cc point queries and page tokens;
//      sqlite_store_track_queries.cc tracks, streams, snapshots, readers.
// Like the public header, this one does not include sqlite3.h.
#ifndef MOANA_STORAGE_SQLITE_STORE_IMPL_H_
#define MOANA_STORAGE_SQLITE_STORE_IMPL_H_

#include <cmath>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <limits>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <tuple>
#include <utility>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/container/flat_hash_map.h"
#include "absl/container/flat_hash_set.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "storage/sqlite_connection.h"
#include "storage/sqlite_track_store.h"
#include "storage/track_store.h"

namespace moana::storage {
namespace internal {

inline constexpr int64_t kMinI64 = std::numeric_limits<int64_t>::min();
inline constexpr int64_t kMaxI64 = std::numeric_limits<int64_t>::max();
// Bits of points.flags.
inline constexpr int kFlagInterpolated = 1;
inline constexpr int kFlagMetric = 2;
inline constexpr size_t kMaxStreamIdBytes = 256;
inline constexpr size_t kMaxFailuresKept = 1024;

inline bool Finite(double v) { return std::isfinite(v); }

// INVALID_ARGUMENT naming `field` when `id` is empty or longer than
// kMaxStreamIdBytes; any bytes otherwise. Wider than the server's syntax
// (server::CheckStreamId, [A-Za-z0-9._:-]{1,128}) and worded otherwise, so
// the two are not one function.
absl::Status CheckStreamId(absl::string_view id, absl::string_view field);

// ---------------------------------------------------------------------------
// Track summaries (table track_extents, schema version 3).

// What a point adds to its track's extents.
struct ExtentPoint {
  int64_t t_us = 0;
  double ground_x = 0, ground_y = 0;  // the ground columns
  double foot_x = 0, foot_y = 0;      // the box's foot point
  bool metric = false;
};

inline ExtentPoint ExtentPointOf(const PointRecord& p) {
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

inline constexpr const char kExtentColumns[] =
    "plane, point_count, first_us, last_us, path_length, first_x, first_y, last_x, last_y, "
    "min_x, min_y, max_x, max_y, max_speed";

// Reads kExtentColumns starting at column `c` into *e; returns the plane.
int ReadExtent(const Statement& s, int c, TrackExtent* e);
// The track's extents again from its stored points (after a point was
// rewritten, came before the stored ones, or retention cut the track).
absl::Status RecomputeExtents(Connection& db, int64_t key, int64_t track);
// Fills track_extents from every stored point (the migration to version 3),
// in one pass in the table's order, inside the caller's transaction.
absl::Status FillTrackExtents(Connection& db);

// ---------------------------------------------------------------------------
// The region index (table point_regions, schema version 4).

// The time buckets of point_regions rows: floor(ts_us / kRegionBucketUs).
inline constexpr int64_t kRegionBucketUs = 10'000'000;

inline int64_t RegionBucket(int64_t ts_us) {
  return ts_us / kRegionBucketUs - (ts_us % kRegionBucketUs < 0 ? 1 : 0);
}

// One point_regions row's exact content: the ground box of its points and
// their time span.
struct RegionBox {
  double min_x = 0, max_x = 0, min_y = 0, max_y = 0;
  int64_t first_us = 0, last_us = 0;
  bool empty = true;
  void Add(int64_t t_us, double x, double y);
  // Grows this box to hold `o`; returns whether it changed.
  bool Merge(const RegionBox& o);
};

// The time spans [first_us, last_us] of the stream's point_regions rows
// (of `track` only, when set) whose box meets the ground box
// [min_x, max_x] x [min_y, max_y] and whose span meets [lo_us, end_us),
// clipped to it, in time order, overlapping spans merged. Every stored
// point of the stream in the box and window lies in one of them.
struct TimeSpan {
  int64_t first_us = 0, last_us = 0;
};
absl::StatusOr<std::vector<TimeSpan>> RegionSpans(Connection& db, int64_t key,
                                                  std::optional<int64_t> track, double min_x,
                                                  double max_x, double min_y, double max_y,
                                                  int64_t lo_us, int64_t end_us);

// Fills point_regions from every stored point (the migration to version 4),
// one row per (stream, track, bucket), in one pass in the table's order,
// inside the caller's transaction.
absl::Status FillPointRegions(Connection& db);

// Deletes up to `limit` point_regions rows of the stream whose last point is
// older than cutoff_us, inside the caller's transaction; returns how many.
absl::StatusOr<int64_t> DeleteOldRegionRows(Connection& db, int64_t key, int64_t cutoff_us,
                                            int64_t limit);

// (stream key, track id, bucket) of a point_regions row the writer knows.
using RegionKey = std::tuple<int64_t, int64_t, int64_t>;
struct RegionRow {
  int64_t id = 0;  // point_regions.id
  RegionBox box;
};

// ---------------------------------------------------------------------------
// The write queue.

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
int64_t QueuedBytes(const Op& op);

struct Failure {
  Ticket lo = 0;  // inclusive range of tickets
  Ticket hi = 0;
  absl::Status status;
};

}  // namespace internal

class SqliteTrackStore::Impl {
 public:
  explicit Impl(const SqliteTrackStoreOptions& options)
      : options_(options), memory_(options.path == ":memory:") {}
  ~Impl() { (void)Close(absl::Now() + absl::Seconds(10)); }

  absl::Status Init();

  absl::StatusOr<Ticket> Enqueue(internal::Op op, size_t weight);
  absl::Status WaitDurable(Ticket ticket, absl::Time deadline);
  absl::Status Flush(absl::Time deadline);
  absl::Status Close(absl::Time deadline);
  Ticket durable_through() const {
    absl::MutexLock l(&mu_);
    return durable_through_;
  }
  absl::StatusOr<int64_t> DurableFrameIndex(absl::string_view stream_id) const;
  StoreHealth health() const;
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
    Lease(Impl* impl, internal::Connection* conn, std::unique_lock<std::mutex> memory_lock)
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
    internal::Connection* operator->() const { return conn_; }
    internal::Connection* get() const { return conn_; }

   private:
    Impl* impl_;
    internal::Connection* conn_;
    std::unique_lock<std::mutex> memory_lock_;
  };

  absl::Status CheckAndMigrate();
  absl::Status ConfigureWriter();
  absl::StatusOr<Lease> Borrow();
  void ReturnReader(internal::Connection* conn);
  std::unique_lock<std::mutex> LockWriterDb() {
    return memory_ ? std::unique_lock<std::mutex>(memory_db_mu_) : std::unique_lock<std::mutex>();
  }
  // A point query's streams (its stream_ids, or those of its site) as
  // (key, id), by key, without duplicates; NOT_FOUND for an unknown id.
  absl::StatusOr<std::vector<std::pair<int64_t, std::string>>> QueryStreams(
      internal::Connection* conn, const PointQuery& q);
  // The stream's key as the query connection sees it; NOT_FOUND when absent.
  absl::StatusOr<int64_t> LookupKey(internal::Connection* conn, absl::string_view stream_id);

  // Writer thread.
  void WriterLoop();
  void CommitBatch(std::vector<internal::Op>& batch);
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
  void NoteLostPoints(const internal::Op& op);
  absl::Status ApplyBatch(std::vector<internal::Op>& batch,
                          std::vector<std::pair<Ticket, absl::Status>>* op_errors,
                          absl::flat_hash_map<std::string, int64_t>* frames, int64_t* points);
  absl::Status ApplyOp(internal::Op& op, std::vector<std::pair<Ticket, absl::Status>>* op_errors,
                       absl::flat_hash_map<std::string, int64_t>* frames, int64_t* points,
                       internal::TrackAggMap* agg);
  // ApplyOp's kinds with more than a statement; `key` is the stream's key.
  absl::Status ApplyOpenStream(const StreamInfo& info);
  absl::Status ApplyPoints(int64_t key, const internal::Op& op,
                           absl::flat_hash_map<std::string, int64_t>* frames, int64_t* points,
                           internal::TrackAggMap* agg);
  absl::Status ApplyGallery(int64_t key, const GalleryEntry& entry);
  absl::Status ApplySnapshot(int64_t key, const internal::Op& op,
                             std::vector<std::pair<Ticket, absl::Status>>* op_errors);
  // Writes the batch's track rows and extents gathered in *agg; clears it.
  absl::Status WriteTrackSummaries(internal::TrackAggMap* agg);
  // Adds the track's points (in time order) to its point_regions rows.
  absl::Status WriteRegions(int64_t key, int64_t track,
                            const std::vector<internal::ExtentPoint>& points);
  absl::Status LoadStreamKeys();
  void RetentionStep();
  absl::StatusOr<int64_t> DeleteOldRows(int table, int64_t stream_key, int64_t cutoff_us);
  // Makes again, in one transaction, the summaries of up to
  // retention_batch_rows tracks of the stream after *after_track (by id)
  // that have points on both sides of the cutoff (those before it just
  // deleted); advances *after_track; returns how many.
  absl::StatusOr<int64_t> ResummarizeCutTracks(int64_t stream_key, int64_t cutoff_us,
                                               int64_t* after_track);
  static constexpr int kResummarize = 5;
  bool RetentionDueLocked() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  void RecordErrorLocked(const absl::Status& s) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status FailureSinceLocked(Ticket after, Ticket through) const
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Time Clock() const { return options_.clock ? options_.clock() : absl::Now(); }

  const SqliteTrackStoreOptions options_;
  const bool memory_;

  std::unique_ptr<internal::Connection> writer_;  // used by the writer thread (and Init)
  std::mutex memory_db_mu_;              // :memory: only: serializes writer_ users

  std::mutex pool_mu_;
  std::condition_variable pool_cv_;
  std::vector<std::unique_ptr<internal::Connection>> readers_;  // owned, all of them
  std::vector<internal::Connection*> free_readers_;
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
  absl::flat_hash_map<std::pair<int64_t, int64_t>, internal::Extents> extents_cache_;
  static constexpr size_t kMaxCachedExtents = 100'000;
  // Writer thread only. The point_regions rows the writer wrote (or
  // extended) recently, so that points of the same bucket extend a row
  // instead of adding one; cleared like extents_cache_ (a row it no longer
  // knows gets a second row, which is as valid a cover).
  absl::flat_hash_map<internal::RegionKey, internal::RegionRow> region_cache_;
  static constexpr size_t kMaxCachedRegions = 100'000;
  // Writer thread only. Not OK once the file at options_.path is no longer
  // the database the writer has open (CheckFileInPlace): every later batch
  // fails with it.
  absl::Status file_moved_;
  struct RetentionWork {
    // 0 points, 1 galleries, 2 tracks, 3 track_extents, 4 point_regions,
    // kResummarize: the summaries of tracks whose older points were
    // deleted, made again.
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
  std::deque<internal::Op> queue_ ABSL_GUARDED_BY(mu_);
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
  std::deque<internal::Failure> failures_ ABSL_GUARDED_BY(mu_);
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

}  // namespace moana::storage

#endif  // MOANA_STORAGE_SQLITE_STORE_IMPL_H_
