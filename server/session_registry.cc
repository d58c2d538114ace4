// The set of live stream sessions, their quotas and idle policy (see
// session_registry.h).
#include "server/session_registry.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "core/common/logging.h"
#include "core/common/status_macros.h"
#include "storage/quoted_input.h"

namespace moana::server {

SessionRegistry::SessionRegistry(const ServerOptions& options, std::shared_ptr<ResultSink> sink,
                                 Metrics* metrics,
                                 std::function<void(std::function<void()>)> run_async,
                                 std::shared_ptr<storage::TrackStore> store)
    : options_(options),
      sink_(std::move(sink)),
      metrics_(metrics),
      run_async_(std::move(run_async)),
      stored_(std::move(store)) {}

// ------------------------------------------------------------------ opening

bool SessionRegistry::ClosedInStore(const std::string& stream_id) const {
  std::lock_guard<std::mutex> lock(mu_);
  return closed_in_store_.count(stream_id) > 0;
}

absl::StatusOr<std::optional<ResumePoint>> SessionRegistry::FindResumePoint(
    const StreamRecord& record, const std::string& caller_site) {
  MOANA_ASSIGN_OR_RETURN(std::optional<storage::StreamInfo> stored,
                         stored_.FindOpen(record.stream_id));
  if (!stored.has_value()) return std::nullopt;  // starts fresh
  // Closed by CloseStored: the store's close may not be committed yet.
  if (ClosedInStore(record.stream_id)) return std::nullopt;
  return stored_.ResumePointFor(*stored, record, caller_site);
}

absl::StatusOr<std::shared_ptr<StreamSession>> SessionRegistry::NewSession(
    const v1::OpenStream& open, const std::string& site, const std::string& caller_site,
    bool* restored) {
  MOANA_ASSIGN_OR_RETURN(
      StreamRecord record,
      StreamRecordFromOpen(open, site, options_.tracker_defaults, options_.max_frame_pixels,
                           /*export_galleries=*/stored_.has_store()));
  std::shared_ptr<const core::Camera> camera;
  if (!open.calibration().empty()) {
    MOANA_ASSIGN_OR_RETURN(camera, ParseCalibrationText(open.calibration()));
  }
  record.opened_unix_us = NowUnixMicros();
  MOANA_ASSIGN_OR_RETURN(std::optional<ResumePoint> resume,
                         FindResumePoint(record, caller_site));
  // The tracker is built once: restored from the snapshot, or else created.
  std::unique_ptr<core::Tracker> tracker;
  if (resume.has_value()) {
    MOANA_ASSIGN_OR_RETURN(tracker, StoredStreams::Restore(record, camera, *resume));
    record.opened_unix_us = resume->opened_unix_us;
  } else {
    absl::StatusOr<std::unique_ptr<core::Tracker>> created =
        core::Tracker::Create(record.options, camera);
    if (!created.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("open.options: ", created.status().message()));
    }
    tracker = *std::move(created);
  }
  const core::SelfCalibrationStatus self_calibration = tracker->self_calibration();
  if (self_calibration.state != core::SelfCalibrationState::kOff) {
    record.self_calibration = core::SelfCalibrationText(self_calibration);
  }
  auto session = std::make_shared<StreamSession>(
      record, std::move(tracker), camera != nullptr, options_.max_frame_bytes,
      options_.max_detections, options_.max_frame_pixels, options_.reduced_decode,
      options_.reduced_decode_min_ratio);
  const int64_t restored_frame = resume.has_value() ? resume->last_frame_index : 0;
  session->last_frame_index_ = restored_frame;
  // The stored snapshot already covers everything up to it.
  session->last_snapshot_frame_ = restored_frame;
  *restored = resume.has_value();
  return session;
}

absl::StatusOr<SessionRegistry::Attached> SessionRegistry::ResumeLocked(
    const std::shared_ptr<StreamSession>& s, const std::string& caller_site) {
  MOANA_RETURN_IF_ERROR(CheckStreamSite(s->id(), s->site(), caller_site));
  if (s->attached_) {
    return absl::AbortedError(absl::StrCat("stream_id ", storage::QuoteInput(s->id()),
                                           " is attached to another Track call"));
  }
  if (s->close_requested_) {
    return absl::AbortedError(
        absl::StrCat("stream_id ", storage::QuoteInput(s->id()), " is being closed"));
  }
  s->attached_ = true;
  return Attached{s, true};
}

void SessionRegistry::WaitWhileReleasingLocked(std::unique_lock<std::mutex>& lock,
                                               const std::string& stream_id) {
  released_cv_.wait(lock, [&] {
    auto r = sessions_.find(stream_id);
    return r == sessions_.end() || !r->second->releasing_;
  });
}

absl::StatusOr<SessionRegistry::Attached> SessionRegistry::OpenAndAttach(
    const v1::OpenStream& open, const std::string& caller_site) {
  MOANA_RETURN_IF_ERROR(CheckStreamId(open.stream_id(), "open.stream_id"));
  MOANA_ASSIGN_OR_RETURN(const std::string site,
                         ResolveOpenSite(open.site(), caller_site, options_.site));
  {
    std::unique_lock<std::mutex> lock(mu_);
    if (shutting_down_) return absl::UnavailableError("server is shutting down");
    // A session being released is restored from the store once it is there.
    WaitWhileReleasingLocked(lock, open.stream_id());
    auto it = sessions_.find(open.stream_id());
    if (it != sessions_.end()) return ResumeLocked(it->second, caller_site);
    MOANA_RETURN_IF_ERROR(CheckRoomLocked(site));
  }
  // A new session: validate and build it outside the lock.
  bool is_restored = false;
  MOANA_ASSIGN_OR_RETURN(std::shared_ptr<StreamSession> session,
                         NewSession(open, site, caller_site, &is_restored));
  {
    std::unique_lock<std::mutex> lock(mu_);
    if (shutting_down_) return absl::UnavailableError("server is shutting down");
    auto it = sessions_.find(open.stream_id());
    if (it != sessions_.end() && it->second->releasing_) {
      // Lost a race with a release: what was built above may predate the
      // release's snapshot. Start again once it is stored.
      lock.unlock();
      return OpenAndAttach(open, caller_site);
    }
    if (it != sessions_.end()) return ResumeLocked(it->second, caller_site);  // lost a race
    MOANA_RETURN_IF_ERROR(CheckRoomLocked(site));
    session->attached_ = true;
    sessions_[open.stream_id()] = session;
    released_.erase(open.stream_id());
    // Its OnStreamOpened re-opens it in the store, after any queued close.
    closed_in_store_.erase(open.stream_id());
  }
  metrics_->RecordStreamOpened();
  // Before any OnStep of this stream: the caller processes frames only after
  // this returns.
  sink_->OnStreamOpened(session->record());
  return Attached{session, is_restored};
}

// ------------------------------------------------- detaching, closing, idle

void SessionRegistry::Detach(const std::shared_ptr<StreamSession>& session) {
  std::string reason;
  {
    std::lock_guard<std::mutex> lock(mu_);
    session->attached_ = false;
    session->detached_at_ = Clock::now();
    if (!session->close_requested_ || session->closed_) return;
    session->closed_ = true;
    reason = session->close_reason_;
    sessions_.erase(session->id());
  }
  run_async_([this, session, reason] { CloseNow(session, reason); });
}

bool SessionRegistry::CloseRequested(const StreamSession& session) const {
  std::lock_guard<std::mutex> lock(mu_);
  return session.close_requested_;
}

absl::StatusOr<v1::StreamInfo> SessionRegistry::Describe(const std::string& stream_id,
                                                         const std::string& caller_site) const {
  MOANA_RETURN_IF_ERROR(CheckStreamId(stream_id, "stream_id"));
  std::shared_ptr<StreamSession> s;
  bool attached;
  Clock::time_point detached_at;
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = sessions_.find(stream_id);
    if (it == sessions_.end()) return UnknownStreamError(stream_id);
    s = it->second;
    attached = s->attached_;
    detached_at = s->detached_at_;
  }
  MOANA_RETURN_IF_ERROR(CheckStreamSite(s->id(), s->site(), caller_site));
  v1::StreamInfo info = s->Info();
  info.set_attached(attached);
  if (!attached) {
    info.set_idle_seconds(
        std::chrono::duration_cast<std::chrono::seconds>(Clock::now() - detached_at).count());
  }
  return info;
}

absl::StatusOr<v1::StreamInfo> SessionRegistry::CloseStored(const std::string& stream_id,
                                                            const std::string& caller_site) {
  if (!stored_.has_store()) return UnknownStreamError(stream_id);
  if (ClosedInStore(stream_id)) return UnknownStreamError(stream_id);  // closed a moment ago
  // Not stored, or closed before: nothing to resume.
  MOANA_ASSIGN_OR_RETURN(std::optional<storage::StreamInfo> stored, stored_.FindOpen(stream_id));
  if (!stored.has_value()) return UnknownStreamError(stream_id);
  MOANA_RETURN_IF_ERROR(CheckStreamSite(stream_id, stored->site, caller_site));
  absl::StatusOr<storage::Ticket> t;
  {
    // Under the lock (the store only queues the write): a Track call that
    // restores the stream either did so before (its session is closed
    // instead) or queues its re-open after this close.
    std::lock_guard<std::mutex> lock(mu_);
    if (sessions_.count(stream_id) > 0) return absl::AbortedError("a session appeared");
    t = stored_.Close(stream_id);
    released_.erase(stream_id);
    // The store's reads see the close only once it is committed; until then
    // a re-open must still start fresh.
    if (t.ok()) closed_in_store_.insert(stream_id);
  }
  if (!t.ok()) {
    return absl::UnavailableError(absl::StrCat("stream_id ", storage::QuoteInput(stream_id),
                                               ": storing its close: ", t.status().message()));
  }
  MOANA_LOG(INFO) << "stream " << stream_id
                  << " closed (CloseStream) while kept in the store for a resume";
  return StreamInfoFromStored(*stored);
}

absl::StatusOr<v1::StreamInfo> SessionRegistry::Close(const std::string& stream_id,
                                                      const std::string& caller_site) {
  absl::StatusOr<v1::StreamInfo> info = Describe(stream_id, caller_site);
  if (absl::IsNotFound(info.status())) {
    info = CloseStored(stream_id, caller_site);
    // Lost a race with a Track call restoring it: close that session.
    if (absl::IsAborted(info.status())) info = Describe(stream_id, caller_site);
    else return info;
  }
  if (!info.ok()) return info;
  std::shared_ptr<StreamSession> to_close;
  {
    std::unique_lock<std::mutex> lock(mu_);
    auto it = sessions_.find(stream_id);
    if (it == sessions_.end()) return UnknownStreamError(stream_id);
    if (it->second->releasing_) {
      // The reaper is storing it: once it is released, close it in the store.
      released_cv_.wait(lock, [&] {
        auto r = sessions_.find(stream_id);
        return r == sessions_.end() || !r->second->releasing_;
      });
      lock.unlock();
      return Close(stream_id, caller_site);
    }
    std::shared_ptr<StreamSession> s = it->second;
    s->close_requested_ = true;
    s->close_reason_ = "CloseStream";
    if (!s->attached_) {
      s->closed_ = true;
      sessions_.erase(it);
      to_close = s;
    }
  }
  if (to_close) run_async_([this, to_close] { CloseNow(to_close, "CloseStream"); });
  return info;
}

std::vector<v1::StreamInfo> SessionRegistry::List(const std::string& caller_site) const {
  std::vector<std::string> ids;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (const auto& [id, s] : sessions_) {
      if (caller_site.empty() || s->site() == caller_site) ids.push_back(id);
    }
  }
  std::vector<v1::StreamInfo> out;
  for (const std::string& id : ids) {
    absl::StatusOr<v1::StreamInfo> info = Describe(id, caller_site);
    if (info.ok()) out.push_back(*std::move(info));  // may have closed meanwhile
  }
  return out;
}

int SessionRegistry::CloseIdle() {
  std::vector<std::shared_ptr<StreamSession>> idle, to_release;
  const auto now = Clock::now();
  const auto timeout = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double>(options_.idle_timeout_s));
  // Only with a store: without one the session is the stream's only copy.
  const bool release = stored_.has_store() && options_.detached_release_s > 0;
  const auto release_after = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double>(options_.detached_release_s));
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto it = sessions_.begin(); it != sessions_.end();) {
      StreamSession& s = *it->second;
      const bool detached = !s.attached_ && !s.closed_ && !s.releasing_;
      if (detached && now - s.detached_at_ >= timeout) {
        s.closed_ = true;
        idle.push_back(it->second);
        it = sessions_.erase(it);
        continue;
      }
      if (release && detached && !s.close_requested_ && now - s.detached_at_ >= release_after) {
        s.releasing_ = true;
        to_release.push_back(it->second);
      }
      ++it;
    }
  }
  for (const auto& s : idle) CloseNow(s, "idle timeout");
  for (const auto& s : to_release) Release(s);
  int closed = static_cast<int>(idle.size());
  if (stored_.has_store()) closed += CloseReleasedIdle(now - timeout);
  return closed;
}

void SessionRegistry::Release(const std::shared_ptr<StreamSession>& session) {
  int64_t last = 0;
  SnapshotIfBehind(*session, &last);
  // Committed before the session leaves memory, so that a re-open restores
  // exactly this state.
  const absl::Status flushed = sink_->Flush();
  if (!flushed.ok()) {
    MOANA_LOG(WARNING) << "stream " << session->id()
                       << " kept in memory: its snapshot could not be stored: "
                       << flushed.message();
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    session->releasing_ = false;
    if (flushed.ok()) {
      sessions_.erase(session->id());
      released_[session->id()] = session->detached_at_;
    }
  }
  released_cv_.notify_all();
  if (flushed.ok()) {
    MOANA_LOG(INFO) << "stream " << session->id() << " released from memory at frame " << last
                    << " (detached for detached_release_s; it resumes from the store)";
  }
}

int SessionRegistry::CloseReleasedIdle(Clock::time_point cutoff) {
  int closed = 0;
  std::lock_guard<std::mutex> lock(mu_);
  for (auto it = released_.begin(); it != released_.end();) {
    if (sessions_.count(it->first) > 0) {  // re-opened meanwhile
      it = released_.erase(it);
      continue;
    }
    if (it->second > cutoff) {
      ++it;
      continue;
    }
    // Under the lock (the store only queues), as in CloseStored.
    absl::StatusOr<storage::Ticket> t = stored_.Close(it->first);
    if (t.ok()) {
      closed_in_store_.insert(it->first);
      MOANA_LOG(INFO) << "stream " << it->first << " closed in the store (idle timeout, released)";
      ++closed;
    } else {
      MOANA_LOG(WARNING) << "stream " << it->first << ": storing its idle close: " << t.status().message();
    }
    it = released_.erase(it);
  }
  return closed;
}

absl::Status SessionRegistry::CheckRoomLocked(const std::string& site) const {
  if (static_cast<int>(sessions_.size()) >= options_.max_streams) {
    return absl::ResourceExhaustedError(
        absl::StrCat("max_streams ", options_.max_streams, " streams are open"));
  }
  if (options_.max_streams_per_site > 0) {
    int of_site = 0;
    for (const auto& [id, s] : sessions_) of_site += s->site() == site ? 1 : 0;
    if (of_site >= options_.max_streams_per_site) {
      return absl::ResourceExhaustedError(
          absl::StrCat("max_streams_per_site ", options_.max_streams_per_site, " streams of site ",
                       storage::QuoteInput(site), " are open"));
    }
  }
  return absl::OkStatus();
}

void SessionRegistry::SetShuttingDown() {
  std::lock_guard<std::mutex> lock(mu_);
  shutting_down_ = true;
}

void SessionRegistry::CloseAllDetached(const std::string& reason) {
  std::vector<std::shared_ptr<StreamSession>> all;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto it = sessions_.begin(); it != sessions_.end();) {
      if (!it->second->attached_) {
        it->second->closed_ = true;
        all.push_back(it->second);
        it = sessions_.erase(it);
      } else {
        it->second->close_requested_ = true;
        it->second->close_reason_ = reason;
        ++it;
      }
    }
  }
  for (const auto& s : all) CloseNow(s, reason);
  // Released streams are open only in the store: closed there too.
  if (stored_.has_store()) CloseReleasedIdle(Clock::time_point::max());
}

int SessionRegistry::KeepAllForResume() {
  std::vector<std::shared_ptr<StreamSession>> all;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto it = sessions_.begin(); it != sessions_.end();) {
      if (it->second->attached_) {
        // Its call outlived the shutdown deadline and a worker may still be
        // stepping it: its tracker cannot be read safely. The store keeps its
        // newest periodic snapshot, from which it resumes as after a crash.
        MOANA_LOG(WARNING) << "stream " << it->first
                           << " is still attached at shutdown: no final snapshot; it will "
                              "resume from its last periodic snapshot";
        ++it;
        continue;
      }
      all.push_back(it->second);
      it = sessions_.erase(it);
    }
  }
  int written = 0;
  for (const auto& s : all) {
    int64_t last = 0;
    // Nothing tracked since the stored snapshot (or nothing tracked at all:
    // such a stream starts fresh after the restart, which is the same).
    const std::optional<int64_t> frame = SnapshotIfBehind(*s, &last);
    if (!frame.has_value()) continue;
    ++written;
    MOANA_LOG(INFO) << "stream " << s->id() << " kept for resume at frame " << *frame;
  }
  return written;
}

std::optional<int64_t> SessionRegistry::SnapshotIfBehind(StreamSession& session, int64_t* last) {
  int64_t snapshot_frame = 0;
  {
    std::lock_guard<std::mutex> lock(session.stats_mu_);
    *last = session.last_frame_index_;
    snapshot_frame = session.last_snapshot_frame_;
  }
  if (*last <= snapshot_frame) return std::nullopt;
  int64_t frame = 0;
  std::string blob = session.Snapshot(&frame);
  // After the stream's last OnStep (its call has ended), so the store's FIFO
  // orders it after the points it covers.
  sink_->OnSnapshot(session.id(), frame, std::move(blob));
  return frame;
}

int SessionRegistry::open_count() const {
  std::lock_guard<std::mutex> lock(mu_);
  return static_cast<int>(sessions_.size());
}

int SessionRegistry::attached_count() const {
  std::lock_guard<std::mutex> lock(mu_);
  int n = 0;
  for (const auto& [id, s] : sessions_) n += s->attached_ ? 1 : 0;
  return n;
}

void SessionRegistry::CloseNow(const std::shared_ptr<StreamSession>& session,
                               const std::string& reason) {
  StepRecord final_step;
  final_step.stream_id = session->id();
  final_step.result = session->tracker_->Finish();
  StreamRecord record = session->record();
  record.closed_unix_us = NowUnixMicros();
  record.close_reason = reason;
  {
    std::lock_guard<std::mutex> lock(session->stats_mu_);
    final_step.frame_index = session->last_frame_index_;
    final_step.timestamp_us = session->last_timestamp_us_;
    record.frames = session->frames_;
  }
  sink_->OnStreamClosed(record, final_step);
  MOANA_LOG(INFO) << "stream " << record.stream_id << " closed (" << reason << ") after "
                  << record.frames << " frames";
}

}  // namespace moana::server
