// What the server spends on a frame's pixels in each mode (issue 14):
// decoding a PETS09-S2L1 JPEG from memory at full size, 1/2 and 1/4
// (libjpeg DCT scaling, cv::IMREAD_REDUCED_COLOR_2/4), making a frame's
// crops (the client's or the reduced-decode server's cost), and extraction
// of one detection's observation from the frame or from its crop. Also
// prints the bytes a frame takes on the wire as JPEG and as raw crops.
//
//   build/tests/decode_bench [--benchmark_filter=Decode]
// Needs ../shared/data/PETS09-S2L1 (MOANA_DATA_DIR); skips without it.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "core/appearance/appearance_model.h"
#include "core/appearance/crops.h"
#include "core/mot/mot_io.h"
#include "opencv2/imgcodecs.hpp"

namespace moana::core {
namespace {

struct Pets {
  bool ok = false;
  std::vector<std::string> jpegs;             // every frame's file bytes
  std::vector<std::vector<Detection>> dets;   // per frame
};

const Pets& LoadPets() {
  static const Pets pets = [] {
    Pets p;
    absl::StatusOr<Sequence> seq = LoadSequence(std::string(MOANA_DATA_DIR) + "/PETS09-S2L1");
    if (!seq.ok()) return p;
    std::map<int, std::vector<Detection>> by_frame;
    for (const MotRow& r : seq->detections) by_frame[r.frame].push_back({r.box, r.conf, -1});
    for (int f = 1; f <= seq->info.seq_length; ++f) {
      std::ifstream in(FramePath(*seq, f), std::ios::binary);
      std::ostringstream ss;
      ss << in.rdbuf();
      p.jpegs.push_back(ss.str());
      p.dets.push_back(by_frame[f]);
    }
    p.ok = !p.jpegs.empty();
    return p;
  }();
  return pets;
}

cv::Mat Decode(const std::string& bytes, int factor) {
  const cv::Mat raw(1, static_cast<int>(bytes.size()), CV_8UC1, const_cast<char*>(bytes.data()));
  return cv::imdecode(raw, ReducedDecodeFlag(factor));
}

void BM_Decode(benchmark::State& state) {
  const Pets& pets = LoadPets();
  if (!pets.ok) return state.SkipWithError("PETS09-S2L1 not found");
  const int factor = static_cast<int>(state.range(0));
  size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(Decode(pets.jpegs[i], factor));
    i = (i + 1) % pets.jpegs.size();
  }
}
BENCHMARK(BM_Decode)->Arg(1)->Arg(2)->Arg(4)->Unit(benchmark::kMicrosecond);

// A frame's crops from the full-size frame (crops mode: the client's cost).
void BM_MakeCropsPerFrame(benchmark::State& state) {
  const Pets& pets = LoadPets();
  if (!pets.ok) return state.SkipWithError("PETS09-S2L1 not found");
  const int factor = static_cast<int>(state.range(0));
  const FeatureExtractor extractor{AppearanceOptions()};
  std::vector<cv::Mat> frames;
  for (size_t f = 0; f < 50; ++f) frames.push_back(Decode(pets.jpegs[f], factor));
  size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(MakeCrops(extractor, frames[i], pets.dets[i], 1.0 / factor));
    i = (i + 1) % frames.size();
  }
}
BENCHMARK(BM_MakeCropsPerFrame)->Arg(1)->Arg(2)->Arg(4)->Unit(benchmark::kMicrosecond);

// One box's observation from the frame (arg 0) or from its crop (arg 1).
void BM_Extract(benchmark::State& state) {
  const Pets& pets = LoadPets();
  if (!pets.ok) return state.SkipWithError("PETS09-S2L1 not found");
  const FeatureExtractor extractor{AppearanceOptions()};
  const cv::Mat frame = Decode(pets.jpegs[0], 1);
  const Box box = pets.dets[0][0].box;
  const cv::Mat crop = *extractor.MakeTemplate(frame, box);
  const bool from_crop = state.range(0) == 1;
  for (auto _ : state) {
    benchmark::DoNotOptimize(from_crop ? extractor.ExtractFromTemplate(crop, frame.size(), box, {})
                                       : extractor.Extract(frame, box, {}));
  }
}
BENCHMARK(BM_Extract)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);

void PrintWireBytes() {
  const Pets& pets = LoadPets();
  if (!pets.ok) return;
  double jpeg = 0, crops = 0;
  for (size_t f = 0; f < pets.jpegs.size(); ++f) {
    jpeg += static_cast<double>(pets.jpegs[f].size());
    crops += static_cast<double>(pets.dets[f].size()) * 64 * 64 * 3;
  }
  const double n = static_cast<double>(pets.jpegs.size());
  std::printf("PETS09-S2L1, %zu frames: image bytes per frame: JPEG %.0f, raw 64x64 crops %.0f "
              "(%.2f detections per frame)\n",
              pets.jpegs.size(), jpeg / n, crops / n, crops / n / (64 * 64 * 3));
  // What encoded crops would weigh (not a protocol format; the figure for
  // choosing one), over the first 100 frames.
  const FeatureExtractor extractor{AppearanceOptions()};
  double png = 0, jpeg90 = 0, jpeg75 = 0;
  const size_t frames = std::min<size_t>(100, pets.jpegs.size());
  for (size_t f = 0; f < frames; ++f) {
    const cv::Mat frame = Decode(pets.jpegs[f], 1);
    const std::vector<cv::Mat> made = *MakeCrops(extractor, frame, pets.dets[f]);
    for (const cv::Mat& crop : made) {
      std::vector<uchar> out;
      cv::imencode(".png", crop, out);
      png += static_cast<double>(out.size());
      cv::imencode(".jpg", crop, out, {cv::IMWRITE_JPEG_QUALITY, 90});
      jpeg90 += static_cast<double>(out.size());
      cv::imencode(".jpg", crop, out, {cv::IMWRITE_JPEG_QUALITY, 75});
      jpeg75 += static_cast<double>(out.size());
    }
  }
  const double m = static_cast<double>(frames);
  std::printf("encoded crops, bytes per frame (frames 1-%zu): PNG %.0f, JPEG q90 %.0f, JPEG q75 "
              "%.0f\n",
              frames, png / m, jpeg90 / m, jpeg75 / m);
}

}  // namespace
}  // namespace moana::core

int main(int argc, char** argv) {
  moana::core::PrintWireBytes();
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  return 0;
}
