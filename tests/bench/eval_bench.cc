// Cost of scoring one sequence with EvaluateSequence (CLEAR + Identity + HOTA)
// on synthetic data: `people` walking for 800 frames, results jittered with a
// few id changes.
#include <benchmark/benchmark.h>

#include <cstdint>
#include <vector>

#include "core/eval/mot_metrics.h"

namespace moana::core::eval {
namespace {

void MakeSequence(int people, int frames, std::vector<MotRow>& gt, std::vector<MotRow>& res) {
  uint32_t seed = 7;
  auto jitter = [&]() {
    seed = seed * 1664525u + 1013904223u;
    return static_cast<double>(seed >> 8) / static_cast<double>(1u << 24) - 0.5;
  };
  for (int t = 1; t <= frames; ++t) {
    for (int p = 0; p < people; ++p) {
      MotRow g;
      g.frame = t;
      g.id = p + 1;
      g.box = Box{40.0 * (p % 20) + 0.5 * t * ((p % 3) - 1), 60.0 * (p / 20) + 0.2 * t, 30, 80};
      gt.push_back(g);
      MotRow r = g;
      r.id = p + 1 + 1000 * (t / 200);  // an id change every 200 frames
      r.box.left += 6 * jitter();
      r.box.top += 10 * jitter();
      res.push_back(r);
    }
  }
}

void BM_EvaluateSequence(benchmark::State& state) {
  std::vector<MotRow> gt, res;
  MakeSequence(static_cast<int>(state.range(0)), 800, gt, res);
  for (auto _ : state) {
    auto m = EvaluateSequence(gt, res);
    benchmark::DoNotOptimize(m);
  }
  state.SetItemsProcessed(state.iterations() * static_cast<int64_t>(gt.size()));
}
BENCHMARK(BM_EvaluateSequence)->Arg(6)->Arg(20)->Arg(50)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace moana::core::eval

BENCHMARK_MAIN();
