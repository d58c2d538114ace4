// ResultSink that persists what the server tracks into a storage::TrackStore
// (the SQLite store in production): each stream's open/close records, each
// step's points (timestamps in whole microseconds) and the tracks' state
// changes from the step's events.
//
//   storage::SqliteTrackStoreOptions so;
//   so.path = "/var/lib/moana/lobby.db";
//   MOANA_ASSIGN_OR_RETURN(std::unique_ptr<storage::SqliteTrackStore> db,
//                          storage::SqliteTrackStore::Open(so));
//   std::shared_ptr<storage::TrackStore> store = std::move(db);
//   auto sink = std::make_shared<SqliteResultSink>(store, &metrics);
//
// Never blocks: the store's write calls only queue (its enqueue_wait must be
// 0, the default). A write the store refuses (RESOURCE_EXHAUSTED when its
// queue is full, or any other error) is not retried: it is counted here
// (write_errors, dropped_points), counted in the server's errors_total by
// code, and logged (the first one, then at most one line per 10 s). A stream
// whose OpenStream was refused is opened again before its next write.
//
// Events map to states: confirmed / reidentified -> active, lost -> lost,
// deleted -> deleted (storage::ToTrackState).
//
// Thread-safe (the ResultSink ordering contract is all it relies on).
#ifndef MOANA_SERVER_SQLITE_RESULT_SINK_H_
#define MOANA_SERVER_SQLITE_RESULT_SINK_H_

#include <atomic>
#include <chrono>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <string>

#include "absl/status/status.h"
#include "absl/time/time.h"
#include "core/tracker/tracker.h"
#include "server/metrics.h"
#include "server/result_sink.h"
#include "storage/track_store.h"

namespace moana::server {

// The store's stream record for a server stream.
storage::StreamInfo ToStoreStream(const StreamRecord& stream);

class SqliteResultSink : public ResultSink {
 public:
  // `store` must not be null. `metrics` may be null (no server metrics).
  // Flush waits at most `flush_timeout` for the store.
  SqliteResultSink(std::shared_ptr<storage::TrackStore> store, Metrics* metrics,
                   absl::Duration flush_timeout = absl::Seconds(10));

  void OnStreamOpened(const StreamRecord& stream) override;
  void OnStep(const StepRecord& step) override;
  void OnStreamClosed(const StreamRecord& stream, const StepRecord& final_step) override;
  // The store's PutSnapshot. Skipped (and logged) for a stream one of whose
  // writes the store refused since it was opened in this process: a snapshot
  // stored after lost points would make a restore skip them for good, while
  // the previous snapshot lets them be tracked again.
  void OnSnapshot(const std::string& stream_id, int64_t last_frame_index,
                  std::string blob) override;
  // The store's Flush with the deadline now + flush_timeout.
  absl::Status Flush() override;

  storage::TrackStore& store() { return *store_; }
  // Write calls the store refused, and the points they carried.
  int64_t write_errors() const { return write_errors_.load(std::memory_order_relaxed); }
  int64_t dropped_points() const { return dropped_points_.load(std::memory_order_relaxed); }

 private:
  // Re-opens the stream when its OpenStream was refused; false when it is
  // still not open (the write is then counted as refused by the caller).
  bool EnsureOpen(const std::string& stream_id);
  void WriteStep(const StepRecord& step);
  void Refused(const std::string& what, const std::string& stream_id, const absl::Status& status,
               int64_t points);

  const std::shared_ptr<storage::TrackStore> store_;
  Metrics* const metrics_;
  const absl::Duration flush_timeout_;
  std::atomic<int64_t> write_errors_{0};
  std::atomic<int64_t> dropped_points_{0};

  std::mutex mu_;
  // Streams whose OpenStream was refused, with their record for the retry.
  std::map<std::string, storage::StreamInfo> unopened_;
  // Streams with a refused write since their OnStreamOpened: no snapshots.
  std::set<std::string> lossy_;
  std::chrono::steady_clock::time_point last_log_{};
  int64_t unlogged_ = 0;
};

}  // namespace moana::server

#endif  // MOANA_SERVER_SQLITE_RESULT_SINK_H_
