// Where the server puts what it tracked, for persistence: each stream's
// opened/closed records and each step's points and events. The SQLite store
// implements it; NullResultSink drops everything; InMemoryResultSink keeps it
// for tests.
//
// Ordering: for one stream the calls come in order (OnStreamOpened, OnStep for
// each tracked frame in frame order, OnStreamClosed), from one thread at a
// time; calls for different streams may come concurrently from different
// threads. OnStep is called after the frame's reply was handed to gRPC
// (queued for sending), on a worker thread, never on a gRPC reactor thread;
// it may block briefly (a bounded queue), which holds back that stream only.
//
//   auto sink = std::make_shared<InMemoryResultSink>();
//   MOANA_ASSIGN_OR_RETURN(auto server, MoanaServer::Start(options, sink));
#ifndef MOANA_SERVER_RESULT_SINK_H_
#define MOANA_SERVER_RESULT_SINK_H_

#include <cstdint>
#include <map>
#include <mutex>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "core/tracker/tracker.h"

namespace moana::server {

// What a stream was opened with, and (on close) when and why it ended.
struct StreamRecord {
  std::string stream_id;
  std::string site;
  std::string camera_id;
  double frame_rate_hz = 0;
  int image_width = 0;
  int image_height = 0;
  std::string calibration;  // as the client sent it (empty: 2D)
  // The tracker's online self-calibration at open (core::SelfCalibrationText;
  // empty when it has none): a restored stream's, or "collecting".
  std::string self_calibration;
  core::TrackerOptions options;
  int64_t opened_unix_us = 0;
  int64_t closed_unix_us = 0;  // 0 until closed
  std::string close_reason;    // "CloseStream", "idle timeout", "server shutdown"
  int64_t frames = 0;          // frames tracked (on close)
};

// One tracked frame: what the tracker returned for it.
struct StepRecord {
  std::string stream_id;
  int64_t frame_index = 0;
  int64_t timestamp_us = 0;
  core::StepResult result;  // on close also carries the final kDeleted events
  // core::SelfCalibrationText when the stream's self-calibration changed at
  // this step (adopted, refused, dropped); empty otherwise.
  std::string self_calibration;
  // The step's points' ground_m are metres on the ground plane: the
  // tracker's camera (its own, or a self-calibrated one) was checking or in
  // use after the step (core::Tracker::camera_status). False: pseudo-metres.
  bool metric = false;
};

class ResultSink {
 public:
  virtual ~ResultSink() = default;
  virtual void OnStreamOpened(const StreamRecord& stream) = 0;
  virtual void OnStep(const StepRecord& step) = 0;
  // `final_step` holds the events of the tracker's Finish() (kDeleted).
  virtual void OnStreamClosed(const StreamRecord& stream, const StepRecord& final_step) = 0;
  // A snapshot of the stream's tracker (core::Tracker::Snapshot) covering
  // every frame up to `last_frame_index`. Called on the same thread right
  // after that frame's OnStep (so a store's FIFO orders it after the frame's
  // points), every ServerOptions::snapshot_interval_frames steps, only when
  // the server has a store. Default: dropped.
  virtual void OnSnapshot(const std::string& stream_id, int64_t last_frame_index,
                          std::string blob) {}
  // Blocks until everything received so far is durable. Called on graceful
  // shutdown; the status is logged.
  virtual absl::Status Flush() = 0;
};

class NullResultSink : public ResultSink {
 public:
  void OnStreamOpened(const StreamRecord&) override {}
  void OnStep(const StepRecord&) override {}
  void OnStreamClosed(const StreamRecord&, const StepRecord&) override {}
  absl::Status Flush() override { return absl::OkStatus(); }
};

// Keeps every record. Thread-safe; the accessors return copies.
class InMemoryResultSink : public ResultSink {
 public:
  void OnStreamOpened(const StreamRecord& stream) override;
  void OnStep(const StepRecord& step) override;
  void OnStreamClosed(const StreamRecord& stream, const StepRecord& final_step) override;
  absl::Status Flush() override;

  std::vector<StreamRecord> opened() const;
  std::vector<StreamRecord> closed() const;
  // Steps of one stream, in the order received.
  std::vector<StepRecord> steps(const std::string& stream_id) const;
  int flushes() const;

 private:
  mutable std::mutex mu_;
  std::vector<StreamRecord> opened_;
  std::vector<StreamRecord> closed_;
  std::map<std::string, std::vector<StepRecord>> steps_;
  int flushes_ = 0;
};

}  // namespace moana::server

#endif  // MOANA_SERVER_RESULT_SINK_H_
