// A ResultSink decorator that also publishes every tracked frame (and each
// stream's open and close) into the web API's live UpdateHub, so that the
// SSE and long-poll endpoints follow the tracker without reading the
// database. It forwards every call to the wrapped sink first, unchanged.
//
//   auto hub = std::make_unique<http::UpdateHub>(4096);
//   sink = std::make_shared<UpdatePublisher>(sink, hub.get());
#ifndef MOANA_SERVER_UPDATE_PUBLISHER_H_
#define MOANA_SERVER_UPDATE_PUBLISHER_H_

#include <map>
#include <memory>
#include <mutex>
#include <string>

#include "server/http/update_hub.h"
#include "server/result_sink.h"

namespace moana::server {

class UpdatePublisher : public ResultSink {
 public:
  // `inner` must not be null; `hub` must outlive this sink.
  UpdatePublisher(std::shared_ptr<ResultSink> inner, http::UpdateHub* hub);

  void OnStreamOpened(const StreamRecord& stream) override;
  void OnStep(const StepRecord& step) override;
  void OnStreamClosed(const StreamRecord& stream, const StepRecord& final_step) override;
  void OnSnapshot(const std::string& stream_id, int64_t last_frame_index,
                  std::string blob) override;
  absl::Status Flush() override;

  const std::shared_ptr<ResultSink>& inner() const { return inner_; }

 private:
  http::FrameUpdate ToUpdate(const StepRecord& step, const char* kind);

  std::shared_ptr<ResultSink> inner_;
  http::UpdateHub* hub_;
  std::mutex mu_;
  // Where a stream's live positions are, as the HTTP API's queries give
  // them: a stream opened with a calibration on the ground (metres); one
  // without, at the image foot points (pixels); a self-calibrating one per
  // step: on the ground from its camera's adoption on (StepRecord::metric),
  // each update saying which (FrameUpdate::space).
  enum class LiveSpace { kGround, kImage, kMixed };
  std::map<std::string, LiveSpace> space_;
};

}  // namespace moana::server

#endif  // MOANA_SERVER_UPDATE_PUBLISHER_H_
