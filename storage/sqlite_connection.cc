#include "storage/sqlite_connection.h"

#include <sqlite3.h>

#include <cerrno>
#include <cstring>
#include <utility>

#include "absl/strings/str_cat.h"

namespace moana::storage::internal {
namespace {

absl::StatusCode CodeFor(int rc, int sys_errno) {
  switch (rc & 0xff) {
    case SQLITE_FULL:
      return absl::StatusCode::kResourceExhausted;
    case SQLITE_NOTADB:
    case SQLITE_CORRUPT:
      return absl::StatusCode::kDataLoss;
    case SQLITE_READONLY:
    case SQLITE_PERM:
    case SQLITE_AUTH:
      return absl::StatusCode::kPermissionDenied;
    case SQLITE_BUSY:
    case SQLITE_LOCKED:
      return absl::StatusCode::kUnavailable;
    case SQLITE_CONSTRAINT:
    case SQLITE_MISMATCH:
    case SQLITE_RANGE:
      return absl::StatusCode::kInvalidArgument;
    case SQLITE_CANTOPEN:
      if (sys_errno == EACCES || sys_errno == EPERM || sys_errno == EROFS) {
        return absl::StatusCode::kPermissionDenied;
      }
      if (sys_errno == ENOENT || sys_errno == ENOTDIR) return absl::StatusCode::kNotFound;
      return absl::StatusCode::kUnavailable;
    case SQLITE_IOERR:
      // A full disk, a file-size limit (RLIMIT_FSIZE) or a disk quota.
      if (sys_errno == ENOSPC || sys_errno == EFBIG || sys_errno == EDQUOT) {
        return absl::StatusCode::kResourceExhausted;
      }
      return absl::StatusCode::kUnavailable;
    default:
      return absl::StatusCode::kInternal;
  }
}

}  // namespace

Statement::~Statement() { sqlite3_finalize(stmt_); }

void Statement::BindInt64(int index, int64_t value) { sqlite3_bind_int64(stmt_, index, value); }
void Statement::BindDouble(int index, double value) { sqlite3_bind_double(stmt_, index, value); }
void Statement::BindText(int index, absl::string_view value) {
  sqlite3_bind_text64(stmt_, index, value.data(), value.size(), SQLITE_TRANSIENT, SQLITE_UTF8);
}
void Statement::BindBlob(int index, absl::string_view value) {
  // A zero-length blob must still be a blob, not NULL.
  static const char kEmpty = 0;
  sqlite3_bind_blob64(stmt_, index, value.empty() ? &kEmpty : value.data(), value.size(),
                      SQLITE_TRANSIENT);
}

absl::StatusOr<bool> Statement::Step() {
  const int rc = sqlite3_step(stmt_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  absl::Status status = db_->Error(rc, absl::StrCat("executing \"", sqlite3_sql(stmt_), "\""));
  sqlite3_reset(stmt_);
  return status;
}

absl::Status Statement::Run() {
  absl::StatusOr<bool> r = Step();
  while (r.ok() && *r) r = Step();
  Reset();
  return r.status();
}

int64_t Statement::ColumnInt64(int column) const { return sqlite3_column_int64(stmt_, column); }
double Statement::ColumnDouble(int column) const { return sqlite3_column_double(stmt_, column); }
std::string Statement::ColumnText(int column) const {
  const unsigned char* p = sqlite3_column_text(stmt_, column);
  const int n = sqlite3_column_bytes(stmt_, column);
  return p == nullptr ? std::string() : std::string(reinterpret_cast<const char*>(p), n);
}
std::string Statement::ColumnBlob(int column) const {
  const void* p = sqlite3_column_blob(stmt_, column);
  const int n = sqlite3_column_bytes(stmt_, column);
  return p == nullptr ? std::string() : std::string(static_cast<const char*>(p), n);
}
bool Statement::ColumnIsNull(int column) const {
  return sqlite3_column_type(stmt_, column) == SQLITE_NULL;
}

void Statement::Reset() {
  sqlite3_reset(stmt_);
  sqlite3_clear_bindings(stmt_);
}

absl::StatusOr<std::unique_ptr<Connection>> Connection::Open(const std::string& path, Mode mode,
                                                            absl::Duration busy_timeout) {
  int flags = SQLITE_OPEN_NOMUTEX;  // we serialize each connection ourselves
  switch (mode) {
    case Mode::kReadWriteCreate:
      flags |= SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE;
      break;
    case Mode::kReadWrite:
      flags |= SQLITE_OPEN_READWRITE;
      break;
    case Mode::kReadOnly:
      flags |= SQLITE_OPEN_READONLY;
      break;
  }
  sqlite3* raw = nullptr;
  const int rc = sqlite3_open_v2(path.c_str(), &raw, flags, nullptr);
  if (raw == nullptr) {
    return absl::ResourceExhaustedError(
        absl::StrCat(path, ": cannot allocate an SQLite connection"));
  }
  std::unique_ptr<Connection> db(new Connection(raw, path));
  if (rc != SQLITE_OK) {
    const int sys = sqlite3_system_errno(raw);
    absl::Status s = db->Error(rc, "opening the database");
    if (sys != 0) {
      s = absl::Status(s.code(), absl::StrCat(s.message(), " (", std::strerror(sys), ")"));
    }
    return s;
  }
  sqlite3_extended_result_codes(raw, 1);
  if (mode != Mode::kReadOnly && path != ":memory:" && sqlite3_db_readonly(raw, "main") == 1) {
    return absl::PermissionDeniedError(
        absl::StrCat(path, ": the database file is read-only (cannot store tracks there)"));
  }
  sqlite3_busy_timeout(raw, static_cast<int>(absl::ToInt64Milliseconds(busy_timeout)));
  return db;
}

Connection::~Connection() {
  cache_.clear();  // finalize statements before closing
  sqlite3_close_v2(db_);
}

absl::Status Connection::Execute(absl::string_view sql) {
  const std::string text(sql);
  char* message = nullptr;
  const int rc = sqlite3_exec(db_, text.c_str(), nullptr, nullptr, &message);
  sqlite3_free(message);
  if (rc != SQLITE_OK) return Error(rc, absl::StrCat("executing \"", sql, "\""));
  return absl::OkStatus();
}

absl::StatusOr<Statement*> Connection::Cached(absl::string_view sql, int slot) {
  std::string key = absl::StrCat(slot, "|", sql);
  auto it = cache_.find(key);
  if (it != cache_.end()) return it->second.get();
  sqlite3_stmt* stmt = nullptr;
  const int rc = sqlite3_prepare_v3(db_, sql.data(), static_cast<int>(sql.size()),
                                    SQLITE_PREPARE_PERSISTENT, &stmt, nullptr);
  if (rc != SQLITE_OK) {
    sqlite3_finalize(stmt);
    return Error(rc, absl::StrCat("preparing \"", sql, "\""));
  }
  auto owned = std::make_unique<Statement>(stmt, this);
  Statement* result = owned.get();
  cache_.emplace(std::move(key), std::move(owned));
  return result;
}

absl::StatusOr<int64_t> Connection::QueryInt64(absl::string_view sql) {
  absl::StatusOr<Statement*> s = Cached(sql);
  if (!s.ok()) return s.status();
  StatementResetter reset(*s);
  absl::StatusOr<bool> row = (*s)->Step();
  if (!row.ok()) return row.status();
  if (!*row) {
    return absl::InternalError(absl::StrCat(path_, ": \"", sql, "\" returned no row"));
  }
  return (*s)->ColumnInt64(0);
}

int64_t Connection::Changes() const { return sqlite3_changes64(db_); }

void Connection::SetTimeLimit(absl::Duration limit, std::string name,
                              std::function<absl::Time()> clock) {
  time_limit_ = limit;
  time_limit_name_ = std::move(name);
  clock_ = std::move(clock);
  deadline_ = absl::InfiniteFuture();
  // Every 1000 virtual machine steps: about a microsecond of work, against
  // some 30 ns for reading the clock.
  if (limit > absl::ZeroDuration()) {
    sqlite3_progress_handler(db_, 1000, &Connection::OnProgress, this);
  } else {
    sqlite3_progress_handler(db_, 0, nullptr, nullptr);
  }
}

void Connection::StartTimeLimit() {
  interrupted_ = false;
  if (time_limit_ <= absl::ZeroDuration()) return;
  deadline_ = (clock_ ? clock_() : absl::Now()) + time_limit_;
}

void Connection::StopTimeLimit() { deadline_ = absl::InfiniteFuture(); }

int Connection::OnProgress(void* self) {
  Connection* c = static_cast<Connection*>(self);
  if (c->deadline_ == absl::InfiniteFuture()) return 0;
  if ((c->clock_ ? c->clock_() : absl::Now()) <= c->deadline_) return 0;
  c->interrupted_ = true;
  return 1;  // sqlite3_step returns SQLITE_INTERRUPT
}

absl::Status Connection::Error(int rc, absl::string_view what) const {
  // The SQL (`what`) is left out: the message goes to web clients.
  if ((rc & 0xff) == SQLITE_INTERRUPT && interrupted_) {
    return absl::DeadlineExceededError(absl::StrCat(
        path_, ": query stopped: it ran longer than the per-query time limit of ",
        absl::FormatDuration(time_limit_),
        time_limit_name_.empty() ? "" : absl::StrCat(" (", time_limit_name_, ")"),
        "; narrow the query (a shorter time window, one stream)"));
  }
  const int sys = sqlite3_system_errno(db_);
  const char* detail = sqlite3_errmsg(db_);
  std::string message = absl::StrCat(path_, ": ", what, ": ", sqlite3_errstr(rc));
  if (detail != nullptr && std::strcmp(detail, sqlite3_errstr(rc)) != 0) {
    absl::StrAppend(&message, " (", detail, ")");
  }
  absl::StrAppend(&message, " [sqlite code ", rc, "]");
  if ((rc & 0xff) == SQLITE_IOERR && sys != 0) absl::StrAppend(&message, ": ", std::strerror(sys));
  return absl::Status(CodeFor(rc, sys), message);
}

absl::StatusOr<bool> Connection::FileHasMoved() {
  if (path_ == ":memory:") return false;
  int moved = 0;
  const int rc = sqlite3_file_control(db_, "main", SQLITE_FCNTL_HAS_MOVED, &moved);
  if (rc != SQLITE_OK) return Error(rc, "checking that the file is still in place");
  return moved != 0;
}

}  // namespace moana::storage::internal
