// The persistence interface of the tracking service: streams, trajectory
// points, track summaries, re-identification galleries and tracker snapshots,
// written asynchronously and queried by time window, ground-plane region and
// track.
//
// Writes are queued and committed in batches by one writer; each write call
// returns a Ticket, and WaitDurable / Flush tell when it is committed:
//
//   MOANA_ASSIGN_OR_RETURN(std::unique_ptr<TrackStore> store,
//                          SqliteTrackStore::Open(options));
//   MOANA_RETURN_IF_ERROR(store->OpenStream(info).status());
//   MOANA_ASSIGN_OR_RETURN(Ticket t, store->AppendPoints("cam-1", points));
//   MOANA_RETURN_IF_ERROR(store->WaitDurable(t, absl::Now() + absl::Seconds(1)));
//
//   PointQuery q;
//   q.stream_ids = {"cam-1"};
//   q.start_us = t0;  q.end_us = t0 + 3'600'000'000;
//   do {
//     MOANA_ASSIGN_OR_RETURN(PointPage page, store->QueryPoints(q));
//     Send(page.points);
//     q.page_token = page.next_page_token;
//   } while (!q.page_token.empty());
//
// Order of effects: writes are applied in the order their calls returned
// (one FIFO for the whole store), so a ticket being durable implies every
// earlier ticket has been processed too (committed, or failed and reported).
//
// Thread-safety: every method may be called from any thread concurrently.
// No method blocks on disk I/O except the queries, WaitDurable, Flush and
// Close; the write calls only queue (see the implementation's options for
// what they do when the queue is full).
#ifndef MOANA_STORAGE_TRACK_STORE_H_
#define MOANA_STORAGE_TRACK_STORE_H_

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"
#include "absl/types/span.h"
#include "core/common/types.h"

namespace moana::storage {

// Sequence number of one queued write, > 0, increasing in call order.
using Ticket = int64_t;

// Lifecycle of a track as last reported by the tracker.
enum class TrackState : int32_t {
  kActive = 0,   // followed (confirmed or re-identified)
  kLost = 1,     // seriously occluded / unobserved, waiting for re-identification
  kDeleted = 2,  // given up (or the stream finished)
};

// One camera stream. stream_id is the caller's key (unique in the store).
struct StreamInfo {
  std::string stream_id;    // non-empty, at most 256 bytes
  std::string site;         // site the camera belongs to (may be empty)
  std::string camera_id;
  std::string calibration;  // calibration text as given by the client (may be empty)
  // The stream's online self-calibration as the tracker reports it
  // (core::SelfCalibrationText; opaque here), empty when it has none.
  // OpenStream stores it; PutSelfCalibration replaces it.
  std::string self_calibration;
  std::string options;      // serialized stream/tracker options (opaque bytes)
  double frame_rate_hz = 0;  // >= 0 (0: unknown)
  int32_t image_width = 0;   // >= 0 pixels (0: unknown)
  int32_t image_height = 0;
  int64_t opened_at_us = 0;                 // microseconds since the Unix epoch
  std::optional<int64_t> closed_at_us;      // set by CloseStream; ignored by OpenStream
};

// One trajectory point of one track (the stream is given by the call).
struct PointRecord {
  int64_t track_id = 0;      // > 0
  int64_t timestamp_us = 0;  // microseconds since the Unix epoch
  int64_t frame_index = 0;
  core::Box box;             // image pixels, finite
  double ground_x_m = 0;     // ground plane position, finite
  double ground_y_m = 0;
  double confidence = 0;     // finite
  bool interpolated = false; // filled in by the tracker (re-identified gap)
  // ground_x_m/ground_y_m are metres on the ground plane of the camera the
  // tracker used when it made the point (its own, or a self-calibrated one
  // from the adoption on); false: 2D pseudo-metres, or a point written
  // without saying (before this flag existed).
  bool metric = false;
};

// A point as a query returns it.
struct StoredPoint {
  std::string stream_id;
  PointRecord point;
};

// Summary of one track, kept up to date from its points and state changes.
struct TrackInfo {
  std::string stream_id;
  int64_t track_id = 0;
  int64_t first_seen_us = 0;  // earliest stored point (or first state change)
  int64_t last_seen_us = 0;   // latest stored point (or first state change)
  TrackState state = TrackState::kActive;
  int64_t length = 0;         // points written for the track (a rewritten point counts again)
};

// The extent of a track's points in one plane (see TrackSummaryRecord), kept
// by the store as points are written, so that listing tracks reads no points.
struct TrackExtent {
  int64_t point_count = 0;              // stored points (a rewritten point counts once)
  int64_t first_us = 0, last_us = 0;    // their first and last time stamps
  double path_length = 0;               // sum of the steps between consecutive points
  double first_x = 0, first_y = 0, last_x = 0, last_y = 0;
  double min_x = 0, min_y = 0, max_x = 0, max_y = 0;  // bounding box
  // The fastest step: step length / step time, over steps whose time > 0
  // (units per second; 0 for one point).
  double max_speed = 0;

  // Adds a point later than every point so far (t_us > last_us when
  // point_count > 0): the path grows by the step from the last point, as a
  // sum in time order.
  void Extend(int64_t t_us, double x, double y);
};

// A track's summary over its stored points, in the three planes a reader
// may view them in (which one applies depends on the stream, and may change
// with its self-calibration, so the store keeps all three).
struct TrackSummaryRecord {
  int64_t track_id = 0;
  TrackExtent ground;  // ground_x_m / ground_y_m of every point
  TrackExtent image;   // the box's foot point (Box::foot_x/foot_y) of every point
  // ground_x_m / ground_y_m of the points with `metric` set; none when no
  // point has it.
  std::optional<TrackExtent> metric;
};

// One stored appearance model of a track (re-identification gallery entry).
// A track may have several entries; one per (track, updated_at_us), a rewrite
// of the same key replaces it. A store may keep only the newest few per track
// (SqliteTrackStoreOptions::max_gallery_entries_per_track, 3 by default).
struct GalleryEntry {
  int64_t track_id = 0;       // > 0
  int64_t updated_at_us = 0;
  int32_t format_version = 0; // version of the blob's format (core::AppearanceModel::Serialize)
  std::string model;          // the serialized model, non-empty
};

// A tracker snapshot: enough to resume a stream. Only the newest (largest
// last_frame_index; a tie replaces) is kept per stream.
struct SnapshotRecord {
  int64_t last_frame_index = 0;  // the last frame whose effects the blob covers
  int64_t created_at_us = 0;
  std::string blob;              // opaque tracker state
};

// An axis-aligned ground-plane rectangle, bounds inclusive, min <= max.
struct GroundRect {
  double min_x_m = 0, min_y_m = 0, max_x_m = 0, max_y_m = 0;
};

struct GroundVertex {
  double x_m = 0, y_m = 0;
};

// Which points QueryPoints returns. Points come ordered by (timestamp_us,
// stream, track_id); streams are ordered by their creation in the store.
struct PointQuery {
  // The streams to search. Empty: every stream of `site`.
  std::vector<std::string> stream_ids;
  // Used only when stream_ids is empty; then it must be non-empty.
  std::string site;
  // Time window [start_us, end_us).
  int64_t start_us = INT64_MIN;
  int64_t end_us = INT64_MAX;
  // Optional ground-plane filters; a point must pass both when both are set.
  std::optional<GroundRect> rect;
  // A simple polygon (at least 3 vertices, either winding); empty: no filter.
  // Points on the boundary may fall either way.
  std::vector<GroundVertex> polygon;
  // Only this track (track ids are per stream).
  std::optional<int64_t> track_id;
  // Points per page, 1..100000.
  int32_t page_size = 1000;
  // Empty for the first page; else next_page_token of the previous page of
  // the same query (same filters). Tokens stay valid across restarts.
  std::string page_token;
};

struct PointPage {
  std::vector<StoredPoint> points;
  // Empty when this is the last page.
  std::string next_page_token;
};

// What the writer has done, for health checks and metrics.
struct StoreHealth {
  // OK, or the most recent write error (a failed batch, a failed retention
  // pass); its message names the database path.
  absl::Status last_error;
  absl::Time last_error_time = absl::InfinitePast();
  // Error of the writer as a whole: not OK once the store cannot accept
  // writes any more (closed, or the database failed permanently).
  absl::Status writer_status;
  int64_t queued_items = 0;      // write calls waiting in the queue
  int64_t queued_points = 0;     // points waiting in the queue
  int64_t queued_bytes = 0;      // approximate memory of the queued writes
  int64_t max_queued_bytes = 0;  // the limit on queued_bytes (max_queue_bytes)
  int64_t committed_batches = 0;
  int64_t committed_points = 0;
  int64_t failed_items = 0;      // write calls whose data could not be stored
  int64_t failed_points = 0;
  int64_t rejected_full = 0;     // write calls refused because the queue was full
  int64_t retention_deleted_rows = 0;
  Ticket durable_through = 0;    // every ticket <= this has been processed
};

/// The storage interface the server writes through and queries.
///
/// Write calls validate their arguments (INVALID_ARGUMENT naming the field),
/// check that the stream is known (NOT_FOUND; OpenStream makes it known at
/// once), queue the write and return its Ticket. When the queue is full they
/// return RESOURCE_EXHAUSTED (or wait, as the implementation's options say),
/// and UNAVAILABLE after Close. A queued write is never dropped silently:
/// when its batch cannot be committed its ticket reports the error
/// (WaitDurable), health() records it, and Flush returns it.
class TrackStore {
 public:
  virtual ~TrackStore() = default;

  /// Registers a stream, or re-opens a known one (its metadata replaced,
  /// closed_at cleared). The stream is usable by the other write calls as soon
  /// as this returns OK.
  virtual absl::StatusOr<Ticket> OpenStream(const StreamInfo& info) = 0;

  /// Records that the stream ended at `closed_at_us`.
  virtual absl::StatusOr<Ticket> CloseStream(absl::string_view stream_id,
                                             int64_t closed_at_us) = 0;

  /// Stores trajectory points of one stream (usually one frame's). A point
  /// with the (stream, timestamp_us, track_id) of a stored one replaces it.
  /// Updates the tracks' first/last seen and length. An empty span is OK and
  /// still gets a ticket.
  virtual absl::StatusOr<Ticket> AppendPoints(absl::string_view stream_id,
                                              absl::Span<const PointRecord> points) = 0;

  /// Records a track's state change at `timestamp_us` (creates the track's
  /// summary when it has none yet).
  virtual absl::StatusOr<Ticket> UpdateTrackState(absl::string_view stream_id, int64_t track_id,
                                                  TrackState state, int64_t timestamp_us) = 0;

  /// Stores one gallery entry of a track.
  virtual absl::StatusOr<Ticket> PutGallery(absl::string_view stream_id,
                                            const GalleryEntry& entry) = 0;

  /// Replaces the stream's self-calibration text (StreamInfo::self_calibration).
  virtual absl::StatusOr<Ticket> PutSelfCalibration(absl::string_view stream_id,
                                                    absl::string_view text) = 0;

  /// Stores a snapshot of the stream's tracker unless a newer one is stored.
  virtual absl::StatusOr<Ticket> PutSnapshot(absl::string_view stream_id,
                                             const SnapshotRecord& snapshot) = 0;

  /// Waits until `ticket` has been processed. OK when its data is committed;
  /// the batch's error when it could not be stored; DEADLINE_EXCEEDED when the
  /// deadline passes first; INVALID_ARGUMENT for a ticket never issued.
  /// "Committed" means what the implementation's durability note says.
  virtual absl::Status WaitDurable(Ticket ticket, absl::Time deadline) = 0;

  /// Commits everything queued before the call without waiting for the batch
  /// timer, and waits for it. OK when all of it is committed; else the most
  /// recent error of a write queued before the call and after the previous
  /// Flush returned; DEADLINE_EXCEEDED when the deadline passes first.
  virtual absl::Status Flush(absl::Time deadline) = 0;

  /// Every ticket <= the returned one has been processed.
  virtual Ticket durable_through() const = 0;

  /// The largest frame_index among the stream's committed points, or -1 when
  /// none is committed yet in this process. NOT_FOUND for an unknown stream.
  virtual absl::StatusOr<int64_t> DurableFrameIndex(absl::string_view stream_id) const = 0;

  /// The writer's state and counters.
  virtual StoreHealth health() const = 0;

  // Queries. They see committed data only. Errors: INVALID_ARGUMENT (bad
  // query or page token, naming the field), NOT_FOUND (unknown stream or
  // track, or no snapshot), other codes for database errors (message names
  // the path).

  /// One page of points matching `query`, in (timestamp, stream, track) order.
  /// Paging sees no duplicates and no gaps among rows committed before the
  /// first page was read; rows committed later may or may not appear.
  virtual absl::StatusOr<PointPage> QueryPoints(const PointQuery& query) = 0;

  /// Every stored point of one track, ordered by time (for a very long
  /// track, page with QueryPoints and track_id instead). NOT_FOUND when the
  /// track has no summary.
  virtual absl::StatusOr<std::vector<PointRecord>> GetTrackPoints(absl::string_view stream_id,
                                                                  int64_t track_id) = 0;

  /// The summary of one track.
  virtual absl::StatusOr<TrackInfo> GetTrack(absl::string_view stream_id, int64_t track_id) = 0;

  /// Tracks of the stream whose [first_seen_us, last_seen_us] contains
  /// `timestamp_us` (present at that instant, whatever their current state),
  /// ordered by track id.
  virtual absl::StatusOr<std::vector<TrackInfo>> TracksActiveAt(absl::string_view stream_id,
                                                                int64_t timestamp_us) = 0;

  /// Per-track summaries of a stream's stored points, ordered by track id;
  /// only tracks with at least one point. UNIMPLEMENTED when the store keeps
  /// none (the default): callers then read the points.
  virtual absl::StatusOr<std::vector<TrackSummaryRecord>> TrackSummaries(
      absl::string_view stream_id) {
    return absl::UnimplementedError(
        absl::StrCat("this track store keeps no track summaries (stream ", stream_id, ")"));
  }

  /// Gallery entries of a track, oldest first (empty when none); the newest
  /// (the track's latest model) is last. At most the store's per-track bound.
  virtual absl::StatusOr<std::vector<GalleryEntry>> GetGallery(absl::string_view stream_id,
                                                               int64_t track_id) = 0;

  /// Streams, in creation order; only those of `site` when it is non-empty.
  virtual absl::StatusOr<std::vector<StreamInfo>> ListStreams(absl::string_view site) = 0;

  /// One stream's metadata.
  virtual absl::StatusOr<StreamInfo> GetStream(absl::string_view stream_id) = 0;

  /// The stream's newest snapshot; NOT_FOUND when it has none.
  virtual absl::StatusOr<SnapshotRecord> LatestSnapshot(absl::string_view stream_id) = 0;

  /// Stops accepting writes (UNAVAILABLE afterwards), commits what is queued,
  /// stops the writer and closes the database. OK when everything queued was
  /// committed; the most recent write error otherwise; DEADLINE_EXCEEDED when
  /// the queue was not drained by the deadline (the rest is then reported in
  /// health().failed_items). Queries fail with UNAVAILABLE after Close.
  /// Idempotent; the destructor calls it with a 10 s deadline.
  virtual absl::Status Close(absl::Time deadline) = 0;
};

}  // namespace moana::storage

#endif  // MOANA_STORAGE_TRACK_STORE_H_
