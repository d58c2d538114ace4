// Rendering speed of `moana synth` presets: whole sequences (simulation,
// rendering, JPEG encoding, files) into a temporary folder. The per-frame
// time is the "ms_per_frame" counter.
//
//   build/tests/synth_bench --benchmark_filter=Render
#include <algorithm>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <string>

#include <benchmark/benchmark.h>

#include "core/synth/synth.h"

namespace moana::core {
namespace {

void RenderPreset(benchmark::State& state, const char* preset, int frames, bool images) {
  absl::StatusOr<SynthOptions> options = SynthPreset(preset);
  if (!options.ok()) {
    state.SkipWithError(std::string(options.status().message()).c_str());
    return;
  }
  options->frames = frames;
  options->overwrite = true;
  options->write_images = images;
  const std::string dir =
      (std::filesystem::temp_directory_path() / (std::string("moana_synth_bench_") + preset)).string();
  double wall_s = 0;
  for (auto _ : state) {
    const auto t0 = std::chrono::steady_clock::now();
    const absl::Status status = GenerateSequence(*options, dir);
    wall_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (!status.ok()) {
      state.SkipWithError(std::string(status.message()).c_str());
      break;
    }
  }
  state.SetItemsProcessed(state.iterations() * frames);
  // Wall milliseconds per frame (the machine's load shows in it; the CPU
  // column is the steadier figure).
  state.counters["ms_per_frame"] = 1e3 * wall_s / std::max<int64_t>(1, state.iterations() * frames);
  std::error_code ec;
  std::filesystem::remove_all(dir, ec);
}

void BM_RenderCi(benchmark::State& state) { RenderPreset(state, "ci", 60, true); }
void BM_RenderPets(benchmark::State& state) { RenderPreset(state, "pets", 100, true); }
void BM_RenderTud(benchmark::State& state) { RenderPreset(state, "tud", 100, true); }
void BM_RenderOcclusion(benchmark::State& state) { RenderPreset(state, "occlusion", 100, true); }
void BM_RenderCrowd(benchmark::State& state) { RenderPreset(state, "crowd", 25, true); }
void BM_SimulatePetsNoImages(benchmark::State& state) { RenderPreset(state, "pets", 795, false); }

BENCHMARK(BM_RenderCi)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RenderPets)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RenderTud)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RenderOcclusion)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RenderCrowd)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_SimulatePetsNoImages)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace moana::core

BENCHMARK_MAIN();
