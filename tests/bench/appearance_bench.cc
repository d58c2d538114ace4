// Appearance model hot paths: Similarity (eq. 10) per kernel and n, Update
// (eqs. 8-9) per kernel, and feature extraction of a 100 x 250 px box from a
// 768 x 576 frame. 64 x 64 template, RGB + LBP (the paper's configuration).
//
//   build-*/tests/appearance_bench --benchmark_filter=Similarity
#include <benchmark/benchmark.h>

#include <cstdio>
#include <optional>
#include <vector>

#include "core/appearance/appearance_kernels.h"
#include "core/appearance/appearance_model.h"
#include "opencv2/imgproc.hpp"

namespace moana::core {
namespace {

namespace ai = appearance_internal;

const Box kBox{300, 200, 100, 250};

cv::Mat Frame(uint64_t seed, int noise) {
  cv::RNG rng(seed);
  cv::Mat small(18, 24, CV_8UC3);
  rng.fill(small, cv::RNG::UNIFORM, 0, 256);
  cv::Mat frame;
  cv::resize(small, frame, cv::Size(768, 576), 0, 0, cv::INTER_CUBIC);
  if (noise > 0) {
    cv::Mat n(frame.size(), CV_8UC3);
    rng.fill(n, cv::RNG::UNIFORM, 0, noise);
    frame += n;
  }
  return frame;
}

Observation Extract(const AppearanceOptions& o, const cv::Mat& frame) {
  return *FeatureExtractor(o).Extract(frame, kBox, {});
}

// A model whose every visible cell holds n samples (noisy views).
AppearanceModel FullModel(AppearanceOptions o) {
  const bool adaptive = o.adaptive_update, spatial = o.spatial_weighting;
  o.adaptive_update = false;
  o.spatial_weighting = false;
  AppearanceModel model(o);
  common::Rng rng(1);
  for (int i = 0; i < o.samples; ++i) model.Update(Extract(o, Frame(7, 1 + 3 * i % 40)), rng);
  o.adaptive_update = adaptive;
  o.spatial_weighting = spatial;
  return *AppearanceModel::Deserialize(model.Serialize(), o);
}

bool UseKernel(benchmark::State& state, int index) {
  const auto kernel = static_cast<ai::Kernel>(index);
  if (!ai::KernelSupported(kernel)) {
    state.SkipWithError("kernel not supported on this CPU");
    return false;
  }
  ai::SetKernelForTesting(kernel);
  state.SetLabel(ai::KernelName(kernel));
  return true;
}

void BM_Similarity(benchmark::State& state) {
  if (!UseKernel(state, static_cast<int>(state.range(0)))) return;
  AppearanceOptions o;
  o.samples = static_cast<int>(state.range(1));
  const AppearanceModel model = FullModel(o);
  const Observation obs = Extract(o, Frame(7, 20));
  double sum = 0;
  for (auto _ : state) {
    sum += model.Similarity(obs);
    benchmark::DoNotOptimize(sum);
  }
  ai::SetKernelForTesting(std::nullopt);
}
BENCHMARK(BM_Similarity)
    ->ArgsProduct({{0, 1, 2}, {21, 75, 90}})
    ->ArgNames({"kernel", "n"})
    ->Unit(benchmark::kMicrosecond);

void BM_Update(benchmark::State& state) {
  if (!UseKernel(state, static_cast<int>(state.range(0)))) return;
  AppearanceOptions o;
  o.samples = static_cast<int>(state.range(1));
  o.use_gradient = state.range(2) != 0;
  if (state.range(2) == 2) o.tau_gradient = 20;  // unequal taus: general path
  AppearanceModel model = FullModel(o);
  std::vector<Observation> obs;
  for (int i = 0; i < 8; ++i) obs.push_back(Extract(o, Frame(7, 10 + 5 * i)));
  common::Rng rng(3);
  size_t i = 0;
  for (auto _ : state) {
    model.Update(obs[i++ % obs.size()], rng);
    benchmark::ClobberMemory();
  }
  ai::SetKernelForTesting(std::nullopt);
}
BENCHMARK(BM_Update)
    ->ArgsProduct({{0, 1, 2}, {21}, {0, 1, 2}})
    ->ArgNames({"kernel", "n", "grad"})
    ->Unit(benchmark::kMicrosecond);

void BM_Extract(benchmark::State& state) {
  AppearanceOptions o;
  o.use_gradient = state.range(0) != 0;
  o.representation = state.range(1) ? AppearanceOptions::Representation::kHistogram
                                     : AppearanceOptions::Representation::kPixelTemplate;
  o.area_resize = state.range(2) != 0;
  const FeatureExtractor extractor(o);
  const cv::Mat frame = Frame(7, 20);
  const std::vector<Box> occluders = {Box{350, 380, 100, 250}};
  for (auto _ : state) {
    auto obs = extractor.Extract(frame, kBox, occluders);
    benchmark::DoNotOptimize(obs);
  }
}
BENCHMARK(BM_Extract)
    ->ArgsProduct({{0, 1}, {0, 1}, {0, 1}})
    ->ArgNames({"grad", "hist", "area"})->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace moana::core

BENCHMARK_MAIN();
