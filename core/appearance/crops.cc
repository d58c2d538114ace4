#include "core/appearance/crops.h"

#include <cstring>
#include <utility>

#include "absl/strings/str_cat.h"
#include "opencv2/imgcodecs.hpp"

namespace moana::core {

absl::StatusOr<std::vector<cv::Mat>> MakeCrops(const FeatureExtractor& extractor,
                                               const cv::Mat& bgr,
                                               absl::Span<const Detection> detections,
                                               double scale) {
  std::vector<cv::Mat> crops;
  crops.reserve(detections.size());
  for (size_t i = 0; i < detections.size(); ++i) {
    absl::StatusOr<cv::Mat> patch = extractor.MakeTemplate(bgr, detections[i].box, scale);
    if (!patch.ok()) {
      return absl::Status(patch.status().code(),
                          absl::StrCat("detections[", i, "]: ", patch.status().message()));
    }
    crops.push_back(*std::move(patch));
  }
  return crops;
}

std::string CropBytes(const cv::Mat& patch) {
  std::string bytes;
  const size_t row_bytes = static_cast<size_t>(patch.cols) * 3;
  bytes.resize(row_bytes * patch.rows);
  for (int y = 0; y < patch.rows; ++y) {
    std::memcpy(&bytes[y * row_bytes], patch.ptr<uint8_t>(y), row_bytes);
  }
  return bytes;
}

int ReducedDecodeFactor(absl::Span<const Detection> detections, const AppearanceOptions& options,
                        double min_ratio, int max_factor) {
  int factor = 1;
  for (int f = 2; f <= max_factor; f *= 2) {
    bool fits = true;
    for (const Detection& d : detections) {
      if (d.box.width / f < min_ratio * options.template_width ||
          d.box.height / f < min_ratio * options.template_height) {
        fits = false;
        break;
      }
    }
    if (!fits) break;
    factor = f;
  }
  return factor;
}

int ReducedDecodeFlag(int factor) {
  switch (factor) {
    case 2:
      return cv::IMREAD_REDUCED_COLOR_2;
    case 4:
      return cv::IMREAD_REDUCED_COLOR_4;
    case 8:
      return cv::IMREAD_REDUCED_COLOR_8;
    default:
      return cv::IMREAD_COLOR;
  }
}

}  // namespace moana::core
