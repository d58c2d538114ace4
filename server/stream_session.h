// Stream sessions: one core::Tracker per camera stream, kept across client
// reconnects, and the registry that owns them.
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
// closed, with a snapshot, restores the tracker from the newest snapshot:
// the open is answered resumed, last_frame_index = the snapshot's frame, and
// the client sends the frames after it again (their points are rewritten
// identically: the tracker is deterministic). A stream closed in the store
// (CloseStream, idle timeout, a shutdown with close_streams_on_shutdown)
// starts fresh, as it does within one process; so does one without a
// snapshot.
//
// Graceful restart: on shutdown (with a store, without
// close_streams_on_shutdown) KeepAllForResume stores a final snapshot of
// every session at its last processed frame and leaves it open in the
// store, so after the restart the stream resumes exactly there and no frame
// is sent twice.
//
// Threading: a session's tracking state is only touched by the one call it is
// attached to (ProcessFrame, on a worker thread), or by the closer once it is
// detached. Everything else is thread-safe.
//
//   MOANA_ASSIGN_OR_RETURN(SessionRegistry::Attached a, registry.OpenAndAttach(open, site));
//   absl::Status frame_error = a.session->ProcessFrame(frame, &reply, &step);
//   registry.Detach(a.session);
#ifndef MOANA_SERVER_STREAM_SESSION_H_
#define MOANA_SERVER_STREAM_SESSION_H_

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
#include "absl/strings/string_view.h"
#include "core/tracker/tracker.h"
#include "moana/v1/tracker.pb.h"
#include "server/metrics.h"
#include "server/result_sink.h"
#include "server/server_options.h"
#include "storage/track_store.h"

namespace moana::server {

class StreamSession {
 public:
  StreamSession(StreamRecord record, std::unique_ptr<core::Tracker> tracker, bool has_camera,
                int64_t max_frame_bytes, int max_detections,
                int64_t max_frame_pixels = int64_t{32} << 20, int reduced_decode = 1,
                double reduced_decode_min_ratio = 1.0);

  const StreamRecord& record() const { return record_; }
  const std::string& id() const { return record_.stream_id; }
  const std::string& site() const { return record_.site; }
  bool has_camera() const { return has_camera_; }
  // The tracker's camera state now ("none", "checking", "in use", "dropped").
  std::string camera_state() const;

  // Validates, decodes and tracks one frame, filling `reply` (frame_index,
  // outcomes, events, points) and `step`. On a non-OK return nothing was
  // tracked and the session is unchanged; the status names the field:
  //   INVALID_ARGUMENT  frame_index not after the last processed one
  //                     ("frame.frame_index 3 already processed (last 5)"),
  //                     timestamp going backwards, bad box or score,
  //                     undecodable image, image size differing from open's,
  //                     crops missing, of the wrong size, beside an image,
  //                     or in a stream without open's image size;
  //   RESOURCE_EXHAUSTED  image over max_frame_bytes, detections over
  //                     max_detections, the tracker's max_targets.
  // Only the attached call may call it, one frame at a time.
  absl::Status ProcessFrame(const v1::Frame& frame, v1::FrameResult* reply,
                            core::StepResult* step);
  // This thread's CPU seconds in the last ProcessFrame that succeeded:
  // decoding (image header checks and imdecode, or wrapping the crops) and
  // the tracker's Step. Attached call only, after ProcessFrame.
  double last_decode_cpu_s() const { return last_decode_cpu_s_; }
  double last_track_cpu_s() const { return last_track_cpu_s_; }
  // The reduced-decode factor of the last frame's image (1: full size or none).
  int last_decode_factor() const { return last_decode_factor_; }
  // Whether the last tracked frame's points are metres on the ground plane
  // (StepRecord::metric). Attached call only, after ProcessFrame.
  bool last_step_metric() const { return last_step_metric_; }

  int64_t last_frame_index() const;
  int64_t last_timestamp_us() const;
  // Counts one tracked step; true on every `interval`-th step since the
  // session was created (never when interval <= 0). Attached call only.
  bool SnapshotDue(int interval);
  // The tracker's snapshot (core::Tracker::Snapshot) and the last frame it
  // covers; remembered as the newest snapshot. Attached call only, between
  // frames (or the registry, once the session is detached for good).
  std::string Snapshot(int64_t* last_frame_index);
  // A snapshot for ListStreams / DescribeStream. Thread-safe.
  v1::StreamInfo Info() const;
  // core::SelfCalibrationText of the tracker's self-calibration when it
  // changed (state, attempt or reason) since the session was created or
  // last asked; empty otherwise. Attached call only, after ProcessFrame.
  std::string TakeSelfCalibrationChange();

 private:
  friend class SessionRegistry;
  using Clock = std::chrono::steady_clock;

  // The appearance input of `frame` into `in`: its detections' crops
  // (wrapping the request's bytes, which must outlive `in`), or its image
  // decoded into `image` (at reduced scale and made into crops where
  // reduced_decode_ allows). Errors name the field, as ProcessFrame's.
  absl::Status AppearanceInput(const v1::Frame& frame, core::FrameInput* in, cv::Mat* image);
  absl::Status CropsInput(const v1::Frame& frame, core::FrameInput* in) const;
  absl::Status DecodeImage(const v1::Frame& frame, core::FrameInput* in, cv::Mat* image);

  const StreamRecord record_;
  const bool has_camera_;
  bool last_step_metric_ = false;
  const int64_t max_frame_bytes_;
  const int64_t max_frame_pixels_;
  const int max_detections_;
  const int reduced_decode_;
  const double reduced_decode_min_ratio_;
  std::unique_ptr<core::Tracker> tracker_;
  std::optional<core::FeatureExtractor> crop_maker_;  // with reduced_decode_ > 1
  double last_decode_cpu_s_ = 0;
  double last_track_cpu_s_ = 0;
  int last_decode_factor_ = 1;

  mutable std::mutex stats_mu_;  // guards the fields below it
  int64_t last_frame_index_ = 0;
  int64_t last_timestamp_us_ = 0;
  bool has_timestamp_ = false;
  int64_t frames_ = 0;
  int64_t frame_errors_ = 0;
  int64_t steps_since_snapshot_ = 0;
  int64_t last_snapshot_frame_ = 0;  // frame of the newest stored snapshot (0: none)
  core::TrackerStats stats_;
  core::CameraStatus camera_;
  core::SelfCalibrationStatus self_calibration_;
  core::SelfCalibrationStatus reported_self_calibration_;  // attached call only

  // Guarded by the registry's mutex.
  bool attached_ = false;
  bool releasing_ = false;  // the reaper is storing it to drop it from memory
  bool close_requested_ = false;
  bool closed_ = false;
  std::string close_reason_;
  Clock::time_point detached_at_;
};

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
  // Looks `record.stream_id` up in the store: a restored tracker when the
  // stream is stored, not closed and has a snapshot (`*last_frame_index` set,
  // `record->opened_unix_us` the stored one); null when it starts fresh.
  absl::StatusOr<std::unique_ptr<core::Tracker>> RestoreFromStore(
      StreamRecord* record, const std::string& caller_site,
      std::shared_ptr<const core::Camera> camera, int64_t* last_frame_index);

  const ServerOptions options_;
  std::shared_ptr<ResultSink> sink_;
  Metrics* metrics_;
  std::function<void(std::function<void()>)> run_async_;
  std::shared_ptr<storage::TrackStore> store_;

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

// OK when `id` is a stream id, [A-Za-z0-9._:-]{1,128}; else INVALID_ARGUMENT
// naming `field` and quoting the id (truncated, storage::QuoteInput).
absl::Status CheckStreamId(const std::string& id, absl::string_view field);

// Parses a calibration's text ("moana-camera v1", PETS Tsai XML or
// TownCentre). INVALID_ARGUMENT "open.calibration: ..." when it cannot.
absl::StatusOr<std::shared_ptr<const core::Camera>> ParseCalibrationText(const std::string& text);

// Wall-clock microseconds since the Unix epoch.
int64_t NowUnixMicros();

}  // namespace moana::server

#endif  // MOANA_SERVER_STREAM_SESSION_H_
