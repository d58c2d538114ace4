// Fuzz target: a Track call's messages as a client sends them: arbitrary
// bytes parsed as moana.v1.TrackRequest, each frame through the session's
// validation, the image header check, the decode and the tracker
// (StreamSession::ProcessFrame), on a 2D stream declared 320x240.
//
// Input: a sequence of messages, each a 2-byte little-endian length and
// that many bytes of a serialized TrackRequest.
#include <cmath>
#include <cstdint>
#include <memory>
#include <string>

#include "absl/strings/str_cat.h"
#include "google/protobuf/stubs/logging.h"
#include "server/stream_session.h"
#include "tests/fuzz/fuzz_support.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  // Protobuf logs every string field that is not UTF-8 (the parse fails,
  // as it does in the server): thousands of lines a second.
  static const bool quiet = [] {
    google::protobuf::SetLogHandler([](google::protobuf::LogLevel, const char*, int,
                                       const std::string&) {});
    return true;
  }();
  (void)quiet;
  moana::server::StreamRecord record;
  record.stream_id = "fuzz";
  record.site = "lab";
  record.frame_rate_hz = 10;
  record.image_width = 320;
  record.image_height = 240;
  record.options = moana::core::TrackerOptions::Tuned();
  record.options.frame_rate_hz = 10;
  absl::StatusOr<std::unique_ptr<moana::core::Tracker>> tracker =
      moana::core::Tracker::Create(record.options, nullptr);
  moana::fuzz::Check(tracker.ok(), "no tracker: " + tracker.status().ToString());
  moana::server::StreamSession session(record, *std::move(tracker), /*has_camera=*/false,
                                       /*max_frame_bytes=*/1 << 20, /*max_detections=*/64,
                                       /*max_frame_pixels=*/1 << 20);
  moana::fuzz::Input in(data, size);
  for (int message = 0; message < 8 && !in.empty(); ++message) {
    const size_t low = in.Byte();
    const size_t high = in.Byte();
    const std::string bytes = in.Take(high << 8 | low);
    moana::v1::TrackRequest request;
    if (!request.ParseFromString(bytes) || !request.has_frame()) continue;
    moana::v1::FrameResult reply;
    moana::core::StepResult step;
    const absl::Status s = session.ProcessFrame(request.frame(), &reply, &step);
    moana::fuzz::CheckError(s, "ProcessFrame",
                            {absl::StatusCode::kInvalidArgument,
                             absl::StatusCode::kResourceExhausted});
    if (!s.ok()) {
      moana::fuzz::Check(s.message().find("frame") != absl::string_view::npos,
                         "ProcessFrame's error names no field: " + s.ToString());
      continue;
    }
    moana::fuzz::Check(reply.frame_index() == request.frame().frame_index(),
                       "the reply is for another frame");
    moana::fuzz::Check(step.detections.size() ==
                           static_cast<size_t>(request.frame().detections_size()),
                       "another number of outcomes than detections");
    for (const moana::core::TrackPoint& p : step.points) {
      moana::fuzz::Check(std::isfinite(p.ground_m.x()) && std::isfinite(p.ground_m.y()) &&
                             std::isfinite(p.box.left) && std::isfinite(p.box.height),
                         absl::StrCat("a non-finite point of track ", p.track_id));
    }
  }
  return 0;
}
