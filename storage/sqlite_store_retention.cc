// SqliteTrackStore::Impl: retention (deleting rows older than the
// retention, a few thousand per transaction, between insert batches, and
// making again the summaries of the tracks it cut) and saving what was
// committed when the database file is deleted or replaced under the store.
#include "storage/sqlite_store_impl.h"

#include <algorithm>
#include <filesystem>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"

namespace moana::storage {

using internal::Connection;
using internal::DeleteOldRegionRows;
using internal::RecomputeExtents;
using internal::Statement;
using internal::StatementResetter;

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
      nullptr,  // point_regions: DeleteOldRegionRows
  };
  auto lock = LockWriterDb();
  Connection& db = *writer_;
  MOANA_RETURN_IF_ERROR(db.Execute("BEGIN IMMEDIATE"));
  absl::StatusOr<Statement*> s =
      kSql[table] != nullptr ? db.Cached(kSql[table]) : absl::StatusOr<Statement*>(nullptr);
  absl::Status status = s.status();
  int64_t deleted = 0;
  if (status.ok() && *s == nullptr) {
    absl::StatusOr<int64_t> n =
        DeleteOldRegionRows(db, stream_key, cutoff_us, options_.retention_batch_rows);
    status = n.status();
    if (n.ok()) deleted = *n;
  } else if (status.ok()) {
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
  if (table == 4 && deleted > 0) region_cache_.clear();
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

}  // namespace moana::storage
