// Collects people as vertical poles (head point, foot point, lean) from a
// stream's frames and detections, for self-calibration (self_calibration.h).
//
// A pole comes from a confident, unoccluded detection. Where frames are given
// the collector keeps a background model (OpenCV MOG2) and takes the pole
// from the principal axis of the foreground pixels inside the box: its two
// ends are the head and foot points, its direction the person's lean in the
// image, which is what makes the focal length observable (the lean lines meet
// at the vertical vanishing point). Without frames, or when the blob is
// unusable (too small, too empty, too full, cut by the image border), the
// pole is the box's centre line (lean unknown).
//
// Which detections are confident is decided at calibration time from the
// collected scores (their upper half), so no detector's score scale is
// assumed; the collector keeps every candidate with its score.
//
// Example (offline, or inside a tracker during its warm-up):
//   PoleCollector poles(768, 576, PoleCollectorOptions{});
//   for (each frame) poles.Add(frame_index, &image, detections, track_ids);
//   MOANA_ASSIGN_OR_RETURN(SelfCalibrationResult cal,
//       SelfCalibrateFromPoles(poles.samples(), 768, 576, SelfCalibrationOptions{}));
//
// Thread-compatible (one stream, one thread at a time).
#ifndef MOANA_CORE_GEOMETRY_POLE_COLLECTOR_H_
#define MOANA_CORE_GEOMETRY_POLE_COLLECTOR_H_

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"
#include "core/common/types.h"
#include "core/geometry/self_calibration.h"

namespace cv {
class Mat;
}

namespace moana::core {

struct PoleCollectorOptions {
  // Take head/foot/lean from foreground blobs when frames are given.
  bool use_frames = true;
  // Frames the background model learns before its blobs are used.
  int warmup_frames = 25;
  // A detection is unoccluded when no other box of the frame covers more than
  // this share of its area (boxes enlarged by `occlusion_margin`).
  double max_covered_share = 0.02;
  double occlusion_margin = 0.1;
  // Boxes closer than this many pixels to the image border are skipped (a
  // cut person is no pole).
  double border_px = 3;
  // Boxes lower than this are skipped (too few pixels for an axis).
  double min_height_px = 24;
  // At most this many samples are kept (the earliest).
  int max_samples = 50000;
  absl::Status Validate() const;
};

class PoleCollector {
 public:
  // INVALID_ARGUMENT options are replaced by the defaults (call
  // options.Validate() first to report them).
  PoleCollector(int image_width, int image_height, const PoleCollectorOptions& options);
  ~PoleCollector();
  PoleCollector(const PoleCollector&) = delete;
  PoleCollector& operator=(const PoleCollector&) = delete;

  // One frame. `image` is BGR 8-bit of the collector's size, or null/empty
  // (then only box poles). `track_ids` is empty or has one id per detection
  // (0 when unknown): poles of one person at several depths help the horizon.
  // Detections with non-finite or non-positive boxes are ignored.
  void Add(int64_t frame_index, const cv::Mat* image, const std::vector<Detection>& detections,
           const std::vector<int64_t>& track_ids);

  const std::vector<PoleSample>& samples() const { return samples_; }
  int64_t frames_seen() const { return frames_seen_; }
  int image_width() const { return width_; }
  int image_height() const { return height_; }

  // The samples in a versioned binary form (the background model is not
  // kept: after Load it learns again from the next frames).
  std::string Save() const;
  // INVALID_ARGUMENT for truncated or foreign bytes, or another image size.
  absl::Status Load(absl::string_view saved);

 private:
  struct Foreground;
  int width_, height_;
  PoleCollectorOptions options_;
  std::unique_ptr<Foreground> foreground_;
  std::vector<PoleSample> samples_;
  int64_t frames_seen_ = 0;
};

}  // namespace moana::core

#endif  // MOANA_CORE_GEOMETRY_POLE_COLLECTOR_H_
