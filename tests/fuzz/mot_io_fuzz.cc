// Fuzz target: the MOTChallenge readers (det.txt, gt.txt, result files,
// seqinfo.ini), then the tracker on whatever detections they accept, as
// `moana track` would run them.
//
// Input: byte 0 picks the file kind (det, gt, result, seqinfo), byte 1 the
// max_frame limit; the rest is the file's content.
#include <cmath>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/mot/mot_io.h"
#include "core/tracker/tracker.h"
#include "tests/fuzz/fuzz_support.h"

namespace {

using moana::core::MotFileKind;
using moana::core::MotRow;

void CheckRows(const std::vector<MotRow>& rows, MotFileKind kind, int max_frame) {
  for (const MotRow& r : rows) {
    moana::fuzz::Check(r.frame >= 1, absl::StrCat("accepted frame ", r.frame));
    moana::fuzz::Check(max_frame <= 0 || r.frame <= max_frame,
                       absl::StrCat("accepted frame ", r.frame, " beyond ", max_frame));
    moana::fuzz::Check(std::isfinite(r.box.left) && std::isfinite(r.box.top) &&
                           std::isfinite(r.box.width) && std::isfinite(r.box.height) &&
                           r.box.width > 0 && r.box.height > 0 && std::isfinite(r.conf),
                       "accepted a non-finite or empty box");
    moana::fuzz::Check(kind != MotFileKind::kResult || r.id >= 1,
                       absl::StrCat("accepted result id ", r.id));
  }
}

// The tracker in 2D without appearance on the first frames of `rows`.
void Track(const std::vector<MotRow>& rows) {
  moana::core::TrackerOptions options = moana::core::TrackerOptions::Tuned();
  options.use_appearance = false;
  options.frame_rate_hz = 25;
  absl::StatusOr<std::unique_ptr<moana::core::Tracker>> tracker =
      moana::core::Tracker::Create(options, nullptr);
  moana::fuzz::Check(tracker.ok(), "the tuned options do not create a tracker: " +
                                       tracker.status().ToString());
  std::map<int, std::vector<moana::core::Detection>> frames;
  for (const MotRow& r : rows) {
    if (frames.size() >= 30 && frames.count(r.frame) == 0) continue;
    frames[r.frame].push_back({r.box, r.conf, -1});
  }
  for (const auto& [frame, dets] : frames) {
    moana::core::FrameInput in;
    in.frame_index = frame;
    in.timestamp_s = frame / 25.0;
    in.detections = dets;
    absl::StatusOr<moana::core::StepResult> step = (*tracker)->Step(in);
    moana::fuzz::CheckError(step.status(), "Tracker::Step",
                            {absl::StatusCode::kInvalidArgument,
                             absl::StatusCode::kResourceExhausted});
    if (!step.ok()) continue;
    moana::fuzz::Check(step->detections.size() == dets.size(),
                       "Step gave another number of outcomes than detections");
    for (const moana::core::TrackPoint& p : step->points) {
      moana::fuzz::Check(p.track_id > 0 && std::isfinite(p.ground_m.x()) &&
                             std::isfinite(p.ground_m.y()),
                         absl::StrCat("Step gave point of track ", p.track_id, " at (",
                                      p.ground_m.x(), ", ", p.ground_m.y(), ")"));
    }
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  moana::fuzz::Input in(data, size);
  const uint8_t kind_byte = in.Byte() % 4;
  const int max_frame = in.Byte();  // 0: no limit
  const std::string text = in.Rest();
  if (kind_byte == 3) {
    const std::string path = moana::fuzz::WriteScratchFile(text, "-seqinfo.ini");
    absl::StatusOr<moana::core::SeqInfo> info = moana::core::ReadSeqInfo(path);
    moana::fuzz::CheckError(info.status(), "ReadSeqInfo", {absl::StatusCode::kInvalidArgument});
    if (info.ok()) {
      moana::fuzz::Check(info->frame_rate > 0 && std::isfinite(info->frame_rate) &&
                             info->seq_length > 0 && info->im_width > 0 && info->im_height > 0,
                         "ReadSeqInfo accepted a non-positive value");
    }
    return 0;
  }
  const MotFileKind kind = kind_byte == 0   ? MotFileKind::kDetections
                           : kind_byte == 1 ? MotFileKind::kGroundTruth
                                            : MotFileKind::kResult;
  const std::string path = moana::fuzz::WriteScratchFile(text, "-mot.txt");
  absl::StatusOr<std::vector<MotRow>> rows = moana::core::ReadMotFile(path, kind, max_frame);
  moana::fuzz::CheckError(rows.status(), "ReadMotFile",
                          {absl::StatusCode::kInvalidArgument, absl::StatusCode::kOutOfRange});
  if (!rows.ok()) {
    moana::fuzz::Check(rows.status().message().find(path) != std::string::npos,
                       "ReadMotFile's error does not name the file: " + rows.status().ToString());
    return 0;
  }
  CheckRows(*rows, kind, max_frame);
  if (kind == MotFileKind::kDetections) Track(*rows);
  return 0;
}
