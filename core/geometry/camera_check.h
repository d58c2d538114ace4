// Checks a camera (given as a file or self-calibrated) against the stream's
// own detections before the tracker trusts it. A wrong camera does not fail
// loudly: it puts feet above the horizon or behind the camera, or makes
// people 40 cm or 6 m tall, and the tracker then rejects every detection and
// writes an empty result. The check measures each incoming box with the
// camera (MeasureBox) and, once it has seen enough boxes, decides:
//
//   - usable:   enough boxes can be measured and their heights are those of
//               people (the median in a plausible range, most boxes inside a
//               wider one);
//   - unusable: otherwise; the tracker then drops the camera and tracks in
//               2D, and says why (reason()).
//
//   CameraCheck check(options);
//   for (each frame) {
//     for (const Box& b : boxes) check.Add(camera, b);
//     if (check.state() == CameraCheck::State::kUnusable) { ... 2D ... }
//   }
//
// Determinism: a pure function of the boxes added, in order.
// Thread-compatible.
#ifndef MOANA_CORE_GEOMETRY_CAMERA_CHECK_H_
#define MOANA_CORE_GEOMETRY_CAMERA_CHECK_H_

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "core/common/types.h"
#include "core/geometry/camera.h"

namespace moana::core {

struct CameraCheckOptions {
  // Boxes to see before deciding, >= 1. People in one or two frames suffice
  // to tell a camera that works from one that does not.
  int boxes = 30;
  // Share of the boxes that must be measurable with a height inside
  // [min_height_m, max_height_m] (partly visible people, children and false
  // positives make some implausible even with the right camera), (0, 1].
  double min_plausible_share = 0.6;
  double min_height_m = 0.8;
  double max_height_m = 2.8;
  // Range of the median measured height: a camera whose scale is off by more
  // than about 30 % is rejected.
  double min_median_height_m = 1.2;
  double max_median_height_m = 2.4;

  // INVALID_ARGUMENT naming the field.
  absl::Status Validate() const;
};

class CameraCheck {
 public:
  enum class State { kPending, kUsable, kUnusable };

  explicit CameraCheck(const CameraCheckOptions& options = {});

  // Measures one box with `camera`. After the decision, boxes are ignored.
  void Add(const Camera& camera, const Box& box);

  State state() const { return state_; }
  // Why the camera was found unusable (or what the check saw when usable),
  // in words with the figures; empty while pending.
  const std::string& reason() const { return reason_; }

  int seen() const { return seen_; }
  int measured() const { return measured_; }    // MeasureBox succeeded
  int plausible() const { return plausible_; }  // ... with a plausible height

  // The whole state, for tracker snapshots.
  struct Saved {
    int state = 0, seen = 0, measured = 0, behind_or_above = 0, plausible = 0;
    std::vector<double> heights;
    std::string reason;
  };
  Saved Save() const;
  void Load(const Saved& saved);

 private:
  void Decide();

  CameraCheckOptions options_;
  State state_ = State::kPending;
  int seen_ = 0;
  int measured_ = 0;
  int behind_or_above_ = 0;           // foot above the horizon or behind the camera
  int plausible_ = 0;
  std::vector<double> heights_;       // every measured height, until the decision
  std::string reason_;
};

}  // namespace moana::core

#endif  // MOANA_CORE_GEOMETRY_CAMERA_CHECK_H_
