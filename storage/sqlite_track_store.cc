// SqliteTrackStore: the options' Validate and the public class, which
// checks each call's input and hands it to Impl (sqlite_store_impl.h; its
// parts are in the sqlite_store_*.cc files).
#include "storage/sqlite_track_store.h"

#include <memory>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "storage/sqlite_store_impl.h"

namespace moana::storage {

using internal::CheckStreamId;
using internal::Finite;
using internal::Op;
using internal::kMaxStreamIdBytes;

namespace internal {

absl::Status CheckStreamId(absl::string_view id, absl::string_view field) {
  if (id.empty()) return absl::InvalidArgumentError(absl::StrCat(field, " is empty"));
  if (id.size() > kMaxStreamIdBytes) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, " has ", id.size(), " bytes (at most ", kMaxStreamIdBytes, ")"));
  }
  return absl::OkStatus();
}

}  // namespace internal

namespace {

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
