// Per-frame cost of CameraMotionEstimator::Next on 768x576 frames (PETS size)
// with four detection boxes, default options (work_width 320, probe_every 10):
//   StaticCamera:  the average a fixed camera pays (9 frames of bookkeeping,
//                  1 probe), the figure that must stay under ~0.05 ms;
//   ProbeFrame:    one probe (downscale, corners, flow, fit) alone;
//   MovingCamera:  a panning camera, every frame estimated (what BoT-SORT's
//                  GMC pays on every frame).
// Frames are generated, noised and JPEG-compressed beforehand; the loop times
// Next() only.
//
//   build-*/tests/camera_motion_bench --benchmark_repetitions=5
#include <benchmark/benchmark.h>

#include <cstdio>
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

void Run(benchmark::State& state, const CameraMotionOptions& options, int pan_px, bool want_moving) {
  const Sequence seq = MakeSequence(pan_px);
  CameraMotionEstimator motion(options);
  double t = 0;
  size_t i = 0;
  int estimated = 0;
  auto next = [&]() {
    const size_t k = i++ % seq.frames.size();
    absl::StatusOr<FrameMotion> m = motion.Next(seq.frames[k], seq.boxes[k], t += kDt);
    if (!m.ok()) {
      state.SkipWithError(std::string(m.status().message()).c_str());
      return false;
    }
    estimated += m->estimated ? 1 : 0;
    return true;
  };
  // Warm up into the state being measured (a moving camera latches after
  // probe_every + confirm_frames frames).
  for (int k = 0; k < 2 * options.probe_every + options.confirm_frames + 2; ++k) {
    if (!next()) return;
  }
  if (motion.moving() != want_moving) {
    state.SkipWithError(want_moving ? "camera not found moving" : "static camera found moving");
    return;
  }
  estimated = 0;
  for (auto _ : state) {
    if (!next()) return;
  }
  state.counters["estimated_fraction"] =
      benchmark::Counter(static_cast<double>(estimated) / static_cast<double>(state.iterations()));
}

void BM_StaticCamera(benchmark::State& state) { Run(state, CameraMotionOptions(), 0, false); }
BENCHMARK(BM_StaticCamera)->Unit(benchmark::kMillisecond);

void BM_ProbeFrame(benchmark::State& state) {
  CameraMotionOptions o;
  o.probe_every = 1;
  Run(state, o, 0, false);
}
BENCHMARK(BM_ProbeFrame)->Unit(benchmark::kMillisecond);

void BM_MovingCamera(benchmark::State& state) { Run(state, CameraMotionOptions(), 3, true); }
BENCHMARK(BM_MovingCamera)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace moana::core

BENCHMARK_MAIN();
