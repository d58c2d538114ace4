// TrackStore on one SQLite database file (Debian's libsqlite3, no wrapper).
//
//   SqliteTrackStoreOptions options;
//   options.path = "/var/lib/moana/site-a.db";
//   options.retention = absl::Hours(24 * 30);
//   MOANA_ASSIGN_OR_RETURN(std::unique_ptr<SqliteTrackStore> store,
//                          SqliteTrackStore::Open(options));
//
// Design: one writer connection used only by the writer thread, fed by a
// bounded FIFO queue; writes are committed in `BEGIN IMMEDIATE` batches of up
// to batch_max_points points or batch_max_delay, whichever comes first.
// Queries run on a small pool of read-only connections (WAL lets them read
// while the writer writes). Retention deletes old rows on the writer thread,
// a few thousand rows per transaction, between insert batches.
//
// Durability: journal_mode=WAL, synchronous=NORMAL. A committed batch survives
// a crash of this process (and a kill -9). A power loss or OS crash can lose
// the last transactions committed before it (never corrupts the file): WAL
// with synchronous=NORMAL syncs at checkpoints, not at each commit. "Durable"
// in WaitDurable / Flush means committed in this sense.
//
// Queue full: the write calls do not block by default (enqueue_wait = 0):
// they return RESOURCE_EXHAUSTED at once, because the server calls them from
// reactions and executors that must not block. With enqueue_wait > 0 they
// wait up to that long for room, then return RESOURCE_EXHAUSTED.
//
// Failed batches: a batch whose transaction fails is rolled back and retried
// (max_batch_attempts, retry_backoff); when it still fails, its writes are
// reported failed (WaitDurable of their tickets returns the error, health()
// counts them and keeps the error, Flush returns it) and the writer goes on
// with the next batch, so that a full disk that is later freed recovers.
//
// ":memory:": a private in-memory database. There is no WAL and no read-only
// connection: queries use the writer's connection under a lock (they wait for
// a batch transaction to finish and batches wait for a query page). Everything
// else works the same; the data is gone at Close.
//
// Schema: PRAGMA application_id marks our files, PRAGMA user_version is the
// schema version (kSchemaVersion). Opening runs the migrations from the
// file's version up to ours, each in its own transaction; a file with a newer
// version, another application id, or tables but no version is refused with
// FAILED_PRECONDITION naming the path and both versions; a file that is not a
// database at all gives DATA_LOSS naming the path.
#ifndef MOANA_STORAGE_SQLITE_TRACK_STORE_H_
#define MOANA_STORAGE_SQLITE_TRACK_STORE_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "storage/track_store.h"

namespace moana::storage {

// The schema version this build writes (PRAGMA user_version).
inline constexpr int kSchemaVersion = 4;
// PRAGMA application_id of our files ("MOAN").
inline constexpr int32_t kApplicationId = 0x4D4F414E;

struct SqliteTrackStoreOptions {
  // Database file; created when missing. ":memory:" for an in-memory store
  // (see the header comment). Its folder must exist and be writable (WAL
  // keeps two files beside it: <path>-wal and <path>-shm).
  std::string path;

  // Queue bounds: write calls beyond any of them get RESOURCE_EXHAUSTED.
  // Points bound the point rows (about 100 bytes each); items bound the
  // number of calls; bytes bound the memory of everything queued (points,
  // gallery models, snapshots, texts; counted as QueuedBytes of each write),
  // which gallery models dominate in appearance mode (about 300 KB each).
  int64_t max_queue_points = 1'000'000;
  int64_t max_queue_items = 100'000;
  int64_t max_queue_bytes = int64_t{256} << 20;  // 256 MiB

  // Gallery entries kept per track (>= 1): a PutGallery keeps the newest
  // max_gallery_entries_per_track entries of its track (by updated_at_us) and
  // deletes the older ones in the same transaction, so that a track's stored
  // models take at most this many x one model's size.
  int32_t max_gallery_entries_per_track = 3;
  // How long a write call may wait for room in a full queue. 0: never wait
  // (the server's reactions must not block).
  absl::Duration enqueue_wait = absl::ZeroDuration();

  // A batch transaction is committed once it holds this many points (or
  // this many items), or batch_max_delay after the writer started
  // collecting it. Larger batches insert faster; the delay bounds how long a
  // point waits to become durable.
  int32_t batch_max_points = 10'000;
  int32_t batch_max_items = 2'000;
  absl::Duration batch_max_delay = absl::Milliseconds(50);

  // A failed batch transaction is tried this many times in all (>= 1),
  // waiting retry_backoff between tries, before its writes are reported failed.
  int32_t max_batch_attempts = 3;
  absl::Duration retry_backoff = absl::Milliseconds(100);

  // Read-only connections for queries (>= 1). A query waits for a free one.
  int32_t read_connections = 4;
  // How long a statement waits on a locked database before failing with
  // UNAVAILABLE (another process holding the write lock, a checkpoint).
  absl::Duration busy_timeout = absl::Seconds(5);
  // Per-query time limit on the query connections: one query call
  // (QueryPoints page, GetTrackPoints, ...) still running after this long is
  // interrupted (sqlite3_progress_handler) and fails with DEADLINE_EXCEEDED
  // naming the limit and query_time_limit_name; the connection goes back to
  // the pool and the next query runs normally. 0: no limit. Also applies to
  // a ":memory:" store's queries (not to its writes).
  absl::Duration query_time_limit = absl::Seconds(2);
  // What configures the limit, for the error message (the server sets its
  // flag's name).
  std::string query_time_limit_name = "SqliteTrackStoreOptions::query_time_limit";
  // The clock of the time limit; null: absl::Now. For tests.
  std::function<absl::Time()> query_clock;
  // Region queries (QueryPoints with a rect or polygon) first ask the R*Tree
  // index point_regions which time spans of each stream have points near
  // the region, and read only those. false: they read the whole window, as
  // before the index (for comparisons; the index is kept up to date either
  // way).
  bool use_region_index = true;
  // SQLite page cache per connection (KiB).
  int32_t cache_size_kib = 16 * 1024;

  // How long points, galleries and track summaries are kept, by their own
  // time stamps (timestamp_us, updated_at_us, last_seen_us) against `clock`.
  // 0: keep forever.
  absl::Duration retention = absl::ZeroDuration();
  // How often a retention pass starts (> 0).
  absl::Duration retention_interval = absl::Minutes(1);
  // Rows deleted per retention transaction (>= 1): small, so that a pass
  // never holds the write lock long enough to stall inserts.
  int32_t retention_batch_rows = 2'000;

  // Caps the database at this many pages (PRAGMA max_page_count; 0: no cap).
  // Writes beyond it fail as on a full disk (RESOURCE_EXHAUSTED). For quotas
  // and tests.
  int64_t max_page_count = 0;

  // The clock retention compares against; null: absl::Now. For tests.
  std::function<absl::Time()> clock;

  // INVALID_ARGUMENT naming the first field out of range.
  absl::Status Validate() const;
};

class SqliteTrackStore : public TrackStore {
 public:
  // Opens (creating or migrating) the database and starts the writer.
  // INVALID_ARGUMENT for bad options; PERMISSION_DENIED / NOT_FOUND for a
  // path that cannot be opened for writing; DATA_LOSS for a file that is not
  // an SQLite database; FAILED_PRECONDITION for a foreign or newer database;
  // every message names the path.
  static absl::StatusOr<std::unique_ptr<SqliteTrackStore>> Open(
      const SqliteTrackStoreOptions& options);

  ~SqliteTrackStore() override;

  // TrackStore.
  absl::StatusOr<Ticket> OpenStream(const StreamInfo& info) override;
  absl::StatusOr<Ticket> CloseStream(absl::string_view stream_id, int64_t closed_at_us) override;
  absl::StatusOr<Ticket> AppendPoints(absl::string_view stream_id,
                                      absl::Span<const PointRecord> points) override;
  absl::StatusOr<Ticket> UpdateTrackState(absl::string_view stream_id, int64_t track_id,
                                          TrackState state, int64_t timestamp_us) override;
  absl::StatusOr<Ticket> PutGallery(absl::string_view stream_id,
                                    const GalleryEntry& entry) override;
  absl::StatusOr<Ticket> PutSelfCalibration(absl::string_view stream_id,
                                            absl::string_view text) override;
  absl::StatusOr<Ticket> PutSnapshot(absl::string_view stream_id,
                                     const SnapshotRecord& snapshot) override;
  absl::Status WaitDurable(Ticket ticket, absl::Time deadline) override;
  absl::Status Flush(absl::Time deadline) override;
  Ticket durable_through() const override;
  absl::StatusOr<int64_t> DurableFrameIndex(absl::string_view stream_id) const override;
  StoreHealth health() const override;
  absl::StatusOr<PointPage> QueryPoints(const PointQuery& query) override;
  absl::StatusOr<std::vector<PointRecord>> GetTrackPoints(absl::string_view stream_id,
                                                          int64_t track_id) override;
  absl::StatusOr<TrackInfo> GetTrack(absl::string_view stream_id, int64_t track_id) override;
  absl::StatusOr<std::vector<TrackInfo>> TracksActiveAt(absl::string_view stream_id,
                                                        int64_t timestamp_us) override;
  absl::StatusOr<std::vector<TrackSummaryRecord>> TrackSummaries(
      absl::string_view stream_id) override;
  absl::StatusOr<std::vector<GalleryEntry>> GetGallery(absl::string_view stream_id,
                                                       int64_t track_id) override;
  absl::StatusOr<std::vector<StreamInfo>> ListStreams(absl::string_view site) override;
  absl::StatusOr<StreamInfo> GetStream(absl::string_view stream_id) override;
  absl::StatusOr<SnapshotRecord> LatestSnapshot(absl::string_view stream_id) override;
  absl::Status Close(absl::Time deadline) override;

  // Starts a retention pass now (unless retention is 0) and waits until it
  // has finished. Returns the rows it deleted; DEADLINE_EXCEEDED when the
  // deadline passes first; FAILED_PRECONDITION when retention is 0.
  absl::StatusOr<int64_t> RunRetention(absl::Time deadline);

  // Size of the database: page_count x page_size (the WAL file not counted).
  absl::StatusOr<int64_t> DatabaseBytes();

  const SqliteTrackStoreOptions& options() const;

  class Impl;

 private:
  explicit SqliteTrackStore(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace moana::storage

#endif  // MOANA_STORAGE_SQLITE_TRACK_STORE_H_
