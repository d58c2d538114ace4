// The gRPC service moana.v1.TrackerService on the callback API. Handlers
// authenticate, call the session registry and convert the status once
// (ToGrpcStatus); the Track stream's reactor hands every message to the
// worker pool, so no tracking runs on a gRPC thread.
//
// Track protocol per stream: one read, then the work on the pool, then one
// write, then the next read: at most one operation in flight, and the reply
// for frame k is written before frame k+1 is read. A write completes only
// as the client's flow-control window allows, so a client that does not
// read its replies stalls its own stream (no worker is held); what it can
// make the server buffer is one frame, one reply and the call's receive
// window (ServerOptions::stream_window_bytes, fixed in moana_server.cc).
//
// Used through MoanaServer (moana_server.h); exposed for tests only.
#ifndef MOANA_SERVER_TRACKER_SERVICE_H_
#define MOANA_SERVER_TRACKER_SERVICE_H_

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <set>
#include <string>

#include "absl/status/statusor.h"
#include "moana/v1/tracker.grpc.pb.h"
#include "server/metrics.h"
#include "server/result_sink.h"
#include "server/server_options.h"
#include "server/sqlite_result_sink.h"
#include "server/session_registry.h"
#include "server/worker_pool.h"
#include "storage/track_store.h"

namespace moana::server {

class TrackReactor;

class TrackerServiceImpl final : public v1::TrackerService::CallbackService {
 public:
  TrackerServiceImpl(const ServerOptions& options, SessionRegistry* registry, WorkerPool* pool,
                     Metrics* metrics, std::shared_ptr<ResultSink> sink);

  grpc::ServerBidiReactor<v1::TrackRequest, v1::TrackResponse>* Track(
      grpc::CallbackServerContext* context) override;
  grpc::ServerUnaryReactor* ListStreams(grpc::CallbackServerContext* context,
                                        const v1::ListStreamsRequest* request,
                                        v1::ListStreamsResponse* response) override;
  grpc::ServerUnaryReactor* DescribeStream(grpc::CallbackServerContext* context,
                                           const v1::DescribeStreamRequest* request,
                                           v1::StreamInfo* response) override;
  grpc::ServerUnaryReactor* CloseStream(grpc::CallbackServerContext* context,
                                        const v1::CloseStreamRequest* request,
                                        v1::CloseStreamResponse* response) override;
  grpc::ServerUnaryReactor* GetServerStatus(grpc::CallbackServerContext* context,
                                            const v1::GetServerStatusRequest* request,
                                            v1::ServerStatus* response) override;
  grpc::ServerUnaryReactor* GetMetrics(grpc::CallbackServerContext* context,
                                       const v1::GetMetricsRequest* request,
                                       v1::GetMetricsResponse* response) override;
  // The query RPCs (query_service.cc): run on the query pool, never on a
  // gRPC thread; FAILED_PRECONDITION when there is no store.
  grpc::ServerUnaryReactor* QueryTrajectories(grpc::CallbackServerContext* context,
                                              const v1::QueryTrajectoriesRequest* request,
                                              v1::QueryTrajectoriesResponse* response) override;
  grpc::ServerUnaryReactor* GetTrack(grpc::CallbackServerContext* context,
                                     const v1::GetTrackRequest* request,
                                     v1::GetTrackResponse* response) override;
  grpc::ServerUnaryReactor* TracksActiveAt(grpc::CallbackServerContext* context,
                                           const v1::TracksActiveAtRequest* request,
                                           v1::TracksActiveAtResponse* response) override;
  grpc::ServerUnaryReactor* GetGallery(grpc::CallbackServerContext* context,
                                       const v1::GetGalleryRequest* request,
                                       v1::GetGalleryResponse* response) override;

  // The trajectory store the queries read (null: none), its path for the
  // status, the sink writing into it (null, or its failure counters) and the
  // pool the queries run on (not null when `store` is set). With a store,
  // every options.snapshot_interval_frames steps of a stream the tracker's
  // snapshot goes to the sink after the step. Call before the service is
  // registered.
  void SetStore(std::shared_ptr<storage::TrackStore> store, std::string path,
                std::shared_ptr<SqliteResultSink> store_sink, WorkerPool* query_pool);

  // The caller's site from "authorization: Bearer <token>": empty when the
  // server has no tokens; UNAUTHENTICATED when the token is missing or unknown.
  absl::StatusOr<std::string> Authenticate(const grpc::CallbackServerContext& context) const;

  // Refuses new streams and finishes every Track call (UNAVAILABLE) once its
  // in-flight frame, and a frame whose read had already completed, have been
  // answered. The status message says whether the stream is kept for a
  // resume (ShutdownStatus).
  void BeginShutdown();
  // Whether a shutdown keeps the open streams for a resume after the restart
  // (a store, and not options.close_streams_on_shutdown), or closes them.
  bool KeepsStreamsOnShutdown() const;
  // What a Track call attached to `session` is told when the server shuts
  // down: UNAVAILABLE, naming the stream and its last processed frame, and
  // saying whether reopening it resumes there or starts a new stream.
  grpc::Status ShutdownStatus(const StreamSession& session) const;
  // Ends every Track call whose reply has waited for the client's
  // flow-control window for longer than options.write_timeout_s: the call
  // is finished with DEADLINE_EXCEEDED naming the stream, and the stream is
  // detached at once (the status reaches the client only if it reads).
  // Returns how many. Non-blocking; the server's reaper calls it.
  int ExpireStalledWrites();
  // Waits until every Track reactor is done; false on timeout.
  bool WaitForReactors(std::chrono::milliseconds timeout);
  bool shutting_down() const { return shutting_down_.load(); }
  std::string RenderMetrics() const;

 private:
  friend class TrackReactor;
  void ReactorStarted(TrackReactor* r);
  void ReactorDone(TrackReactor* r);
  grpc::ServerUnaryReactor* FinishUnary(grpc::CallbackServerContext* context,
                                        const absl::Status& status);
  // Authenticates, checks that there is a store, then runs `query(site)` on
  // the query pool and finishes the call with its status.
  grpc::ServerUnaryReactor* RunQuery(grpc::CallbackServerContext* context, const char* rpc,
                                     std::function<absl::Status(const std::string& site)> query);
  // The stream's stored record after the access check: NOT_FOUND for a
  // stream with no stored data, PERMISSION_DENIED for another site's.
  absl::StatusOr<storage::StreamInfo> StoredStream(const std::string& stream_id,
                                                   const std::string& caller_site) const;
  absl::Status DoQueryTrajectories(const v1::QueryTrajectoriesRequest& request,
                                   const std::string& caller_site,
                                   v1::QueryTrajectoriesResponse* response) const;
  absl::Status DoGetTrack(const v1::GetTrackRequest& request, const std::string& caller_site,
                          v1::GetTrackResponse* response) const;
  absl::Status DoTracksActiveAt(const v1::TracksActiveAtRequest& request,
                                const std::string& caller_site,
                                v1::TracksActiveAtResponse* response) const;
  absl::Status DoGetGallery(const v1::GetGalleryRequest& request, const std::string& caller_site,
                            v1::GetGalleryResponse* response) const;
  void FillStoreStatus(v1::StoreStatus* out) const;

  const ServerOptions options_;
  SessionRegistry* registry_;
  WorkerPool* pool_;
  Metrics* metrics_;
  std::shared_ptr<ResultSink> sink_;
  std::shared_ptr<storage::TrackStore> store_;
  std::string store_path_;
  std::shared_ptr<SqliteResultSink> store_sink_;
  WorkerPool* query_pool_ = nullptr;
  int snapshot_interval_ = 0;  // options_.snapshot_interval_frames with a store, else 0
  const std::chrono::steady_clock::time_point start_;
  std::atomic<bool> shutting_down_{false};

  std::mutex reactors_mu_;
  std::condition_variable reactors_cv_;
  std::set<TrackReactor*> reactors_;
};

}  // namespace moana::server

#endif  // MOANA_SERVER_TRACKER_SERVICE_H_
