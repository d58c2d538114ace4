// SqliteTrackStore::Impl: the query connections (Borrow, LookupKey) and the
// queries of tracks, track summaries, streams and snapshots.
#include "storage/sqlite_store_impl.h"

#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "storage/quoted_input.h"

namespace moana::storage {

using internal::Connection;
using internal::ReadExtent;
using internal::Statement;
using internal::StatementResetter;
using internal::kExtentColumns;

namespace {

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

}  // namespace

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

}  // namespace moana::storage
