// A thin owner of one SQLite connection and its prepared statements, used by
// SqliteTrackStore. Not part of the storage interface: nothing outside
// storage/ should include it.
//
// No exceptions; every failure is an absl::Status whose message names the
// database path and the operation. This header does not include sqlite3.h.
//
//   MOANA_ASSIGN_OR_RETURN(std::unique_ptr<Connection> db,
//                          Connection::Open(path, Connection::Mode::kReadWriteCreate, busy));
//   MOANA_ASSIGN_OR_RETURN(Statement* s, db->Cached("SELECT x FROM t WHERE k = ?1"));
//   s->BindInt64(1, key);
//   MOANA_ASSIGN_OR_RETURN(bool row, s->Step());
//   ...
//   s->Reset();   // or let StatementResetter do it
//
// Thread-safety: thread-compatible. A Connection and its statements are used
// by one thread at a time (the caller serializes).
#ifndef MOANA_STORAGE_SQLITE_CONNECTION_H_
#define MOANA_STORAGE_SQLITE_CONNECTION_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "absl/container/flat_hash_map.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"

struct sqlite3;
struct sqlite3_stmt;

namespace moana::storage::internal {

class Connection;

// A prepared statement owned by its Connection (cached) or by the caller.
class Statement {
 public:
  Statement(sqlite3_stmt* stmt, Connection* db) : stmt_(stmt), db_(db) {}
  ~Statement();
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  // Parameters are 1-based. Text and blobs are copied by SQLite.
  void BindInt64(int index, int64_t value);
  void BindDouble(int index, double value);
  void BindText(int index, absl::string_view value);
  void BindBlob(int index, absl::string_view value);

  // true: a row is available; false: done. An error names the path and SQL.
  absl::StatusOr<bool> Step();
  // Steps to completion (for statements without rows), then resets.
  absl::Status Run();

  // Columns are 0-based; valid after Step() returned true.
  int64_t ColumnInt64(int column) const;
  double ColumnDouble(int column) const;
  std::string ColumnText(int column) const;
  std::string ColumnBlob(int column) const;
  bool ColumnIsNull(int column) const;

  // Resets the statement (ends its read of the database) and clears the
  // bindings. Always safe.
  void Reset();

 private:
  sqlite3_stmt* stmt_;
  Connection* db_;
};

// Resets a statement when it goes out of scope, so that no read transaction
// stays open by accident (an open read blocks WAL checkpoints).
class StatementResetter {
 public:
  explicit StatementResetter(Statement* s) : s_(s) {}
  ~StatementResetter() {
    if (s_ != nullptr) s_->Reset();
  }
  StatementResetter(const StatementResetter&) = delete;
  StatementResetter& operator=(const StatementResetter&) = delete;

 private:
  Statement* s_;
};

class Connection {
 public:
  enum class Mode {
    kReadWriteCreate,  // create the file when missing
    kReadWrite,        // the file must exist
    kReadOnly,
  };

  // Opens `path` (":memory:" for a private in-memory database). Fails with
  // PERMISSION_DENIED for a path that cannot be written (kReadWrite*:
  // including an existing file that SQLite could open only read-only),
  // NOT_FOUND for a missing file or folder, and the codes of SqliteError for
  // the rest. Sets the busy timeout.
  static absl::StatusOr<std::unique_ptr<Connection>> Open(const std::string& path, Mode mode,
                                                          absl::Duration busy_timeout);
  ~Connection();
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  // Runs one or more SQL statements that return no rows of interest.
  absl::Status Execute(absl::string_view sql);

  // The cached statement for `sql` (prepared on first use), reset. `slot`
  // distinguishes several simultaneous uses of the same SQL. The pointer
  // stays valid as long as the connection.
  absl::StatusOr<Statement*> Cached(absl::string_view sql, int slot = 0);

  // Runs a statement returning one integer (e.g. a PRAGMA).
  absl::StatusOr<int64_t> QueryInt64(absl::string_view sql);

  // Rows changed by the last statement.
  int64_t Changes() const;
  // Whether the file at path() is no longer the one this connection has
  // open (deleted, renamed, or replaced by another file): SQLite's
  // SQLITE_FCNTL_HAS_MOVED. false for ":memory:".
  absl::StatusOr<bool> FileHasMoved();

  // A status for the SQLite result code `rc` of `what`, with the
  // connection's current error message and the path. Codes: SQLITE_FULL ->
  // RESOURCE_EXHAUSTED; NOTADB, CORRUPT -> DATA_LOSS; READONLY, PERM, AUTH ->
  // PERMISSION_DENIED; BUSY, LOCKED -> UNAVAILABLE; CANTOPEN -> by errno;
  // CONSTRAINT, MISMATCH, RANGE -> INVALID_ARGUMENT; IOERR -> by errno
  // (ENOSPC, EFBIG, EDQUOT: RESOURCE_EXHAUSTED, else UNAVAILABLE); the rest
  // -> INTERNAL; INTERRUPT by the time limit -> DEADLINE_EXCEEDED. The
  // message ends with the system error, when there is one.
  absl::Status Error(int rc, absl::string_view what) const;

  const std::string& path() const { return path_; }
  sqlite3* raw() const { return db_; }

  // Per-query time limit (sqlite3_progress_handler): once armed by
  // StartTimeLimit, a statement still running `limit` after it (by `clock`)
  // is interrupted and fails with DEADLINE_EXCEEDED naming the limit and
  // `name` (what configures it, e.g. the server flag). limit <= 0: none.
  // `clock` null: absl::Now. The handler runs every 1000 virtual machine
  // steps, so the limit is kept to within microseconds; statements between StopTimeLimit and the next
  // StartTimeLimit are never interrupted.
  void SetTimeLimit(absl::Duration limit, std::string name, std::function<absl::Time()> clock);
  void StartTimeLimit();
  void StopTimeLimit();

 private:
  Connection(sqlite3* db, std::string path) : db_(db), path_(std::move(path)) {}
  static int OnProgress(void* self);

  sqlite3* db_;
  std::string path_;
  absl::Duration time_limit_ = absl::ZeroDuration();
  std::string time_limit_name_;
  std::function<absl::Time()> clock_;
  absl::Time deadline_ = absl::InfiniteFuture();
  bool interrupted_ = false;  // the progress handler stopped the last statement
  absl::flat_hash_map<std::string, std::unique_ptr<Statement>> cache_;
};

}  // namespace moana::storage::internal

#endif  // MOANA_STORAGE_SQLITE_CONNECTION_H_
