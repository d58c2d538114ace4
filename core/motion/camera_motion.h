// Camera-motion detection and compensation for 2D association (BoT-SORT's
// "GMC": sparse optical flow of background corners, a RANSAC similarity fit).
//
// One CameraMotionEstimator follows one camera stream. It answers two
// questions per frame: does this camera move at all (moving()), and, when it
// does, which 2D similarity maps the previous frame's pixels to this one's
// (FrameMotion::affine), so the tracker can warp its predicted boxes before
// matching them with this frame's detections.
//
//   CameraMotionEstimator motion(options);            // options.Validate() first
//   for (each frame) {
//     MOANA_ASSIGN_OR_RETURN(FrameMotion m, motion.Next(bgr, detection_boxes, t));
//     if (m.estimated) WarpPredictions(m.affine);     // previous frame -> this frame
//   }
//
// Cost model. Most cameras are fixed, and the tracker runs at ~0.4 ms/frame,
// so a static camera must pay almost nothing. The estimator therefore has
// three states:
//   static:  most frames cost nothing (a counter and a timestamp check). Every
//            `probe_every` frames it probes: the frame is downscaled, its
//            background corners are tracked from the frame kept at the last
//            probe, and the fitted motion's background displacement is turned
//            into a speed (fraction of the image diagonal per second).
//   suspect: a probe was faster than `moving_threshold`, or lost corners it
//            should have followed (a pan too fast for the flow over a whole
//            probe interval). Every frame is now estimated against the
//            previous one (and reported: the tracker gets compensation at
//            once); `confirm_frames` consecutive fast estimates make the
//            camera moving, any slow or failed one returns to static.
//            This is the hysteresis: one noisy probe costs a few frames of full
//            estimation, never a false "moving".
//   moving:  every frame is estimated against the previous one, for good. The
//            state latches because a camera that has moved once is hand-held,
//            vehicle-borne or PTZ: it will move again, and falling back to
//            probing would leave up to `probe_every` frames uncompensated at the
//            start of the next move (and make the association's motion model
//            switch on and off).
//
// Foreground: corners are detected outside this frame's detection boxes (grown
// by `box_margin`), so walking people do not drag the estimate; corners that
// a person walks over afterwards are RANSAC outliers. Illumination: every
// downscaled frame is brought to one mean and contrast before the flow, so a
// light switched on or an exposure step does not read as motion.
//
// Measured on 768x576 frames, one core of a shared 2-core VM (tests/bench/
// camera_motion_bench.cc): static camera ~0.05 ms/frame on average, one probe
// ~0.45 ms, a per-frame estimate (moving) ~0.6 ms.
//
// Determinism: the same options and inputs give the same outputs, bit for bit,
// on one machine and OpenCV build. No global state is read or written:
// OpenCV's RANSAC (cv::estimateAffinePartial2D with cv::RANSAC) seeds its own
// local cv::RNG with a constant on every call (OpenCV 4.6,
// modules/calib3d/src/ptsetreg.cpp), and corner detection breaks ties by
// position. Different SIMD paths of OpenCV (another CPU) may differ in the last
// bits. A Serialize/Deserialize round trip continues bit-identically.
//
// Thread-safety: thread-compatible; an estimator is owned by one stream.
#ifndef MOANA_CORE_MOTION_CAMERA_MOTION_H_
#define MOANA_CORE_MOTION_CAMERA_MOTION_H_

#include <cstdint>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/common/types.h"
#include "opencv2/core.hpp"

namespace moana::core {

struct CameraMotionOptions {
  // Width (px) frames are downscaled to, in grey, before any work; the height
  // keeps the aspect ratio. Frames no wider are used at full size. 32..4096.
  // 320 keeps a 768x576 estimate near 0.6 ms while the fitted motion is still
  // right to ~0.05 full-resolution px (tests).
  int work_width = 320;
  // While static, a full estimate (a probe) every this many frames, against
  // the frame kept at the previous probe; the frames between cost nothing.
  // >= 1. 1 estimates every frame (no saving).
  int probe_every = 10;
  // Speed of the background above which the camera counts as moving: median
  // background displacement between the two compared frames, as a fraction of
  // the image diagonal, divided by the time between them (1/s). > 0.
  // Per second, not per frame or per probe, so that one value means the same
  // at 7 and 30 Hz and for any probe_every. 0.005/s is 4.8 px/s on a 768x576
  // frame (0.7 px per frame at 7 Hz): JPEG noise and illumination drift
  // measure well below 1 px/s, a slow pan or a hand-held camera well above.
  double moving_threshold = 0.005;
  // Hysteresis: after a fast (or lost) probe, this many consecutive
  // per-frame estimates must also be fast before moving() turns true. 0: a
  // fast probe alone decides (a lost one still needs one fast estimate).
  // 0..1000.
  int confirm_frames = 2;

  // Background corners (cv::goodFeaturesToTrack, min-eigenvalue score) on
  // the downscaled frame. Corners are detected once and then followed: the
  // inliers of each fit, where the flow put them and outside this frame's
  // boxes, are the next estimate's corners; detection runs again only when
  // fewer than half the wanted number survive (it costs more than the flow).
  // Per-frame estimates (suspect, moving) want `max_features`; static probes
  // only decide "moved or not", and want `probe_features`, which keeps a probe
  // near 0.45 ms on 768x576 (one core).
  int max_features = 100;                 // 3..10000
  int probe_features = 40;                // 3..max_features
  double feature_quality = 0.01;          // relative to the best corner, (0, 1)
  double min_feature_distance_px = 8;     // work-resolution px, > 0
  // Detection boxes are grown by this fraction of their width and height on
  // each side before their corners are masked out (boxes are loose around the
  // limbs). >= 0.
  double box_margin = 0.1;

  // Pyramidal Lucas-Kanade (cv::calcOpticalFlowPyrLK).
  // The window's area sets the flow's cost; 11 px at 320 wide is 26 px at
  // 768 wide, plenty of texture for a corner.
  int lk_window_px = 11;                  // odd, 5..101, work-resolution px
  int lk_pyramid_levels = 3;              // 0..8; reach ~ window x 2^levels / 2

  // RANSAC inlier threshold of the similarity fit, work-resolution px. > 0.
  double ransac_threshold_px = 1.0;
  // Fewer inliers than this: no estimate. 3..probe_features.
  int min_inliers = 12;

  // INVALID_ARGUMENT naming the field and its value when one is out of range.
  absl::Status Validate() const;
};

// The camera motion from the previous frame given to Next() to this one.
struct FrameMotion {
  // True when `affine` is a measured previous -> this frame motion: every
  // frame while suspect or moving (and static probes when probe_every is 1).
  // False on the first frame, on static frames (probes included: a probe
  // spans several frames), and when too few background corners were tracked
  // or fitted.
  bool estimated = false;
  // Maps previous-frame full-resolution pixel coordinates (pixel centres at
  // integers) to this frame's: [x'; y'] = affine * [x; y; 1]. A similarity
  // (rotation, uniform scale, translation) measured on the downscaled frame.
  // Identity when not estimated.
  Eigen::Matrix<double, 2, 3> affine = Eigen::Matrix<double, 2, 3>::Identity();
  // The measurement behind the figures below: 0 when nothing was measured
  // this frame, 1 for a previous -> this frame estimate, the probe interval
  // for a static probe (whose figures are filled though `estimated` is false).
  int span_frames = 0;
  // RANSAC inliers of the fit (0 when no fit was made).
  int inliers = 0;
  // Median, over the inliers, of how far the fitted motion moves a background
  // corner between the two compared frames (full-resolution px).
  double displacement_px = 0;
};

class CameraMotionEstimator {
 public:
  // `options` must be valid (Validate()); Next() returns its error otherwise.
  explicit CameraMotionEstimator(const CameraMotionOptions& options);
  // Move-only: its cv::Mat buffers are reused in place, so a shallow copy
  // would write into the original's frames. Serialize() makes a deep copy.
  CameraMotionEstimator(const CameraMotionEstimator&) = delete;
  CameraMotionEstimator& operator=(const CameraMotionEstimator&) = delete;
  CameraMotionEstimator(CameraMotionEstimator&&) = default;
  CameraMotionEstimator& operator=(CameraMotionEstimator&&) = default;

  // Feeds the next frame of the stream. `bgr`: 8-bit 3-channel frame, every
  // frame the size of the first. `boxes`: this frame's detections (their
  // pixels are foreground; boxes may extend outside the image). `timestamp_s`:
  // finite and non-decreasing (a repeated timestamp gives a speed no vote in
  // the moving decision). Returns the motion from the previous frame given to
  // Next() to this one (see FrameMotion); once moving() is true every frame is
  // measured (estimated unless too few corners fit). INVALID_ARGUMENT, naming `bgr`, `boxes[i]`, `timestamp_s` or
  // the option, with the state unchanged; INTERNAL if OpenCV fails.
  absl::StatusOr<FrameMotion> Next(const cv::Mat& bgr, const std::vector<Box>& boxes,
                                   double timestamp_s);

  // Whether the camera has been found moving (latched: once true, stays true).
  bool moving() const { return state_ == State::kMoving; }

  // The whole state (the kept downscaled frame and its corners, counters,
  // timestamps) in a versioned, checksummed binary form for tracker
  // snapshots. Deserialize: INVALID_ARGUMENT on truncated, corrupted or
  // foreign bytes, or options whose work_width does not match the stored
  // frame; the result continues exactly as the serialized estimator would.
  std::string Serialize() const;
  static absl::StatusOr<CameraMotionEstimator> Deserialize(absl::string_view bytes,
                                                           const CameraMotionOptions& options);

 private:
  enum class State : uint8_t { kEmpty = 0, kStatic = 1, kSuspect = 2, kMoving = 3 };

  // One downscaled grey frame with the background corners to follow from it.
  struct Kept {
    cv::Mat grey;                      // CV_8UC1, work size
    std::vector<cv::Mat> pyramid;      // of `grey`, with derivatives (not serialized: rebuilt)
    std::vector<cv::Point2f> corners;  // work-resolution px
    double timestamp_s = 0;
    int64_t frame_index = 0;
  };
  // The result of fitting the kept frame to the current one.
  struct Fit {
    bool ok = false;
    Eigen::Matrix<double, 2, 3> affine = Eigen::Matrix<double, 2, 3>::Identity();
    int inliers = 0;
    double displacement_px = 0;
    std::vector<cv::Point2f> inlier_corners;  // where the inliers are now, work px
  };

  absl::Status CheckInput(const cv::Mat& bgr, const std::vector<Box>& boxes,
                          double timestamp_s) const;
  // Fills `into` with the downscaled grey frame and its pyramid, no corners
  // yet, reusing its buffers (throws cv::Exception, as do the two below).
  void Prepare(const cv::Mat& bgr, double timestamp_s, int64_t frame_index, Kept& into);
  void BuildPyramid(Kept& kept) const;
  // Tracks kept_'s corners into `current` and fits the similarity.
  Fit Estimate(const Kept& current) const;
  // Gives `current` the corners the next estimate starts from: `survivors`
  // outside `boxes`, or freshly detected ones when too few survive.
  void ChooseCorners(Kept& current, std::vector<cv::Point2f> survivors,
                     const std::vector<Box>& boxes) const;
  // Applies one measured speed (or failure) to the state machine.
  // `followable`: the kept frame had enough corners for a fit, so a failed
  // fit means the flow lost them (not a blank view).
  void Decide(const Fit& fit, bool followable, double dt_s);
  // The full-resolution box `b`, grown by box_margin, in work pixels.
  cv::Rect2d WorkBox(const Box& b, cv::Size work) const;

  CameraMotionOptions options_;
  State state_ = State::kEmpty;
  int frame_cols_ = 0, frame_rows_ = 0;  // full resolution, from the first frame
  int64_t frame_index_ = -1;             // of the last frame given to Next()
  double last_timestamp_s_ = 0;
  int confirmations_ = 0;                // fast per-frame estimates while suspect
  Kept kept_;                            // the frame the next estimate starts from

  // Buffers only, no state (not serialized): the previous kept frame's
  // images, refilled in place for the next frame, and the downscaling
  // intermediates. Reusing them keeps a probe from allocating (and
  // page-faulting) about 1 MB.
  Kept spare_;
  cv::Mat reduced_, reduced_grey_, sized_grey_;
};

}  // namespace moana::core

#endif  // MOANA_CORE_MOTION_CAMERA_MOTION_H_
