// SqliteTrackStore::Impl: opening the database (checking what the file is,
// migrating its schema, configuring the writer, opening the read-only
// connections, starting the writer thread) and closing it.
#include "storage/sqlite_store_impl.h"

#include <pthread.h>

#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "core/common/logging.h"
#include "core/common/status_macros.h"
#include "storage/sqlite_schema.h"

namespace moana::storage {

using internal::Connection;
using internal::FillPointRegions;
using internal::FillTrackExtents;
using internal::Statement;
using internal::StatementResetter;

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
    if (s.ok() && v == 4) s = FillPointRegions(db);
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

}  // namespace moana::storage
