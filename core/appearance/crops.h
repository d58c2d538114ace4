// Crops mode and reduced-scale decoding: the appearance template patch of
// every detection of a frame, made once where the frame is decoded (the
// client, `moana track --crops`, or the server decoding at reduced scale),
// so that the tracker never needs the frame itself.
//
//   FeatureExtractor extractor(tracker_options.appearance);
//   MOANA_ASSIGN_OR_RETURN(std::vector<cv::Mat> crops,
//                          MakeCrops(extractor, frame_bgr, detections));
//   input.crops = std::move(crops);           // FrameInput, core/tracker/tracker.h
//   input.image_size = frame_bgr.size();
//
// Every caller goes through MakeCrops, so the client's crops, the offline
// tool's and the server's are the same bytes for the same decoded frame.
// Thread-safe (pure functions; FeatureExtractor is read only).
#ifndef MOANA_CORE_APPEARANCE_CROPS_H_
#define MOANA_CORE_APPEARANCE_CROPS_H_

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/types/span.h"
#include "core/appearance/appearance_model.h"
#include "core/common/types.h"
#include "opencv2/core.hpp"

namespace moana::core {

// The template patch (FeatureExtractor::MakeTemplate) of each detection's
// box, in the detections' order. `scale`: `bgr`'s size over the frame's
// (1, or 0.5 / 0.25 for a frame decoded at reduced scale); the boxes are in
// frame pixels. Errors as MakeTemplate's, prefixed with "detections[i]".
absl::StatusOr<std::vector<cv::Mat>> MakeCrops(const FeatureExtractor& extractor,
                                               const cv::Mat& bgr,
                                               absl::Span<const Detection> detections,
                                               double scale = 1.0);

// The bytes of a patch as the protocol carries them (moana.v1.Detection.crop):
// rows top to bottom, pixels left to right, B, G, R, no padding:
// width x height x 3 bytes. `patch` must be CV_8UC3.
std::string CropBytes(const cv::Mat& patch);

// Reduced-scale decoding: the largest factor f in {1, 2, ... max_factor}
// (powers of two: libjpeg's DCT scaling, cv::IMREAD_REDUCED_COLOR_2/4/8)
// such that every detection's box, at 1/f of its size, still spans
// min_ratio x the template in both directions (min_ratio 1: every template
// cell still has at least one source pixel, so the patch loses no detail
// the template could hold). 1 when a box is too small or max_factor < 2. A
// frame without detections gets max_factor (nothing is extracted).
int ReducedDecodeFactor(absl::Span<const Detection> detections, const AppearanceOptions& options,
                        double min_ratio, int max_factor);

// The cv::imread / cv::imdecode flag that decodes at 1/factor (1, 2, 4 or 8;
// anything else decodes at full size): IMREAD_COLOR, IMREAD_REDUCED_COLOR_2...
int ReducedDecodeFlag(int factor);

}  // namespace moana::core

#endif  // MOANA_CORE_APPEARANCE_CROPS_H_
