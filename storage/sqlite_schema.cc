#include "storage/sqlite_schema.h"

namespace moana::storage::internal {
namespace {

// Version 1.
//  - streams: stream_key is the compact integer every other table refers to.
//  - points: clustered on (stream, ts_us, track_id) (WITHOUT ROWID), which is
//    both the query order and the paging cursor. No second index: a whole
//    track is read as the time range [first_seen, last_seen] of its summary,
//    which keeps inserts at one b-tree write per point. flags bit 0:
//    interpolated; bit 1 (written since self-calibration reached the
//    queries): the ground columns are metres (PointRecord::metric).
//  - tracks: one summary per (stream, track_id); tracks_by_last_seen serves
//    retention.
//  - galleries: stored appearance models, by (stream, track, time); the
//    writer keeps the newest max_gallery_entries_per_track per track.
//  - snapshots: the newest per stream only.
constexpr const char kV1[] = R"sql(
CREATE TABLE streams(
  stream_key INTEGER PRIMARY KEY,
  stream_id TEXT NOT NULL UNIQUE,
  site TEXT NOT NULL,
  camera_id TEXT NOT NULL,
  calibration TEXT NOT NULL,
  options BLOB NOT NULL,
  frame_rate_hz REAL NOT NULL,
  image_width INTEGER NOT NULL,
  image_height INTEGER NOT NULL,
  opened_at_us INTEGER NOT NULL,
  closed_at_us INTEGER);
CREATE INDEX streams_by_site ON streams(site, stream_key);
CREATE TABLE points(
  stream INTEGER NOT NULL,
  ts_us INTEGER NOT NULL,
  track_id INTEGER NOT NULL,
  frame INTEGER NOT NULL,
  box_left REAL NOT NULL,
  box_top REAL NOT NULL,
  box_width REAL NOT NULL,
  box_height REAL NOT NULL,
  ground_x REAL NOT NULL,
  ground_y REAL NOT NULL,
  confidence REAL NOT NULL,
  flags INTEGER NOT NULL,
  PRIMARY KEY(stream, ts_us, track_id)) WITHOUT ROWID;
CREATE TABLE tracks(
  stream INTEGER NOT NULL,
  track_id INTEGER NOT NULL,
  first_seen_us INTEGER NOT NULL,
  last_seen_us INTEGER NOT NULL,
  state INTEGER NOT NULL,
  length INTEGER NOT NULL,
  PRIMARY KEY(stream, track_id));
CREATE INDEX tracks_by_last_seen ON tracks(stream, last_seen_us);
CREATE TABLE galleries(
  stream INTEGER NOT NULL,
  track_id INTEGER NOT NULL,
  updated_at_us INTEGER NOT NULL,
  format_version INTEGER NOT NULL,
  model BLOB NOT NULL,
  PRIMARY KEY(stream, track_id, updated_at_us));
CREATE INDEX galleries_by_time ON galleries(stream, updated_at_us);
CREATE TABLE snapshots(
  stream INTEGER PRIMARY KEY,
  last_frame_index INTEGER NOT NULL,
  created_at_us INTEGER NOT NULL,
  blob BLOB NOT NULL);
)sql";

// Version 2: each stream's online self-calibration (what it calibrated, or
// why it refused), as core::SelfCalibrationText; '' when it has none.
constexpr const char kV2[] = R"sql(
ALTER TABLE streams ADD COLUMN self_calibration TEXT NOT NULL DEFAULT '';
)sql";

// Version 3: per-track summaries of the stored points, so that listing
// tracks reads no points (TrackStore::TrackSummaries). One row per (track,
// plane): plane 0 the ground columns of every point, 1 the box foot point
// of every point, 2 the ground columns of the points flagged metric (no row
// when there are none). Kept by the writer in each batch; the migration
// fills it from the stored points (SqliteTrackStore, after this SQL, in the
// same transaction: FillTrackExtents).
constexpr const char kV3[] = R"sql(
CREATE TABLE track_extents(
  stream INTEGER NOT NULL,
  track_id INTEGER NOT NULL,
  plane INTEGER NOT NULL,
  point_count INTEGER NOT NULL,
  first_us INTEGER NOT NULL,
  last_us INTEGER NOT NULL,
  path_length REAL NOT NULL,
  first_x REAL NOT NULL,
  first_y REAL NOT NULL,
  last_x REAL NOT NULL,
  last_y REAL NOT NULL,
  min_x REAL NOT NULL,
  min_y REAL NOT NULL,
  max_x REAL NOT NULL,
  max_y REAL NOT NULL,
  max_speed REAL NOT NULL,
  PRIMARY KEY(stream, track_id, plane)) WITHOUT ROWID;
)sql";

// Version 4: an R*Tree index of where the points are, for region queries
// (QueryPoints with a rect or polygon). One row per (stream, track, 10 s
// bucket of ts_us) with points: the box of their ground columns, their time
// span in seconds, and the stream key as a fourth dimension (min_s = max_s),
// so that a query of one stream does not visit the others' boxes. The
// R*Tree keeps 32-bit floats, rounded outwards, so a box always holds its
// points; first_us and last_us keep the span exactly. A row only says where to look: a query still tests each point.
// Kept by the writer in each batch (a bucket may have more than one row:
// each is a valid cover); retention deletes a row once last_us is older
// than the cutoff. The migration fills it from the stored points
// (SqliteTrackStore, after this SQL, in the same transaction:
// FillPointRegions, one pass in table order instead of a GROUP BY's sort).
constexpr const char kV4[] = R"sql(
CREATE VIRTUAL TABLE point_regions USING rtree(
  id, min_x, max_x, min_y, max_y, min_t, max_t, min_s, max_s,
  +track_id INTEGER, +first_us INTEGER, +last_us INTEGER);
)sql";

constexpr const char* const kAll[] = {kV1, kV2, kV3, kV4};

}  // namespace

absl::Span<const char* const> Migrations() { return absl::MakeConstSpan(kAll); }

}  // namespace moana::storage::internal
