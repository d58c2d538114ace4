// SqliteTrackStore::Impl: the writer thread. It takes batches off the
// queue, applies each in one BEGIN IMMEDIATE transaction (retried on
// failure), and reports the tickets committed or failed.
#include "storage/sqlite_store_impl.h"

#include <algorithm>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/common/logging.h"
#include "core/common/status_macros.h"
#include "storage/quoted_input.h"

namespace moana::storage {

using internal::Connection;
using internal::ExtentPointOf;
using internal::Op;
using internal::Statement;
using internal::StatementResetter;
using internal::TrackAggMap;
using internal::kFlagInterpolated;
using internal::kFlagMetric;
using internal::kMaxFailuresKept;
using internal::kMinI64;

// ---------------------------------------------------------------------------
// Writer thread.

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
    region_cache_.clear();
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

absl::Status SqliteTrackStore::Impl::ApplyOp(
    Op& op, std::vector<std::pair<Ticket, absl::Status>>* op_errors,
    absl::flat_hash_map<std::string, int64_t>* frames, int64_t* points,
    TrackAggMap* agg) {
  Connection& db = *writer_;
  if (op.kind == Op::Kind::kOpenStream) return ApplyOpenStream(op.info);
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
  const int64_t key = it->second;
  switch (op.kind) {
    case Op::Kind::kOpenStream:
      break;  // handled above
    case Op::Kind::kCloseStream: {
      MOANA_ASSIGN_OR_RETURN(
          Statement * s, db.Cached("UPDATE streams SET closed_at_us = ?2 WHERE stream_key = ?1"));
      s->BindInt64(1, key);
      s->BindInt64(2, op.timestamp_us);
      return s->Run();
    }
    case Op::Kind::kPoints:
      return ApplyPoints(key, op, frames, points, agg);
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
    case Op::Kind::kGallery:
      return ApplyGallery(key, op.gallery);
    case Op::Kind::kSnapshot:
      return ApplySnapshot(key, op, op_errors);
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

absl::Status SqliteTrackStore::Impl::ApplyOpenStream(const StreamInfo& i) {
  Connection& db = *writer_;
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

absl::Status SqliteTrackStore::Impl::ApplyPoints(int64_t key, const Op& op,
                                                 absl::flat_hash_map<std::string, int64_t>* frames,
                                                 int64_t* points, TrackAggMap* agg) {
  Connection& db = *writer_;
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

absl::Status SqliteTrackStore::Impl::ApplySnapshot(
    int64_t key, const Op& op, std::vector<std::pair<Ticket, absl::Status>>* op_errors) {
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
      writer_->Cached("INSERT INTO snapshots(stream, last_frame_index, created_at_us, blob) "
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

}  // namespace moana::storage
