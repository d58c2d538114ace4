#include "server/moana_server.h"

#include <algorithm>
#include <chrono>

#include "absl/strings/str_cat.h"
#include "core/common/file_io.h"
#include "core/common/logging.h"
#include "grpcpp/ext/proto_server_reflection_plugin.h"
#include "grpcpp/health_check_service_interface.h"
#include "grpcpp/security/server_credentials.h"
#include "grpcpp/server_builder.h"
#include "server/update_publisher.h"
#include "storage/sqlite_track_store.h"

namespace moana::server {

MoanaServer::MoanaServer(const ServerOptions& options) : options_(options) {}

absl::StatusOr<std::unique_ptr<MoanaServer>> MoanaServer::Start(const ServerOptions& options,
                                                               std::shared_ptr<ResultSink> sink) {
  return Start(options, std::move(sink), nullptr);
}

absl::StatusOr<std::unique_ptr<MoanaServer>> MoanaServer::Start(
    const ServerOptions& options, std::shared_ptr<ResultSink> sink,
    std::shared_ptr<storage::TrackStore> store) {
  if (sink == nullptr) return absl::InvalidArgumentError("MoanaServer::Start: sink is null");
  std::unique_ptr<MoanaServer> s(new MoanaServer(options));
  s->sink_ = std::move(sink);
  s->store_sink_ = std::dynamic_pointer_cast<SqliteResultSink>(s->sink_);
  s->store_ = std::move(store);
  return StartImpl(std::move(s));
}

absl::StatusOr<std::unique_ptr<MoanaServer>> MoanaServer::Start(const ServerOptions& options) {
  absl::Status st = options.Validate();
  if (!st.ok()) return st;
  std::unique_ptr<MoanaServer> s(new MoanaServer(options));
  if (options.db_path.empty()) {
    s->sink_ = std::make_shared<NullResultSink>();
    return StartImpl(std::move(s));
  }
  storage::SqliteTrackStoreOptions so;
  so.path = options.db_path;
  so.enqueue_wait = absl::ZeroDuration();  // the sink runs on worker threads: never wait
  so.query_time_limit = absl::Seconds(options.db_query_time_limit_s);
  so.query_time_limit_name = "--db-query-time-limit / db_query_time_limit_s";
  so.max_queue_bytes = options.db_max_queue_mb << 20;
  absl::StatusOr<std::unique_ptr<storage::SqliteTrackStore>> db =
      storage::SqliteTrackStore::Open(so);
  if (!db.ok()) return db.status();
  s->store_ = std::shared_ptr<storage::TrackStore>(*std::move(db));
  s->owns_store_ = true;
  s->store_sink_ = std::make_shared<SqliteResultSink>(
      s->store_, &s->metrics_,
      absl::Seconds(std::max(1.0, options.shutdown_deadline_s + 5)));
  s->sink_ = s->store_sink_;
  absl::StatusOr<std::unique_ptr<MoanaServer>> started = StartImpl(std::move(s));
  // On failure the store is closed by its destructor (nothing was written).
  return started;
}

absl::StatusOr<std::unique_ptr<MoanaServer>> MoanaServer::StartImpl(
    std::unique_ptr<MoanaServer> s) {
  const ServerOptions& options = s->options_;
  absl::Status st = options.Validate();
  if (!st.ok()) return st;

  std::shared_ptr<grpc::ServerCredentials> creds = grpc::InsecureServerCredentials();
  if (!options.tls_cert_file.empty()) {
    grpc::SslServerCredentialsOptions ssl(
        options.tls_client_ca_file.empty()
            ? GRPC_SSL_DONT_REQUEST_CLIENT_CERTIFICATE
            : (options.tls_require_client_cert
                   ? GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY
                   : GRPC_SSL_REQUEST_CLIENT_CERTIFICATE_AND_VERIFY));
    absl::StatusOr<std::string> cert = common::ReadFile(options.tls_cert_file);
    if (!cert.ok()) return cert.status();
    absl::StatusOr<std::string> key = common::ReadFile(options.tls_key_file);
    if (!key.ok()) return key.status();
    ssl.pem_key_cert_pairs.push_back({*key, *cert});
    if (!options.tls_client_ca_file.empty()) {
      absl::StatusOr<std::string> ca = common::ReadFile(options.tls_client_ca_file);
      if (!ca.ok()) return ca.status();
      ssl.pem_root_certs = *ca;
    }
    creds = grpc::SslServerCredentials(ssl);
  }

  const bool null_sink = dynamic_cast<NullResultSink*>(s->sink_.get()) != nullptr;
  if (options.HttpEnabled()) {
    s->hub_ = std::make_unique<http::UpdateHub>(options.live_buffer_updates);
    s->sink_ = std::make_shared<UpdatePublisher>(s->sink_, s->hub_.get());
  }
  s->pool_ = std::make_unique<WorkerPool>(options.ResolvedWorkerThreads());
  if (s->store_ != nullptr) s->query_pool_ = std::make_unique<WorkerPool>(2);
  WorkerPool* pool = s->pool_.get();
  s->registry_ = std::make_unique<SessionRegistry>(
      options, s->sink_, &s->metrics_,
      [pool](std::function<void()> task) { pool->Submit(std::move(task)); }, s->store_);
  s->service_ = std::make_unique<TrackerServiceImpl>(options, s->registry_.get(), pool,
                                                     &s->metrics_, s->sink_);
  s->service_->SetStore(s->store_, options.db_path, s->store_sink_, s->query_pool_.get());

  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(options.listen_address, creds, &s->port_);
  builder.RegisterService(s->service_.get());
  // Above max_frame_bytes, so an oversized image gets its own per-frame
  // RESOURCE_EXHAUSTED instead of gRPC ending the whole call.
  const int64_t max_message = options.max_frame_bytes + (4 << 20) +
                              int64_t{options.max_detections} * 128;
  builder.SetMaxReceiveMessageSize(static_cast<int>(std::min<int64_t>(max_message, INT32_MAX)));
  // A fixed receive window per call bounds what a client that does not read
  // its replies (so whose next frames are not read either) can make the
  // server buffer: BDP probing would grow it to megabytes per stream.
  builder.AddChannelArgument(GRPC_ARG_HTTP2_BDP_PROBE, 0);
  // No SO_REUSEPORT (gRPC's default): a second server started on the same
  // address by mistake must fail to listen, not silently take half of the
  // new connections (with its own sessions, maybe its own database).
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  builder.AddChannelArgument(GRPC_ARG_HTTP2_STREAM_LOOKAHEAD_BYTES, options.stream_window_bytes);
  s->server_ = builder.BuildAndStart();
  if (s->server_ == nullptr || s->port_ == 0) {
    s->pool_->Stop();
    if (s->query_pool_) s->query_pool_->Stop();
    return absl::UnavailableError(
        absl::StrCat("listen_address ", options.listen_address, ": cannot listen"));
  }
  if (options.metrics_port >= 0) {
    TrackerServiceImpl* service = s->service_.get();
    absl::StatusOr<std::unique_ptr<MetricsHttpServer>> http = MetricsHttpServer::Start(
        options.metrics_address, options.metrics_port, [service] { return service->RenderMetrics(); });
    if (!http.ok()) {
      s->server_->Shutdown(std::chrono::system_clock::now());
      s->pool_->Stop();
      if (s->query_pool_) s->query_pool_->Stop();
      return http.status();
    }
    s->http_ = *std::move(http);
  }
  if (options.HttpEnabled()) {
    http::HttpServerOptions web;
    const size_t colon = options.http_listen_address.rfind(':');
    web.host = options.http_listen_address.substr(0, colon);
    web.port = std::stoi(options.http_listen_address.substr(colon + 1));  // Validate checked it
    web.threads = options.http_threads;
    web.web_root = options.web_root;
    web.tokens = options.tokens;  // the gRPC tokens: one credential per site for both
    web.cors_origins = options.http_cors_origins;
    web.api.site = options.site;
    web.api.max_streaming_clients = options.http_max_live_clients;
    TrackerServiceImpl* service = s->service_.get();
    absl::StatusOr<std::unique_ptr<http::HttpServer>> started = http::HttpServer::Start(
        web, s->store_.get(), s->hub_.get(), [service] { return service->RenderMetrics(); });
    if (!started.ok()) {
      s->server_->Shutdown(std::chrono::system_clock::now());
      s->pool_->Stop();
      if (s->query_pool_) s->query_pool_->Stop();
      if (s->http_) s->http_->Stop();
      return started.status();
    }
    s->web_ = *std::move(started);
  }
  s->reaper_ = std::thread([raw = s.get()] { raw->ReapLoop(); });
  s->started_ = true;
  MOANA_LOG(INFO) << "moana-server: site " << options.site << " listening on "
                  << options.listen_address << " (port " << s->port_ << "), "
                  << s->pool_->threads() << " worker threads"
                  << (options.tls_cert_file.empty() ? "" : ", TLS")
                  << (options.tokens.empty() ? "" : ", token auth");
  if (s->web_) {
    MOANA_LOG(INFO) << "moana-server: web API and viewer on http://"
                    << options.http_listen_address.substr(0, options.http_listen_address.rfind(':'))
                    << ":" << s->web_->port() << "/ (" << options.http_threads << " threads)";
  }
  if (s->store_ == nullptr) {
    MOANA_LOG(INFO) << "moana-server: no trajectory database (--db / db_path): "
                    << (null_sink ? "results are not kept (NullResultSink) and " : "")
                    << "the query RPCs answer FAILED_PRECONDITION";
  } else {
    MOANA_LOG(INFO) << "moana-server: trajectory database "
                    << (options.db_path.empty() ? std::string("(given by the caller)")
                                                : options.db_path)
                    << (options.snapshot_interval_frames > 0
                            ? absl::StrCat(", tracker snapshots every ",
                                           options.snapshot_interval_frames, " frames")
                            : std::string(", no tracker snapshots"));
  }
  return s;
}

MoanaServer::~MoanaServer() { Shutdown(); }

int MoanaServer::metrics_port() const { return http_ ? http_->port() : -1; }

void MoanaServer::ReapLoop() {
  // A quarter of the shortest delay the reaper acts on.
  double shortest_s = options_.idle_timeout_s;
  if (options_.detached_release_s > 0) shortest_s = std::min(shortest_s, options_.detached_release_s);
  if (options_.write_timeout_s > 0) shortest_s = std::min(shortest_s, options_.write_timeout_s);
  const auto period = std::chrono::duration_cast<std::chrono::milliseconds>(
      std::chrono::duration<double>(std::clamp(shortest_s / 4, 0.02, 1.0)));
  std::unique_lock<std::mutex> lock(mu_);
  while (!stopping_) {
    cv_.wait_for(lock, period);
    if (stopping_) break;
    lock.unlock();
    // First: a stream detached from a deaf client may then be released.
    service_->ExpireStalledWrites();
    registry_->CloseIdle();
    lock.lock();
  }
}

void MoanaServer::Shutdown() {
  if (!started_) return;  // Start failed half-way: members clean up themselves
  {
    std::unique_lock<std::mutex> lock(mu_);
    if (stopping_) {
      cv_.wait(lock, [this] { return stopped_; });
      return;
    }
    stopping_ = true;
  }
  cv_.notify_all();
  reaper_.join();
  MOANA_LOG(INFO) << "moana-server: shutting down";
  if (grpc::HealthCheckServiceInterface* health = server_->GetHealthCheckService()) {
    health->SetServingStatus(false);
  }
  service_->BeginShutdown();
  const auto deadline =
      std::chrono::system_clock::now() +
      std::chrono::duration_cast<std::chrono::system_clock::duration>(
          std::chrono::duration<double>(options_.shutdown_deadline_s));
  server_->Shutdown(deadline);
  if (!service_->WaitForReactors(std::chrono::milliseconds(
          static_cast<int64_t>(options_.shutdown_deadline_s * 1000) + 2000))) {
    MOANA_LOG(WARNING) << "moana-server: Track calls still running after the deadline";
  }
  server_->Wait();
  if (query_pool_) query_pool_->Stop();  // every query call has finished
  // The workers first: once they have stopped no tracker is being stepped
  // and every step has reached the sink, so a final snapshot is taken
  // between frames and ordered after the points it covers. Closes queued by
  // CloseStream run now too (a stream its client closed stays closed).
  pool_->Stop();
  if (service_->KeepsStreamsOnShutdown()) {
    const int kept = registry_->open_count();
    const int snapshots = registry_->KeepAllForResume();
    MOANA_LOG(INFO) << "moana-server: " << kept << " open streams kept for a resume after the "
                    << "restart (" << snapshots << " final snapshots)";
  } else {
    registry_->CloseAllDetached("server shutdown");
  }
  absl::Status st = sink_->Flush();
  if (!st.ok()) MOANA_LOG(ERROR) << "moana-server: flushing the result sink: " << st.message();
  // The web API reads the store, so it stops before the store closes; the
  // hub first, so that open SSE responses end now instead of at their next
  // heartbeat (each holds an HTTP worker that stop() joins).
  if (hub_) hub_->Close();
  if (web_) web_->Stop();
  if (owns_store_) {
    st = store_->Close(absl::Now() + absl::Seconds(std::max(1.0, options_.shutdown_deadline_s)));
    if (!st.ok()) {
      MOANA_LOG(ERROR) << "moana-server: closing the trajectory database " << options_.db_path
                       << ": " << st.message();
    } else {
      MOANA_LOG(INFO) << "moana-server: trajectory database " << options_.db_path << " closed";
    }
  }
  if (http_) http_->Stop();
  MOANA_LOG(INFO) << "moana-server: stopped after " << metrics_.frames_total() << " frames";
  {
    std::lock_guard<std::mutex> lock(mu_);
    stopped_ = true;
  }
  cv_.notify_all();
}

void MoanaServer::Wait() {
  std::unique_lock<std::mutex> lock(mu_);
  cv_.wait(lock, [this] { return stopped_; });
}

}  // namespace moana::server
