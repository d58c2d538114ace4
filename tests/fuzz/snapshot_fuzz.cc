// Fuzz target: Tracker::Restore, which reads a snapshot back from the
// database when a stream resumes (a file that may have been damaged), then
// the restored tracker on a few frames.
//
// Input: the snapshot bytes. The seeds (corpus/snapshot/) are snapshots of
// versions 1, 2 and 3 taken with the options below (no appearance, no
// camera), so that mutations reach past the header checks.
//
// Contract: Restore fails with INVALID_ARGUMENT or gives a tracker that
// takes frames; what that tracker writes is read back to the same state.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "core/tracker/tracker.h"
#include "tests/fuzz/fuzz_support.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  moana::core::TrackerOptions options = moana::core::TrackerOptions::Tuned();
  options.use_appearance = false;
  options.frame_rate_hz = 10;
  absl::StatusOr<std::unique_ptr<moana::core::Tracker>> tracker =
      moana::core::Tracker::Restore(options, nullptr, bytes);
  moana::fuzz::CheckError(tracker.status(), "Tracker::Restore",
                          {absl::StatusCode::kInvalidArgument});
  if (!tracker.ok()) return 0;
  moana::core::Tracker& t = **tracker;

  // What is written is read back to the same state: a snapshot of the
  // restored tracker restores to a tracker that writes it again byte for
  // byte (the input itself may differ in the spelling of its flag bytes).
  const std::string again = t.Snapshot();
  absl::StatusOr<std::unique_ptr<moana::core::Tracker>> second =
      moana::core::Tracker::Restore(options, nullptr, again);
  moana::fuzz::Check(second.ok(), "the snapshot of a restored tracker does not restore: " +
                                      second.status().ToString());
  moana::fuzz::Check((*second)->Snapshot() == again,
                     "a snapshot restored and taken again differs from itself");

  const int64_t last = t.last_frame_index();
  if (last > std::numeric_limits<int64_t>::max() - 10) return 0;
  for (int k = 1; k <= 3; ++k) {
    moana::core::FrameInput in;
    in.frame_index = std::max<int64_t>(last, 0) + k;
    in.timestamp_s = in.frame_index / 10.0;
    in.detections = {{{100, 80, 30, 80}, 60, -1}, {{200, 90, 28, 76}, 40, -1}};
    absl::StatusOr<moana::core::StepResult> step = t.Step(in);
    moana::fuzz::CheckError(step.status(), "Tracker::Step after Restore",
                            {absl::StatusCode::kInvalidArgument,
                             absl::StatusCode::kResourceExhausted});
    if (!step.ok()) continue;
    moana::fuzz::Check(step->detections.size() == in.detections.size(),
                       "Step gave another number of outcomes than detections");
  }
  (void)t.Snapshot();
  (void)t.Finish();
  return 0;
}
