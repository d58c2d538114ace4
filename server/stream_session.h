// A stream session: one core::Tracker per camera stream and what the server
// knows of it (its open record, counters, camera state), kept across client
// reconnects by the SessionRegistry (session_registry.h), which owns it and
// decides when it is attached, detached, released or closed.
//
// ProcessFrame takes one frame of the Track call it is attached to:
// validates it against the stream (frame order, timestamps, limits, the
// image's declared size), decodes its image or wraps its crops, steps the
// tracker and fills the reply.
//
// Threading: a session's tracking state is only touched by the one call it is
// attached to (ProcessFrame, on a worker thread), or by the registry once it
// is detached. Info(), last_frame_index() and the like are thread-safe.
//
//   StreamSession session(record, std::move(tracker), /*has_camera=*/false,
//                         max_frame_bytes, max_detections);
//   absl::Status frame_error = session.ProcessFrame(frame, &reply, &step);
#ifndef MOANA_SERVER_STREAM_SESSION_H_
#define MOANA_SERVER_STREAM_SESSION_H_

#include <chrono>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "absl/status/status.h"
#include "core/tracker/tracker.h"
#include "moana/v1/tracker.pb.h"
#include "server/result_sink.h"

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

  // OK when `frame` may follow the last processed one (index, timestamp)
  // and is within max_frame_bytes_ and max_detections_.
  absl::Status CheckFrameOrder(const v1::Frame& frame) const;
  // Counts a refused frame; returns `status`.
  absl::Status Reject(absl::Status status);
  // After a step of `frame`: the reply, and the counters and tracker state
  // that Info() reports.
  void RecordStep(const v1::Frame& frame, const core::StepResult& step, v1::FrameResult* reply);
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

}  // namespace moana::server

#endif  // MOANA_SERVER_STREAM_SESSION_H_
