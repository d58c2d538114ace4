// Fuzz target: the three calibration parsers (LoadCamera's recognition of a
// file, "moana-camera v1", PETS 2009 Tsai XML, TownCentre .ci), then what
// the tracker does with an accepted camera: measure boxes, serialise and
// parse again, track one frame.
//
// Input: byte 0 picks the entry point; the rest is the calibration text.
#include <cmath>
#include <cstdint>
#include <memory>
#include <string>

#include "absl/strings/str_cat.h"
#include "core/geometry/camera.h"
#include "core/geometry/towncentre_camera.h"
#include "core/geometry/tsai_camera.h"
#include "core/tracker/tracker.h"
#include "tests/fuzz/fuzz_support.h"

namespace {

using moana::core::Camera;

constexpr auto kInvalid = absl::StatusCode::kInvalidArgument;

void Exercise(const Camera& camera) {
  const moana::core::Box boxes[] = {
      {100, 100, 40, 100}, {0, 0, 1, 1}, {300, 400, 80, 200}, {-50, 1000, 10, 30}};
  for (const moana::core::Box& b : boxes) {
    absl::StatusOr<moana::core::BoxGeometry> g = moana::core::MeasureBox(camera, b);
    moana::fuzz::CheckError(g.status(), "MeasureBox", {kInvalid});
    if (g.ok()) {
      moana::fuzz::Check(std::isfinite(g->foot_m.x()) && std::isfinite(g->foot_m.y()) &&
                             std::isfinite(g->height_m) && std::isfinite(g->width_m) &&
                             std::isfinite(g->depth_m),
                         "MeasureBox returned OK with a non-finite measurement");
    }
  }
  // A camera we accept writes a text we accept.
  const std::string text = camera.Serialize();
  absl::StatusOr<std::unique_ptr<Camera>> again = moana::core::ParseCamera(text, "serialized");
  moana::fuzz::Check(again.ok(), "the serialized camera does not parse again: " +
                                     again.status().ToString() + "\n" + text);

  moana::core::TrackerOptions options = moana::core::TrackerOptions::Tuned();
  options.use_appearance = false;
  options.frame_rate_hz = 10;
  std::shared_ptr<const Camera> shared(std::move(*again));
  absl::StatusOr<std::unique_ptr<moana::core::Tracker>> tracker =
      moana::core::Tracker::Create(options, shared);
  moana::fuzz::Check(tracker.ok(), "no tracker for an accepted camera: " +
                                       tracker.status().ToString());
  for (int f = 1; f <= 3; ++f) {
    moana::core::FrameInput in;
    in.frame_index = f;
    in.timestamp_s = f * 0.1;
    for (const moana::core::Box& b : boxes) in.detections.push_back({b, 50, -1});
    absl::StatusOr<moana::core::StepResult> step = (*tracker)->Step(in);
    moana::fuzz::CheckError(step.status(), "Tracker::Step", {kInvalid});
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  moana::fuzz::Input in(data, size);
  const uint8_t entry = in.Byte() % 4;
  const std::string text = in.Rest();
  absl::StatusOr<std::unique_ptr<Camera>> camera;
  switch (entry) {
    case 0: {
      const std::string path = moana::fuzz::WriteScratchFile(text, "-camera");
      camera = moana::core::LoadCamera(path);
      break;
    }
    case 1:
      camera = moana::core::ParseCamera(text, "fuzz.cam");
      break;
    case 2: {
      absl::StatusOr<moana::core::TsaiParameters> p =
          moana::core::ParsePetsTsaiXml(text, "View_001.xml");
      moana::fuzz::CheckError(p.status(), "ParsePetsTsaiXml", {kInvalid});
      if (!p.ok()) return 0;
      camera = moana::core::MakeTsaiCamera(*p, moana::core::PetsMotToTsaiMm(), "tsai fuzz");
      break;
    }
    default: {
      absl::StatusOr<moana::core::BrownCameraParameters> p =
          moana::core::ParseTownCentreCi(text, "fuzz.ci");
      moana::fuzz::CheckError(p.status(), "ParseTownCentreCi", {kInvalid});
      if (!p.ok()) return 0;
      camera = moana::core::MakeBrownCamera(*p, 1920, 1080, "towncentre fuzz");
      break;
    }
  }
  moana::fuzz::CheckError(camera.status(), "camera", {kInvalid});
  if (camera.ok()) Exercise(**camera);
  return 0;
}
