// The MOANA tracking server: the TrackerService on a gRPC server with health
// checking and reflection, a worker pool for tracking, the stream sessions,
// the idle reaper, metrics (RPC and optional HTTP) and graceful shutdown.
//
//   ServerOptions options;
//   options.listen_address = "127.0.0.1:0";
//   MOANA_ASSIGN_OR_RETURN(std::unique_ptr<MoanaServer> server,
//                          MoanaServer::Start(options, std::make_shared<NullResultSink>()));
//   ... connect to absl::StrCat("127.0.0.1:", server->port()) ...
//   server->Shutdown();  // graceful, bounded by options.shutdown_deadline_s
//
// With a trajectory database (options.db_path set, or a store passed in):
//   options.db_path = "/var/lib/moana/lobby.db";
//   MOANA_ASSIGN_OR_RETURN(auto server, MoanaServer::Start(options));
// every tracked step is written to the store (SqliteResultSink) and the
// query RPCs (QueryTrajectories, GetTrack, TracksActiveAt, GetGallery) read
// it; shutdown flushes and closes the store. Every
// options.snapshot_interval_frames steps a stream's tracker snapshot is
// stored too, so that after a crash (kill -9) the stream, re-opened with the
// same id and open message, continues from it (see session_registry.h); a
// graceful shutdown stores a final snapshot at each stream's last frame, so
// after a routine restart streams continue exactly where they stopped.
//
// With options.http_listen_address set, the same process serves the web
// API (/api/v1, read-only, over the same store), /metrics and the viewer
// on its own thread pool (server/http/); every tracked frame is published
// into an in-memory UpdateHub for the live endpoints. Shutdown ends the
// live responses and stops it after the sessions are settled, before the
// store is closed.
#ifndef MOANA_SERVER_MOANA_SERVER_H_
#define MOANA_SERVER_MOANA_SERVER_H_

#include <condition_variable>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "absl/status/statusor.h"
#include "grpcpp/server.h"
#include "server/http/http_server.h"
#include "server/http/update_hub.h"
#include "server/metrics.h"
#include "server/result_sink.h"
#include "server/server_options.h"
#include "server/sqlite_result_sink.h"
#include "server/session_registry.h"
#include "server/tracker_service.h"
#include "server/worker_pool.h"
#include "storage/track_store.h"

namespace moana::server {

class MoanaServer {
 public:
  // Validates the options, reads the TLS files and starts serving. Errors:
  // INVALID_ARGUMENT (options), NOT_FOUND (a TLS file), UNAVAILABLE (cannot
  // listen on the address or the metrics port). `sink` must not be null.
  static absl::StatusOr<std::unique_ptr<MoanaServer>> Start(const ServerOptions& options,
                                                            std::shared_ptr<ResultSink> sink);
  // As above, with `store` answering the query RPCs (null: they answer
  // FAILED_PRECONDITION). The caller keeps the store open until Shutdown()
  // has returned; `sink` usually writes into the same store.
  static absl::StatusOr<std::unique_ptr<MoanaServer>> Start(
      const ServerOptions& options, std::shared_ptr<ResultSink> sink,
      std::shared_ptr<storage::TrackStore> store);
  // The production start: with options.db_path, opens (creating or
  // migrating) that SQLite database, writes through a SqliteResultSink and
  // answers the queries from it; Shutdown() flushes and closes it. Without
  // db_path: NullResultSink, no queries (said in the startup log). Errors
  // as above, plus the store's Open errors (naming the path).
  static absl::StatusOr<std::unique_ptr<MoanaServer>> Start(const ServerOptions& options);
  ~MoanaServer();  // Shutdown()
  MoanaServer(const MoanaServer&) = delete;
  MoanaServer& operator=(const MoanaServer&) = delete;

  // The bound gRPC port, and the metrics HTTP port (-1 when off).
  int port() const { return port_; }
  int metrics_port() const;
  // The web API's port (-1 when off).
  int http_port() const { return web_ ? web_->port() : -1; }
  // The live update hub (null when the web API is off).
  http::UpdateHub* update_hub() { return hub_.get(); }

  // Graceful shutdown: health goes NOT_SERVING, new calls and streams are
  // refused (UNAVAILABLE), every open Track call finishes (UNAVAILABLE) once
  // its in-flight frame (and one already received) is answered; after
  // shutdown_deadline_s the remaining calls are cancelled. Then, with a
  // store, every open stream gets a final snapshot at its last processed
  // frame and stays open in the store: after the restart a client that
  // re-opens it resumes there (the calls' status message says so). Without
  // a store, or with options.close_streams_on_shutdown, the sessions are
  // closed instead (reported to the sink). Streams closed by their client
  // stay closed. Last, the sink is flushed and an owned store closed.
  // Idempotent and thread-safe; blocks until done.
  void Shutdown();
  // Blocks until Shutdown() has completed (from another thread).
  void Wait();

  SessionRegistry& registry() { return *registry_; }
  // The query store (null without one).
  storage::TrackStore* store() { return store_.get(); }
  Metrics& metrics() { return metrics_; }
  const ServerOptions& options() const { return options_; }
  // The tracking workers (their fairness counts).
  const WorkerPool& worker_pool() const { return *pool_; }

 private:
  explicit MoanaServer(const ServerOptions& options);
  static absl::StatusOr<std::unique_ptr<MoanaServer>> StartImpl(std::unique_ptr<MoanaServer> s);
  void ReapLoop();

  const ServerOptions options_;
  std::shared_ptr<ResultSink> sink_;
  std::shared_ptr<storage::TrackStore> store_;   // null: no queries
  std::shared_ptr<SqliteResultSink> store_sink_;  // its counters, when the sink is one
  bool owns_store_ = false;                      // opened by Start(options): closed by Shutdown
  std::unique_ptr<WorkerPool> query_pool_;       // runs the query RPCs (blocking reads)
  Metrics metrics_;
  std::unique_ptr<WorkerPool> pool_;
  std::unique_ptr<SessionRegistry> registry_;
  std::unique_ptr<TrackerServiceImpl> service_;
  std::unique_ptr<grpc::Server> server_;
  std::unique_ptr<MetricsHttpServer> http_;       // --metrics-port (kept for compatibility)
  std::unique_ptr<http::UpdateHub> hub_;          // with the web API: live updates
  std::unique_ptr<http::HttpServer> web_;         // the web API, /metrics and the viewer
  int port_ = 0;
  bool started_ = false;

  std::mutex mu_;
  std::condition_variable cv_;
  bool stopping_ = false;
  bool stopped_ = false;
  std::thread reaper_;
};

}  // namespace moana::server

#endif  // MOANA_SERVER_MOANA_SERVER_H_
