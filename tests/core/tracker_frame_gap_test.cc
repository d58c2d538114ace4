// A client numbers its own frames: frame_index must only increase, and the
// time between frames comes from timestamp_us. A re-identified target's gap
// is filled with interpolated points frame by frame, so a frame index that
// jumps by millions within a fraction of a second (found by the snapshot
// fuzz target, tests/fuzz/) must not make one step produce millions of
// points: their number is bounded by the gap's time at the stream's rate.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

#include "core/tracker/tracker.h"
#include "tests/testing/status_matchers.h"

namespace moana::core {
namespace {

using ::moana::testing::IsOk;

TrackerOptions GapOptions() {
  TrackerOptions o = TrackerOptions::Tuned();
  o.use_appearance = false;
  o.frame_rate_hz = 10;
  o.interpolate_gaps = true;
  return o;
}

// One person walking left to right; absent (occluded) in frames 21..25 of
// the time line, back at time step 26. `index_of(step)` numbers the frames,
// `time_of(step)` gives their times (s).
template <typename IndexOf, typename TimeOf>
std::vector<StepResult> WalkAndReturn(IndexOf index_of, TimeOf time_of) {
  std::vector<StepResult> out;
  absl::StatusOr<std::unique_ptr<Tracker>> t = Tracker::Create(GapOptions(), nullptr);
  EXPECT_THAT(t, IsOk());
  if (!t.ok()) return out;
  for (int step = 1; step <= 30; ++step) {
    FrameInput in;
    in.frame_index = index_of(step);
    in.timestamp_s = time_of(step);
    if (step <= 20 || step >= 26) in.detections.push_back({{50.0 + 6 * step, 60, 30, 80}, 50, -1});
    // A second, still person keeps the score gate and the scale busy.
    in.detections.push_back({{400, 60, 30, 80}, 50, -1});
    absl::StatusOr<StepResult> r = (*t)->Step(in);
    EXPECT_THAT(r, IsOk()) << "step " << step;
    if (r.ok()) out.push_back(*std::move(r));
  }
  return out;
}

double Steady(int step) { return (step - 1) * 0.1; }

size_t InterpolatedPoints(const std::vector<StepResult>& steps) {
  size_t n = 0;
  for (const StepResult& s : steps) {
    for (const TrackPoint& p : s.points) n += p.interpolated ? 1 : 0;
  }
  return n;
}

TEST(TrackerFrameGapTest, ConsecutiveFramesFillTheGap) {
  const std::vector<StepResult> steps = WalkAndReturn([](int step) { return step; }, Steady);
  // The 5 frames of the gap, once the walker is re-identified.
  EXPECT_EQ(InterpolatedPoints(steps), 5u);
}

TEST(TrackerFrameGapTest, AFrameIndexJumpWithinHalfASecondGivesNoMillionPoints) {
  constexpr int64_t kJump = 3'000'000;
  const std::vector<StepResult> steps =
      WalkAndReturn([](int step) { return step <= 25 ? step : step + kJump; }, Steady);
  // 0.6 s at 10 Hz: a handful of frames, not the 3 million indices skipped.
  EXPECT_LE(InterpolatedPoints(steps), 20u);
  size_t points = 0;
  for (const StepResult& s : steps) points += s.points.size();
  EXPECT_LT(points, 200u);
}

// The time may jump too (timestamps need only increase): a target lost for
// longer than max_lost_s is no longer waiting, so the gap's time counts as
// max_lost_s at most.
TEST(TrackerFrameGapTest, AFrameIndexAndTimeJumpGivesNoMillionPoints) {
  constexpr int64_t kJump = 3'000'000;
  const std::vector<StepResult> steps =
      WalkAndReturn([](int step) { return step <= 25 ? step : step + kJump; },
                    [](int step) { return step <= 25 ? Steady(step) : Steady(step) + 2e5; });
  EXPECT_LE(InterpolatedPoints(steps), 100u);
}

}  // namespace
}  // namespace moana::core
