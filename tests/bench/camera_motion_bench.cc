// Per-frame cost of CameraMotionEstimator::Next on 768x576 frames (PETS size)
// with four detection boxes, default options (work_width 320, probe_every 10):
//   StaticCamera:  the average a fixed camera pays (9 frames of bookkeeping,
//                  1 probe), the figure that must stay under ~0.05 ms;
//   ProbeFrame:    one probe (downscale, corners, flow, fit) alone;
//   MovingCamera:  a panning camera, every frame estimated (what BoT-SORT's
//                  GMC pays on every frame).
// Frames are generated, noised and JPEG-compressed beforehand; the loop times
// Next() only, in this thread's CPU time, OpenCV on one thread. *ColdFrames:
// the frame is not in cache (see Run).
//
//   build-*/tests/camera_motion_bench --benchmark_repetitions=5
#include <benchmark/benchmark.h>

#include <time.h>

#include <string>
#include <vector>

#include "core/motion/camera_motion.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"

namespace moana::core {
namespace {

constexpr int kWidth = 768;
constexpr int kHeight = 576;
constexpr double kDt = 1 / 25.0;
constexpr int kFrames = 40;

cv::Mat Texture(uint64_t seed, int width, int height) {
  cv::RNG rng(seed);
  cv::Mat small(height / 16 + 1, width / 16 + 1, CV_8UC3);
  rng.fill(small, cv::RNG::UNIFORM, 0, 256);
  cv::Mat big;
  cv::resize(small, big, cv::Size(width, height), 0, 0, cv::INTER_CUBIC);
  return big;
}

cv::Mat Jpeg(const cv::Mat& frame, uint64_t seed) {
  cv::Mat noise(frame.size(), CV_8UC3), noisy;
  cv::RNG(seed).fill(noise, cv::RNG::UNIFORM, 0, 6);
  cv::add(frame, noise, noisy);
  std::vector<uint8_t> jpeg;
  cv::imencode(".jpg", noisy, jpeg, {cv::IMWRITE_JPEG_QUALITY, 80});
  return cv::imdecode(jpeg, cv::IMREAD_COLOR);
}

// CPU time of this thread: on a machine shared with builds, wall time
// would count the time other processes hold the core. OpenCV runs on this
// thread alone (main sets one thread), as the tracker's figures in
// BENCHMARKS.md are taken.
double ThreadCpuSeconds() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

struct Sequence {
  std::vector<cv::Mat> frames;
  std::vector<std::vector<Box>> boxes;
};

// `pan_px` per frame; the sequence plays forwards then backwards so that it
// loops without a jump.
Sequence MakeSequence(int pan_px) {
  const cv::Mat world = Texture(1, kWidth + pan_px * kFrames, kHeight);
  const cv::Mat person = Texture(2, 60, 160);
  Sequence seq;
  for (int i = 0; i < 2 * kFrames; ++i) {
    const int k = i < kFrames ? i : 2 * kFrames - 1 - i;
    cv::Mat scene = world(cv::Rect(k * pan_px, 0, kWidth, kHeight)).clone();
    std::vector<Box> boxes;
    for (int w = 0; w < 4; ++w) {
      const int x = 60 + 170 * w + 2 * k, y = 80 + 80 * w;
      person.copyTo(scene(cv::Rect(x, y, 60, 160)));
      boxes.push_back(Box{static_cast<double>(x), static_cast<double>(y), 60, 160});
    }
    seq.frames.push_back(Jpeg(scene, 10 + i));
    seq.boxes.push_back(std::move(boxes));
  }
  return seq;
}

// `fresh_frames`: each frame is first copied into one buffer, as a decoder
// would have just written it, so it is in cache when Next() reads it (the
// tracker's case: decode, then motion and appearance). Otherwise Next() reads
// frames cycled from 100 MB of memory (cold, the worst case). Only Next() is
// timed.
void Run(benchmark::State& state, const CameraMotionOptions& options, int pan_px, bool want_moving,
         bool fresh_frames) {
  const Sequence seq = MakeSequence(pan_px);
  CameraMotionEstimator motion(options);
  cv::Mat decoded;
  double t = 0;
  size_t i = 0;
  int estimated = 0;
  auto next = [&]() -> double {
    const size_t k = i++ % seq.frames.size();
    const cv::Mat* frame = &seq.frames[k];
    if (fresh_frames) {
      seq.frames[k].copyTo(decoded);
      frame = &decoded;
    }
    const double start = ThreadCpuSeconds();
    absl::StatusOr<FrameMotion> m = motion.Next(*frame, seq.boxes[k], t += kDt);
    const double seconds = ThreadCpuSeconds() - start;
    if (!m.ok()) {
      state.SkipWithError(std::string(m.status().message()).c_str());
      return -1;
    }
    estimated += m->estimated ? 1 : 0;
    return seconds;
  };
  // Warm up into the state being measured (a moving camera latches after
  // probe_every + confirm_frames frames).
  for (int k = 0; k < 2 * options.probe_every + options.confirm_frames + 2; ++k) {
    if (next() < 0) return;
  }
  if (motion.moving() != want_moving) {
    state.SkipWithError(want_moving ? "camera not found moving" : "static camera found moving");
    return;
  }
  estimated = 0;
  for (auto _ : state) {
    const double seconds = next();
    if (seconds < 0) return;
    state.SetIterationTime(seconds);
  }
  state.counters["estimated_fraction"] =
      benchmark::Counter(static_cast<double>(estimated) / static_cast<double>(state.iterations()));
}

void BM_StaticCamera(benchmark::State& state) { Run(state, CameraMotionOptions(), 0, false, true); }
BENCHMARK(BM_StaticCamera)->UseManualTime()->Unit(benchmark::kMillisecond);

void BM_StaticCameraColdFrames(benchmark::State& state) { Run(state, CameraMotionOptions(), 0, false, false); }
BENCHMARK(BM_StaticCameraColdFrames)->UseManualTime()->Unit(benchmark::kMillisecond);

void BM_ProbeFrame(benchmark::State& state) {
  CameraMotionOptions o;
  o.probe_every = 1;
  Run(state, o, 0, false, true);
}
BENCHMARK(BM_ProbeFrame)->UseManualTime()->Unit(benchmark::kMillisecond);

void BM_MovingCamera(benchmark::State& state) { Run(state, CameraMotionOptions(), 3, true, true); }
BENCHMARK(BM_MovingCamera)->UseManualTime()->Unit(benchmark::kMillisecond);

void BM_MovingCameraColdFrames(benchmark::State& state) { Run(state, CameraMotionOptions(), 3, true, false); }
BENCHMARK(BM_MovingCameraColdFrames)->UseManualTime()->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace moana::core

int main(int argc, char** argv) {
  cv::setNumThreads(1);
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
