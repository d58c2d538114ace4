// The session registry: the set of live stream sessions of one server
// (attached to a Track call, or detached and kept for a resume), the
// max_streams / max_streams_per_site quotas, and the idle policy that
// releases detached sessions to the store and closes idle ones.
//
// A session is created by the first Track call that opens its stream id and
// is then "attached" to that call; when the call ends it is detached but kept,
// so that a later call opening the same id resumes it (same tracker, frames
// continue after the last processed one). A session detached for longer than
// the idle timeout is closed, as is one named by CloseStream.
//
// Crash safety (with a store and ServerOptions::snapshot_interval_frames > 0):
// every N-th step the tracker's snapshot goes to the sink (SnapshotDue,
// Snapshot). Opening an id that has no session in memory but is stored, not
// closed, with a snapshot, restores the tracker from the newest snapshot
// (stored_streams.h): the open is answered resumed, last_frame_index = the
// snapshot's frame, and the client sends the frames after it again (their
// points are rewritten identically: the tracker is deterministic). A stream
// closed in the store (CloseStream, idle timeout, a shutdown with
// close_streams_on_shutdown) starts fresh, as it does within one process; so
// does one without a snapshot.
//
// Graceful restart: on shutdown (with a store, without
// close_streams_on_shutdown) KeepAllForResume stores a final snapshot of
// every session at its last processed frame and leaves it open in the
// store, so after the restart the stream resumes exactly there and no frame
// is sent twice.
//
// Threading: thread-safe. A session's tracking state is touched only by the
// call it is attached to, or by the registry once it is detached.
//
//   MOANA_ASSIGN_OR_RETURN(SessionRegistry::Attached a, registry.OpenAndAttach(open, site));
//   absl::Status frame_error = a.session->ProcessFrame(frame, &reply, &step);
//   registry.Detach(a.session);
#ifndef MOANA_SERVER_SESSION_REGISTRY_H_
#define MOANA_SERVER_SESSION_REGISTRY_H_

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/tracker/tracker.h"
#include "moana/v1/tracker.pb.h"
#include "server/access.h"
#include "server/convert.h"
#include "server/metrics.h"
#include "server/result_sink.h"
#include "server/server_options.h"
#include "server/stored_streams.h"
#include "server/stream_session.h"
#include "storage/track_store.h"

namespace moana::server {

class SessionRegistry {
 public:
  // `run_async` runs blocking work (closing a session: Finish + the sink)
  // off the caller's thread; the server passes its worker pool.
  // `store` (may be null) is where streams unknown in memory are looked up
  // for a restore.
  SessionRegistry(const ServerOptions& options, std::shared_ptr<ResultSink> sink,
                  Metrics* metrics, std::function<void(std::function<void()>)> run_async,
                  std::shared_ptr<storage::TrackStore> store = nullptr);

  struct Attached {
    std::shared_ptr<StreamSession> session;
    bool resumed = false;
  };
  // Creates (or resumes) the session of `open.stream_id` and attaches it to
  // the calling Track call. `caller_site` is the token's site, empty when the
  // server has no tokens. Errors, naming the field:
  //   INVALID_ARGUMENT  open.stream_id, open.frame_rate_hz, open.image_*,
  //                     open.calibration (unparsable), open.options.*;
  //   PERMISSION_DENIED open.site is not the caller's, or the stream is
  //                     another site's;
  //   ABORTED           the stream is attached to another Track call;
  //   RESOURCE_EXHAUSTED max_streams sessions are alive, or
  //                     max_streams_per_site of the stream's site;
  //   UNAVAILABLE       the server is shutting down, or the store cannot
  //                     be read;
  //   FAILED_PRECONDITION a stored stream to restore was opened with other
  //                     open.options / open.calibration / open.image_* /
  //                     open.site (the field is named);
  //   DATA_LOSS         its stored snapshot cannot be restored.
  // A restored session is answered like a resumed one (resumed = true).
  // May parse a calibration and create a tracker: call it off reactor threads.
  absl::StatusOr<Attached> OpenAndAttach(const v1::OpenStream& open,
                                         const std::string& caller_site);
  // Ends the attachment. When CloseStream was asked meanwhile, the session is
  // closed (asynchronously). Non-blocking.
  void Detach(const std::shared_ptr<StreamSession>& session);
  // True when CloseStream has asked to close this attached session.
  bool CloseRequested(const StreamSession& session) const;

  // INVALID_ARGUMENT for a malformed id, NOT_FOUND for an unknown one,
  // PERMISSION_DENIED for another site's.
  absl::StatusOr<v1::StreamInfo> Describe(const std::string& stream_id,
                                          const std::string& caller_site) const;
  // Closes the stream now (detached) or when its call's current frame is done
  // (attached). Returns its info as of now. Errors as Describe. A stream
  // kept in the store for a resume (a graceful restart, a crash) and not
  // re-opened since is closed in the store, so that it will not resume; its
  // tracks keep their last stored state (the tracker is not restored to
  // finish them).
  absl::StatusOr<v1::StreamInfo> Close(const std::string& stream_id,
                                       const std::string& caller_site);
  // Streams of `caller_site` (all when empty), sorted by id.
  std::vector<v1::StreamInfo> List(const std::string& caller_site) const;

  // Closes sessions detached for longer than the idle timeout; returns how
  // many. With a store, first releases those detached for longer than
  // options.detached_release_s (Release), and closes in the store the
  // released ones idle for longer than the idle timeout. Blocking (sink);
  // call from a background thread.
  int CloseIdle();
  // Refuses new sessions from now on (UNAVAILABLE).
  void SetShuttingDown();
  // Closes every detached session (blocking); attached ones are closed when
  // they detach. For shutdown, after the calls have ended.
  void CloseAllDetached(const std::string& reason);
  // For a graceful restart, after the calls have ended and the workers have
  // stopped: drops every detached session from memory without closing it,
  // first handing the sink (ResultSink::OnSnapshot) a snapshot at its last
  // processed frame unless the newest stored one already is there. The
  // streams stay open in the store and resume from it after the restart.
  // A session still attached (its call outlived the deadline) is left
  // alone, logged. Returns the number of snapshots written. Blocking.
  int KeepAllForResume();

  int open_count() const;
  int attached_count() const;

 private:
  using Clock = std::chrono::steady_clock;
  // Finishes the tracker and reports the close to the sink. The session is
  // already out of the map.
  void CloseNow(const std::shared_ptr<StreamSession>& session, const std::string& reason);
  // Drops a detached session (marked releasing_) from memory once a
  // snapshot at its last frame is committed; it stays open in the store. A
  // concurrent open of its id waits for this (released_cv_) and then
  // restores it. Blocking (sink flush).
  void Release(const std::shared_ptr<StreamSession>& session);
  // Closes in the store the released streams detached since before `cutoff`.
  int CloseReleasedIdle(Clock::time_point cutoff);
  // RESOURCE_EXHAUSTED when a new session of `site` would pass max_streams or
  // max_streams_per_site. Under mu_.
  absl::Status CheckRoomLocked(const std::string& site) const;

  // Close() of a stream not in memory: closes it in the store when it is
  // stored open (NOT_FOUND when not; ABORTED when a session for it appeared
  // meanwhile).
  absl::StatusOr<v1::StreamInfo> CloseStored(const std::string& stream_id,
                                             const std::string& caller_site);
  // The attach of an existing session `s` to a new call. Under mu_.
  absl::StatusOr<Attached> ResumeLocked(const std::shared_ptr<StreamSession>& s,
                                        const std::string& caller_site);
  // Waits (on released_cv_) while the session of `stream_id` is being
  // released. Under mu_, held by `lock`.
  void WaitWhileReleasingLocked(std::unique_lock<std::mutex>& lock, const std::string& stream_id);
  // A new, detached session for `open` of `site`: its tracker restored from
  // the store when the stream resumes there (`*restored` true), else
  // created. Errors as OpenAndAttach's. Blocking (store, calibration).
  absl::StatusOr<std::shared_ptr<StreamSession>> NewSession(const v1::OpenStream& open,
                                                            const std::string& site,
                                                            const std::string& caller_site,
                                                            bool* restored);
  // Where `record`'s stream resumes in the store; nullopt when it starts
  // fresh (not stored, closed there, or no snapshot). Errors as
  // StoredStreams::ResumePointFor's.
  absl::StatusOr<std::optional<ResumePoint>> FindResumePoint(const StreamRecord& record,
                                                             const std::string& caller_site);
  // Whether CloseStored closed `stream_id` in the store and no session has
  // re-opened it since.
  bool ClosedInStore(const std::string& stream_id) const;
  // Hands the sink a snapshot of detached `session` at its last processed
  // frame (`*last`) unless the newest stored one is already there (or it
  // has tracked nothing: it would restore as a fresh one); returns the
  // snapshot's frame when it did.
  std::optional<int64_t> SnapshotIfBehind(StreamSession& session, int64_t* last);

  const ServerOptions options_;
  std::shared_ptr<ResultSink> sink_;
  Metrics* metrics_;
  std::function<void(std::function<void()>)> run_async_;
  StoredStreams stored_;

  mutable std::mutex mu_;
  std::map<std::string, std::shared_ptr<StreamSession>> sessions_;
  // Streams CloseStored closed in the store and no session has re-opened
  // since: a restore treats them as closed whatever the store says yet.
  std::set<std::string> closed_in_store_;
  // Released streams (open in the store, not in memory): when they were
  // detached, for the idle timeout.
  std::map<std::string, Clock::time_point> released_;
  std::condition_variable released_cv_;  // a release has finished
  bool shutting_down_ = false;
};

}  // namespace moana::server

#endif  // MOANA_SERVER_SESSION_REGISTRY_H_
