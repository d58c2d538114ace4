#include "server/tracker_service.h"

#include <optional>
#include <utility>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "core/common/logging.h"
#include "server/status_util.h"
#include "storage/quoted_input.h"

namespace moana::server {

// One Track call. State machine under mu_: at most one of {read, work on the
// pool, write} is in progress, except that a read may complete while the
// worker is still reporting the previous step to the sink (then the worker
// picks the frame up itself). Finish is called exactly once, only when no
// worker task and no write is in progress, so the reactor outlives every
// task that points to it; OnDone deletes it.
class TrackReactor final : public grpc::ServerBidiReactor<v1::TrackRequest, v1::TrackResponse> {
 public:
  TrackReactor(TrackerServiceImpl* service, grpc::CallbackServerContext* context,
               std::string caller_site)
      : service_(service), context_(context), caller_site_(std::move(caller_site)) {
    service_->ReactorStarted(this);
    {
      std::lock_guard<std::mutex> lock(mu_);
      reading_ = true;
    }
    StartRead(&request_);
  }

  // Server shutdown: finishes with UNAVAILABLE once the frame in flight (and
  // one whose read has already completed) is answered; the status message
  // says whether the stream can be resumed (ShutdownStatus).
  void StopForShutdown() {
    std::unique_lock<std::mutex> lock(mu_);
    RequestShutdownFinish(lock);
  }

  void OnReadDone(bool ok) override {
    std::unique_lock<std::mutex> lock(mu_);
    reading_ = false;
    if (finished_) return;
    if (!ok) {
      // The client half-closed (or the call broke): end the call cleanly; the
      // session stays for a resume until CloseStream or the idle timeout.
      RequestFinish(grpc::Status::OK, lock);
      return;
    }
    // A frame already received is still tracked and answered during a
    // shutdown, so that what the client sent before it learnt of the
    // shutdown is not wasted (the final snapshot then covers it). Anything
    // else that is pending finishes the call first.
    if (finish_pending_ && !(shutdown_finish_ && session_ != nullptr)) {
      TryFinish(lock);
      return;
    }
    if (busy_) {
      frame_pending_ = true;
      return;
    }
    busy_ = true;
    lock.unlock();
    SubmitWork();
  }

  void OnWriteDone(bool ok) override {
    std::unique_lock<std::mutex> lock(mu_);
    writing_ = false;
    if (finished_) return;  // ExpireStalledWrite finished the call meanwhile
    if (!ok) {
      RequestFinish(grpc::Status(grpc::StatusCode::CANCELLED, "the reply could not be written"),
                    lock);
      return;
    }
    if (!finish_pending_ && session_ != nullptr &&
        service_->registry_->CloseRequested(*session_)) {
      finish_pending_ = grpc::Status(grpc::StatusCode::ABORTED,
                                     absl::StrCat("stream_id ", storage::QuoteInput(session_->id()), " was closed"));
    }
    if (!finish_pending_ && service_->shutting_down()) {
      RequestShutdownFinish(lock);
      return;
    }
    if (finish_pending_) {
      TryFinish(lock);
      return;
    }
    reading_ = true;
    lock.unlock();
    StartRead(&request_);
  }

  // The reaper: when the reply has waited for the client's flow-control
  // window for longer than `timeout`, detaches the stream and finishes the
  // call with DEADLINE_EXCEEDED (delivered after the reply, if the client
  // ever reads). True when it did. Not while a worker owns the call.
  bool ExpireStalledWrite(std::chrono::steady_clock::time_point now,
                          std::chrono::steady_clock::duration timeout, double timeout_s) {
    std::unique_lock<std::mutex> lock(mu_);
    if (finished_ || !writing_ || busy_ || now - write_started_ < timeout) return false;
    finished_ = true;
    std::string what = "the call";
    std::string resume;
    if (session_ != nullptr) {
      what = absl::StrCat("stream_id ", storage::QuoteInput(session_->id()));
      resume = absl::StrCat("; the stream is detached at frame ", session_->last_frame_index(),
                            ": open it again to resume");
    }
    const grpc::Status status(
        grpc::StatusCode::DEADLINE_EXCEEDED,
        absl::StrCat(what, ": a reply waited more than write_timeout_s ", timeout_s,
                     " s for the client to read it (its flow-control window stayed shut)",
                     resume));
    if (session_ != nullptr) service_->registry_->Detach(session_);
    service_->metrics_->RecordError(absl::StatusCode::kDeadlineExceeded);
    MOANA_LOG(WARNING) << status.error_message();
    lock.unlock();
    Finish(status);
    return true;
  }

  void OnCancel() override {
    std::unique_lock<std::mutex> lock(mu_);
    cancelled_ = true;
    RequestFinish(grpc::Status(grpc::StatusCode::CANCELLED, "call cancelled"), lock);
  }

  void OnDone() override {
    service_->ReactorDone(this);
    Unref();
  }

  // BeginShutdown holds a reference while it stops the reactor, so that
  // OnDone (which may run before Finish returns) cannot delete it under it.
  void Ref() { refs_.fetch_add(1, std::memory_order_relaxed); }
  void Unref() {
    if (refs_.fetch_sub(1, std::memory_order_acq_rel) == 1) delete this;
  }

 private:
  // Queues Work() for the frame just read (busy_ is set). One key per call:
  // the pool serves calls round-robin, one frame per turn (worker_pool.h).
  void SubmitWork() {
    service_->pool_->Submit(reinterpret_cast<uintptr_t>(this), [this] { Work(); });
  }

  // Runs on the pool: one frame, then either back to the pool for a frame
  // read meanwhile, or idle until the next read.
  void Work() {
    grpc::Status fatal;
    StepRecord step;
    bool tracked = false;
    response_.Clear();
    Handle(&fatal, &step, &tracked);
    std::unique_lock<std::mutex> lock(mu_);
    if (!fatal.ok() || cancelled_) {
      if (tracked) {
        // The tracker has advanced: the store must see the step even though
        // the reply cannot be delivered.
        lock.unlock();
        Report(step);
        lock.lock();
      }
      busy_ = false;
      frame_pending_ = false;
      RequestFinish(fatal.ok() ? grpc::Status(grpc::StatusCode::CANCELLED, "call cancelled")
                               : fatal,
                    lock);
      return;
    }
    writing_ = true;
    write_started_ = std::chrono::steady_clock::now();
    lock.unlock();
    StartWrite(&response_);
    // The reply is queued: now the step may go to the sink (blocking is
    // allowed here, never on a reactor thread).
    if (tracked) Report(step);
    lock.lock();
    if (frame_pending_ && (!finish_pending_ || shutdown_finish_)) {
      // A read completed meanwhile: its frame is a task of its own (still
      // busy_), queued behind the other calls' frames. Handling it here
      // let a call whose frames kept coming hold the worker for a run of
      // frames while the other calls waited.
      frame_pending_ = false;
      lock.unlock();
      SubmitWork();
      return;
    }
    frame_pending_ = false;
    busy_ = false;
    TryFinish(lock);
  }

  // Hands a tracked step to the sink, then, when one is due, the tracker's
  // snapshot (after the step: the store orders it after the frame's points).
  // On the worker, while busy_: the tracker is not stepped meanwhile.
  void Report(const StepRecord& step) {
    service_->sink_->OnStep(step);
    std::shared_ptr<StreamSession> session;
    {
      std::lock_guard<std::mutex> lock(mu_);
      session = session_;
    }
    if (session == nullptr || !session->SnapshotDue(service_->snapshot_interval_)) return;
    int64_t last_frame = 0;
    std::string blob = session->Snapshot(&last_frame);
    service_->sink_->OnSnapshot(session->id(), last_frame, std::move(blob));
  }

  // Handles request_, filling response_; a non-OK `fatal` ends the call.
  void Handle(grpc::Status* fatal, StepRecord* step, bool* tracked) {
    std::shared_ptr<StreamSession> session;
    {
      std::lock_guard<std::mutex> lock(mu_);
      session = session_;
    }
    if (session == nullptr) {
      if (!request_.has_open()) {
        *fatal = ToGrpcStatus(absl::InvalidArgumentError(
            "the first message of a Track call must be 'open'"));
        return;
      }
      absl::StatusOr<SessionRegistry::Attached> a =
          service_->registry_->OpenAndAttach(request_.open(), caller_site_);
      if (!a.ok()) {
        // RESOURCE_EXHAUSTED here is max_streams / max_streams_per_site:
        // room comes back when a stream closes, so tell the client when it
        // may try again (client::IsTransientTrackStatus). Before Finish, by
        // the one thread that owns the call now.
        if (absl::IsResourceExhausted(a.status())) {
          context_->AddTrailingMetadata(kRetryAfterMetadata, absl::StrCat(kRetryAfterMs));
        }
        *fatal = ToGrpcStatus(a.status());
        return;
      }
      {
        std::lock_guard<std::mutex> lock(mu_);
        session_ = a->session;
      }
      v1::StreamOpened* opened = response_.mutable_opened();
      opened->set_stream_id(a->session->id());
      opened->set_resumed(a->resumed);
      opened->set_last_frame_index(a->session->last_frame_index());
      opened->set_last_timestamp_us(a->session->last_timestamp_us());
      opened->set_has_camera(a->session->has_camera());
      opened->set_camera_state(a->session->camera_state());
      return;
    }
    if (request_.has_open()) {
      *fatal = ToGrpcStatus(absl::InvalidArgumentError(
          "open: the stream is already open; further messages must be 'frame'"));
      return;
    }
    if (!request_.has_frame()) {
      *fatal = ToGrpcStatus(absl::InvalidArgumentError("message has neither 'open' nor 'frame'"));
      return;
    }
    const v1::Frame& frame = request_.frame();
    v1::FrameResult* result = response_.mutable_frame();
    const auto t0 = std::chrono::steady_clock::now();
    absl::Status st = session->ProcessFrame(frame, result, &step->result);
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (!st.ok()) {
      result->Clear();
      result->set_frame_index(frame.frame_index());
      result->mutable_error()->set_code(static_cast<int>(st.code()));
      result->mutable_error()->set_message(std::string(st.message()));
      service_->metrics_->RecordError(st.code());
    } else {
      service_->metrics_->RecordFrame(seconds, session->last_decode_cpu_s(),
                                      session->last_track_cpu_s(),
                                      session->last_decode_factor() > 1);
      step->stream_id = session->id();
      step->frame_index = frame.frame_index();
      step->timestamp_us = frame.timestamp_us();
      step->self_calibration = session->TakeSelfCalibrationChange();
      step->metric = session->last_step_metric();
      *tracked = true;
    }
    result->set_step_seconds(seconds);
  }

  void RequestFinish(const grpc::Status& status, std::unique_lock<std::mutex>& lock) {
    if (finished_) return;
    if (!finish_pending_) finish_pending_ = status;
    TryFinish(lock);
  }

  // The status itself is made when the call finishes: it names the last
  // frame processed, which the frame in flight may still change.
  void RequestShutdownFinish(std::unique_lock<std::mutex>& lock) {
    if (finished_) return;
    if (!finish_pending_) {
      finish_pending_ = grpc::Status(grpc::StatusCode::UNAVAILABLE, "server is shutting down");
      shutdown_finish_ = true;
    }
    TryFinish(lock);
  }

  // Finishes when nothing but a read is in progress. Unlocks `lock` when it
  // finishes.
  void TryFinish(std::unique_lock<std::mutex>& lock) {
    if (finished_ || !finish_pending_ || busy_ || writing_) return;
    finished_ = true;
    grpc::Status status = *finish_pending_;
    if (shutdown_finish_ && session_ != nullptr) status = service_->ShutdownStatus(*session_);
    if (session_ != nullptr) service_->registry_->Detach(session_);
    if (!status.ok()) {
      service_->metrics_->RecordError(static_cast<absl::StatusCode>(status.error_code()));
    }
    lock.unlock();
    Finish(status);
  }

  // The retry hint of a refused open when the server is full (the client's
  // kRetryAfterMetadata).
  static constexpr char kRetryAfterMetadata[] = "moana-retry-after-ms";
  static constexpr int kRetryAfterMs = 1000;

  TrackerServiceImpl* const service_;
  grpc::CallbackServerContext* const context_;
  const std::string caller_site_;
  v1::TrackRequest request_;
  v1::TrackResponse response_;

  std::mutex mu_;
  std::shared_ptr<StreamSession> session_;
  bool reading_ = false;
  bool writing_ = false;
  std::chrono::steady_clock::time_point write_started_;  // of the write in progress
  bool busy_ = false;           // a pool task owns request_/response_
  bool frame_pending_ = false;  // a read completed while busy_
  bool cancelled_ = false;
  bool finished_ = false;
  bool shutdown_finish_ = false;  // finish_pending_ is the server's shutdown
  std::optional<grpc::Status> finish_pending_;
  std::atomic<int> refs_{1};
};

namespace {

// Answers a Track call that failed authentication.
class RejectedTrack final : public grpc::ServerBidiReactor<v1::TrackRequest, v1::TrackResponse> {
 public:
  explicit RejectedTrack(const grpc::Status& status) { Finish(status); }
  void OnDone() override { delete this; }
};

}  // namespace

TrackerServiceImpl::TrackerServiceImpl(const ServerOptions& options, SessionRegistry* registry,
                                       WorkerPool* pool, Metrics* metrics,
                                       std::shared_ptr<ResultSink> sink)
    : options_(options),
      registry_(registry),
      pool_(pool),
      metrics_(metrics),
      sink_(std::move(sink)),
      start_(std::chrono::steady_clock::now()) {}

absl::StatusOr<std::string> TrackerServiceImpl::Authenticate(
    const grpc::CallbackServerContext& context) const {
  if (options_.tokens.empty()) return std::string();
  const auto& md = context.client_metadata();
  auto it = md.find("authorization");
  if (it == md.end()) {
    return absl::UnauthenticatedError("metadata 'authorization: Bearer <token>' is missing");
  }
  const std::string value(it->second.data(), it->second.size());
  constexpr absl::string_view kBearer = "Bearer ";
  if (!absl::StartsWith(value, kBearer)) {
    return absl::UnauthenticatedError("metadata 'authorization' must be 'Bearer <token>'");
  }
  auto token = options_.tokens.find(value.substr(kBearer.size()));
  if (token == options_.tokens.end()) {
    return absl::UnauthenticatedError("metadata 'authorization': unknown token");
  }
  return token->second;
}

grpc::ServerBidiReactor<v1::TrackRequest, v1::TrackResponse>* TrackerServiceImpl::Track(
    grpc::CallbackServerContext* context) {
  absl::StatusOr<std::string> site = Authenticate(*context);
  if (!site.ok()) {
    metrics_->RecordError(site.status().code());
    return new RejectedTrack(ToGrpcStatus(site.status()));
  }
  if (shutting_down()) {
    metrics_->RecordError(absl::StatusCode::kUnavailable);
    return new RejectedTrack(
        grpc::Status(grpc::StatusCode::UNAVAILABLE, "server is shutting down"));
  }
  return new TrackReactor(this, context, *std::move(site));
}

grpc::ServerUnaryReactor* TrackerServiceImpl::FinishUnary(grpc::CallbackServerContext* context,
                                                          const absl::Status& status) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  if (!status.ok()) metrics_->RecordError(status.code());
  reactor->Finish(ToGrpcStatus(status));
  return reactor;
}

grpc::ServerUnaryReactor* TrackerServiceImpl::ListStreams(grpc::CallbackServerContext* context,
                                                          const v1::ListStreamsRequest*,
                                                          v1::ListStreamsResponse* response) {
  absl::StatusOr<std::string> site = Authenticate(*context);
  if (!site.ok()) return FinishUnary(context, site.status());
  for (v1::StreamInfo& info : registry_->List(*site)) *response->add_streams() = std::move(info);
  return FinishUnary(context, absl::OkStatus());
}

grpc::ServerUnaryReactor* TrackerServiceImpl::DescribeStream(
    grpc::CallbackServerContext* context, const v1::DescribeStreamRequest* request,
    v1::StreamInfo* response) {
  absl::StatusOr<std::string> site = Authenticate(*context);
  if (!site.ok()) return FinishUnary(context, site.status());
  absl::StatusOr<v1::StreamInfo> info = registry_->Describe(request->stream_id(), *site);
  if (info.ok()) *response = *std::move(info);
  return FinishUnary(context, info.status());
}

grpc::ServerUnaryReactor* TrackerServiceImpl::CloseStream(grpc::CallbackServerContext* context,
                                                          const v1::CloseStreamRequest* request,
                                                          v1::CloseStreamResponse* response) {
  absl::StatusOr<std::string> site = Authenticate(*context);
  if (!site.ok()) return FinishUnary(context, site.status());
  absl::StatusOr<v1::StreamInfo> info = registry_->Close(request->stream_id(), *site);
  if (info.ok()) *response->mutable_stream() = *std::move(info);
  return FinishUnary(context, info.status());
}

grpc::ServerUnaryReactor* TrackerServiceImpl::GetServerStatus(
    grpc::CallbackServerContext* context, const v1::GetServerStatusRequest*,
    v1::ServerStatus* response) {
  absl::StatusOr<std::string> site = Authenticate(*context);
  if (!site.ok()) return FinishUnary(context, site.status());
  response->set_site(options_.site);
  response->set_version("moana 0.1.0");
  response->set_uptime_seconds(std::chrono::duration_cast<std::chrono::seconds>(
                                   std::chrono::steady_clock::now() - start_)
                                   .count());
  response->set_open_streams(registry_->open_count());
  response->set_attached_streams(registry_->attached_count());
  response->set_max_streams(options_.max_streams);
  response->set_max_frame_bytes(options_.max_frame_bytes);
  response->set_max_detections(options_.max_detections);
  response->set_worker_threads(pool_->threads());
  response->set_frames_total(metrics_->frames_total());
  response->set_shutting_down(shutting_down());
  if (store_ != nullptr) FillStoreStatus(response->mutable_store());
  return FinishUnary(context, absl::OkStatus());
}

grpc::ServerUnaryReactor* TrackerServiceImpl::GetMetrics(grpc::CallbackServerContext* context,
                                                         const v1::GetMetricsRequest*,
                                                         v1::GetMetricsResponse* response) {
  absl::StatusOr<std::string> site = Authenticate(*context);
  if (!site.ok()) return FinishUnary(context, site.status());
  response->set_prometheus_text(RenderMetrics());
  return FinishUnary(context, absl::OkStatus());
}

std::string TrackerServiceImpl::RenderMetrics() const {
  std::string page = metrics_->RenderPrometheus(registry_->open_count(), registry_->attached_count());
  if (store_ != nullptr) {
    v1::StoreStatus st;
    FillStoreStatus(&st);
    auto add = [&page](const char* name, const char* type, const char* help, int64_t value) {
      absl::StrAppend(&page, "# HELP moana_store_", name, " ", help, "\n# TYPE moana_store_",
                      name, " ", type, "\nmoana_store_", name, " ", value, "\n");
    };
    add("queued_points", "gauge", "Points waiting in the database writer's queue.",
        st.queued_points());
    add("queued_bytes", "gauge",
        "Approximate bytes of the writes waiting in the database writer's queue.",
        st.queued_bytes());
    add("queued_bytes_limit", "gauge",
        "The limit on those bytes (--db-max-queue-mb); writes beyond it are refused.",
        st.max_queued_bytes());
    add("committed_points_total", "counter", "Points committed to the database.",
        st.committed_points());
    add("failed_points_total", "counter", "Queued points whose batch could not be committed.",
        st.failed_points());
    add("rejected_full_total", "counter", "Writes refused because the queue was full.",
        st.rejected_full());
    add("sink_write_errors_total", "counter", "Writes the server could not queue.",
        st.sink_write_errors());
    add("sink_dropped_points_total", "counter", "Points in writes the server could not queue.",
        st.sink_dropped_points());
    add("writer_up", "gauge", "1 while the database writer accepts writes.",
        st.writer_status().empty() ? 1 : 0);
  }
  return page;
}

void TrackerServiceImpl::BeginShutdown() {
  shutting_down_.store(true);
  registry_->SetShuttingDown();
  std::vector<TrackReactor*> live;
  {
    std::lock_guard<std::mutex> lock(reactors_mu_);
    for (TrackReactor* r : reactors_) {
      r->Ref();
      live.push_back(r);
    }
  }
  for (TrackReactor* r : live) {
    r->StopForShutdown();
    r->Unref();
  }
}

bool TrackerServiceImpl::KeepsStreamsOnShutdown() const {
  return store_ != nullptr && !options_.close_streams_on_shutdown;
}

grpc::Status TrackerServiceImpl::ShutdownStatus(const StreamSession& session) const {
  const int64_t last = session.last_frame_index();
  if (KeepsStreamsOnShutdown()) {
    return grpc::Status(
        grpc::StatusCode::UNAVAILABLE,
        absl::StrCat("server is shutting down for a restart: stream_id ", storage::QuoteInput(session.id()),
                     " is kept at frame ", last,
                     " and can be resumed: open it again with the same stream_id (and the same "
                     "options) once the server is back, and send the frames after ",
                     last));
  }
  return grpc::Status(
      grpc::StatusCode::UNAVAILABLE,
      absl::StrCat("server is shutting down: stream_id ", storage::QuoteInput(session.id()), " is closed at frame ",
                   last,
                   store_ == nullptr ? " (the server has no database to keep it across a restart)"
                                     : " (close_streams_on_shutdown)",
                   "; opening it again starts a new stream"));
}

int TrackerServiceImpl::ExpireStalledWrites() {
  if (!(options_.write_timeout_s > 0)) return 0;
  const auto timeout = std::chrono::duration_cast<std::chrono::steady_clock::duration>(
      std::chrono::duration<double>(options_.write_timeout_s));
  const auto now = std::chrono::steady_clock::now();
  std::vector<TrackReactor*> live;
  {
    std::lock_guard<std::mutex> lock(reactors_mu_);
    for (TrackReactor* r : reactors_) {
      r->Ref();  // as in BeginShutdown: OnDone cannot delete it under us
      live.push_back(r);
    }
  }
  int expired = 0;
  for (TrackReactor* r : live) {
    expired += r->ExpireStalledWrite(now, timeout, options_.write_timeout_s) ? 1 : 0;
    r->Unref();
  }
  return expired;
}

bool TrackerServiceImpl::WaitForReactors(std::chrono::milliseconds timeout) {
  std::unique_lock<std::mutex> lock(reactors_mu_);
  return reactors_cv_.wait_for(lock, timeout, [this] { return reactors_.empty(); });
}

void TrackerServiceImpl::ReactorStarted(TrackReactor* r) {
  std::lock_guard<std::mutex> lock(reactors_mu_);
  reactors_.insert(r);
}

void TrackerServiceImpl::ReactorDone(TrackReactor* r) {
  std::lock_guard<std::mutex> lock(reactors_mu_);
  reactors_.erase(r);
  reactors_cv_.notify_all();
}

}  // namespace moana::server
