#include "core/motion/camera_motion.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "tests/testing/status_matchers.h"

namespace moana::core {
namespace {

using ::moana::testing::IsOk;
using ::moana::testing::StatusIs;
using ::testing::HasSubstr;

constexpr int kWidth = 768;
constexpr int kHeight = 576;
constexpr double kFps = 25;

// Smooth random texture (blobs about 16 px across): corners everywhere, like a
// street scene's background at PETS resolution.
cv::Mat Texture(uint64_t seed, int width, int height) {
  cv::RNG rng(seed);
  cv::Mat small(height / 16 + 1, width / 16 + 1, CV_8UC3);
  rng.fill(small, cv::RNG::UNIFORM, 0, 256);
  cv::Mat big;
  cv::resize(small, big, cv::Size(width, height), 0, 0, cv::INTER_CUBIC);
  return big;
}

// `frame` seen through a camera with sensor noise (sigma grey levels), a gain
// and JPEG compression at `quality` (0: none).
cv::Mat Camera(const cv::Mat& frame, uint64_t seed, double sigma, double gain, int quality) {
  cv::Mat f, noise(frame.size(), CV_32FC3);
  frame.convertTo(f, CV_32FC3, gain);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::NORMAL, 0, sigma);
  cv::Mat out;
  cv::Mat(f + noise).convertTo(out, CV_8UC3);
  if (quality > 0) {
    std::vector<uint8_t> jpeg;
    cv::imencode(".jpg", out, jpeg, {cv::IMWRITE_JPEG_QUALITY, quality});
    out = cv::imdecode(jpeg, cv::IMREAD_COLOR);
  }
  return out;
}

// Frame k of a camera panning right at `px_per_frame`: the scene moves left.
cv::Mat PanFrame(const cv::Mat& world, int k, int px_per_frame) {
  return world(cv::Rect(k * px_per_frame, 0, kWidth, kHeight)).clone();
}

Eigen::Matrix<double, 2, 3> ToEigen(const cv::Mat& m) {
  Eigen::Matrix<double, 2, 3> a;
  for (int r = 0; r < 2; ++r) {
    for (int c = 0; c < 3; ++c) a(r, c) = m.at<double>(r, c);
  }
  return a;
}

// Largest distance between where `a` and `b` send the points of a grid over
// the frame.
double MaxGridError(const Eigen::Matrix<double, 2, 3>& a, const Eigen::Matrix<double, 2, 3>& b) {
  double worst = 0;
  for (int y = 0; y <= kHeight; y += kHeight / 8) {
    for (int x = 0; x <= kWidth; x += kWidth / 8) {
      const Eigen::Vector3d p(x, y, 1);
      worst = std::max(worst, (a * p - b * p).norm());
    }
  }
  return worst;
}

void ExpectSameMotion(const FrameMotion& a, const FrameMotion& b, int frame) {
  EXPECT_EQ(a.estimated, b.estimated) << "frame " << frame;
  EXPECT_EQ(a.span_frames, b.span_frames) << "frame " << frame;
  EXPECT_EQ(a.inliers, b.inliers) << "frame " << frame;
  EXPECT_EQ(a.displacement_px, b.displacement_px) << "frame " << frame;
  EXPECT_TRUE(a.affine == b.affine) << "frame " << frame << "\n" << a.affine << "\nvs\n" << b.affine;
}

TEST(CameraMotionOptionsTest, DefaultsAreValid) { EXPECT_THAT(CameraMotionOptions().Validate(), IsOk()); }

TEST(CameraMotionOptionsTest, BadValuesAreInvalidArgumentsNamingTheField) {
  struct Case {
    const char* field;
    void (*spoil)(CameraMotionOptions&);
  };
  const Case cases[] = {
      {"work_width", [](CameraMotionOptions& o) { o.work_width = 16; }},
      {"probe_every", [](CameraMotionOptions& o) { o.probe_every = 0; }},
      {"moving_threshold", [](CameraMotionOptions& o) { o.moving_threshold = 0; }},
      {"moving_threshold", [](CameraMotionOptions& o) { o.moving_threshold = std::nan(""); }},
      {"confirm_frames", [](CameraMotionOptions& o) { o.confirm_frames = -1; }},
      {"max_features", [](CameraMotionOptions& o) { o.max_features = 2; }},
      {"probe_features", [](CameraMotionOptions& o) { o.probe_features = o.max_features + 1; }},
      {"feature_quality", [](CameraMotionOptions& o) { o.feature_quality = 1; }},
      {"min_feature_distance_px", [](CameraMotionOptions& o) { o.min_feature_distance_px = -1; }},
      {"box_margin", [](CameraMotionOptions& o) { o.box_margin = -0.1; }},
      {"lk_window_px", [](CameraMotionOptions& o) { o.lk_window_px = 20; }},
      {"lk_pyramid_levels", [](CameraMotionOptions& o) { o.lk_pyramid_levels = 9; }},
      {"ransac_threshold_px", [](CameraMotionOptions& o) { o.ransac_threshold_px = 0; }},
      {"min_inliers", [](CameraMotionOptions& o) { o.min_inliers = 2; }},
      {"min_inliers", [](CameraMotionOptions& o) { o.min_inliers = o.max_features + 1; }},
  };
  for (const Case& c : cases) {
    CameraMotionOptions o;
    c.spoil(o);
    EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr(c.field))) << c.field;
  }
}

TEST(CameraMotionEstimatorTest, NextWithInvalidOptionsIsAnInvalidArgumentNamingTheField) {
  CameraMotionOptions o;
  o.probe_every = 0;
  CameraMotionEstimator motion(o);
  EXPECT_THAT(motion.Next(Texture(1, kWidth, kHeight), {}, 0),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("probe_every")));
}

TEST(CameraMotionEstimatorTest, BadImagesTimestampsAndBoxesAreInvalidArgumentsNamingThem) {
  CameraMotionEstimator motion{CameraMotionOptions()};
  const cv::Mat frame = Texture(1, kWidth, kHeight);
  EXPECT_THAT(motion.Next(cv::Mat(), {}, 0), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("bgr")));
  EXPECT_THAT(motion.Next(cv::Mat(kHeight, kWidth, CV_8UC1, cv::Scalar(0)), {}, 0),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("bgr")));
  EXPECT_THAT(motion.Next(cv::Mat(kHeight, kWidth, CV_32FC3, cv::Scalar(0)), {}, 0),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("bgr")));
  EXPECT_THAT(motion.Next(frame, {}, std::numeric_limits<double>::infinity()),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("timestamp_s")));
  const double nan = std::nan("");
  EXPECT_THAT(motion.Next(frame, {Box{1, 2, 3, 4}, Box{nan, 0, 10, 10}}, 0),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("boxes[1]")));

  ASSERT_THAT(motion.Next(frame, {}, 1.0), IsOk());
  EXPECT_THAT(motion.Next(frame(cv::Rect(0, 0, 640, 480)).clone(), {}, 2.0),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("bgr")));
  EXPECT_THAT(motion.Next(frame, {}, 0.5), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("timestamp_s")));
  // The rejected frames left no trace: the stream goes on from t = 1.
  EXPECT_THAT(motion.Next(frame, {}, 1.0), IsOk());
}

TEST(CameraMotionEstimatorTest, RecoversAKnownTranslationRotationAndScaleWithinAThirdOfAPixel) {
  const cv::Mat texture = Texture(7, kWidth, kHeight);
  CameraMotionOptions o;
  o.probe_every = 1;  // every frame measured against the previous one
  struct Case {
    double dx, dy, degrees, scale;
  };
  const Case cases[] = {{5.3, -2.7, 0, 1}, {-11.6, 4.2, 0, 1}, {3.4, 1.9, 1.0, 1}, {-2.2, 6.1, -0.7, 1.02},
                        {0.4, -0.3, 0.3, 0.985}};
  double worst_error_px = 0;
  for (const Case& c : cases) {
    cv::Mat m = cv::getRotationMatrix2D(cv::Point2f(kWidth / 2.0f, kHeight / 2.0f), c.degrees, c.scale);
    m.at<double>(0, 2) += c.dx;
    m.at<double>(1, 2) += c.dy;
    cv::Mat moved;
    cv::warpAffine(texture, moved, m, texture.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);

    CameraMotionEstimator motion(o);
    ASSERT_THAT(motion.Next(texture, {}, 0), IsOk());
    ASSERT_OK_AND_ASSIGN(const FrameMotion fm, motion.Next(moved, {}, 1 / kFps));
    ASSERT_TRUE(fm.estimated) << c.dx << "," << c.dy;
    EXPECT_EQ(fm.span_frames, 1);
    EXPECT_GE(fm.inliers, o.min_inliers);
    const double error_px = MaxGridError(fm.affine, ToEigen(m));
    worst_error_px = std::max(worst_error_px, error_px);
    EXPECT_LT(error_px, 0.3)
        << "dx " << c.dx << " dy " << c.dy << " rot " << c.degrees << " scale " << c.scale << "\n"
        << fm.affine;
  }
  RecordProperty("worst_error_px", std::to_string(worst_error_px));
}

TEST(CameraMotionEstimatorTest, FirstFrameAndStaticFramesBetweenProbesAreNotEstimated) {
  CameraMotionOptions o;
  o.probe_every = 5;
  CameraMotionEstimator motion(o);
  const cv::Mat frame = Texture(3, kWidth, kHeight);
  for (int k = 0; k <= 10; ++k) {
    ASSERT_OK_AND_ASSIGN(const FrameMotion fm, motion.Next(frame, {}, k / kFps));
    EXPECT_FALSE(fm.estimated) << k;
    EXPECT_TRUE(fm.affine == (Eigen::Matrix<double, 2, 3>::Identity())) << k;
    // Probes at 5 and 10 measure (and find nothing); the rest do no work.
    EXPECT_EQ(fm.span_frames, k > 0 && k % 5 == 0 ? 5 : 0) << k;
    if (fm.span_frames > 0) {
      EXPECT_LT(fm.displacement_px, 0.01) << k;
    }
  }
  EXPECT_FALSE(motion.moving());
}

TEST(CameraMotionEstimatorTest, StaticSceneWithWalkersNoiseJpegAndLightDriftStaysStatic) {
  const cv::Mat background = Texture(11, kWidth, kHeight);
  const cv::Mat person = Texture(12, 60, 160);
  CameraMotionEstimator motion{CameraMotionOptions()};
  double worst_probe_px = 0;
  for (int k = 0; k < 100; ++k) {
    cv::Mat scene = background.clone();
    std::vector<Box> boxes;
    // Four walkers crossing at 4-6 px per frame, inside their boxes.
    for (int w = 0; w < 4; ++w) {
      const int x = (40 + 170 * w + (4 + w % 3) * k * (w % 2 ? 1 : -1) + 4 * kWidth) % (kWidth - 60);
      const int y = 60 + 90 * w;
      person.copyTo(scene(cv::Rect(x, y, 60, 160)));
      boxes.push_back(Box{static_cast<double>(x), static_cast<double>(y), 60, 160});
    }
    // Light drifting 15% over four seconds, sensor noise, JPEG at quality 75.
    const cv::Mat frame = Camera(scene, 100 + k, 3.0, 1.0 - 0.0015 * k, 75);
    ASSERT_OK_AND_ASSIGN(const FrameMotion fm, motion.Next(frame, boxes, k / kFps));
    EXPECT_FALSE(fm.estimated) << k;
    EXPECT_FALSE(motion.moving()) << k;
    if (fm.span_frames > 0) worst_probe_px = std::max(worst_probe_px, fm.displacement_px);
  }
  // 0.005 diagonal/s over a 0.4 s probe is 1.9 px: the noise stays far below.
  RecordProperty("worst_probe_px", std::to_string(worst_probe_px));
  EXPECT_LT(worst_probe_px, 0.2);
}

TEST(CameraMotionEstimatorTest, LightsSwitchedOnDoNotMakeTheCameraMoving) {
  // Brightness steps by a third between two probes, then back: a flow
  // without brightness constancy, which must still not read as motion.
  const cv::Mat background = Texture(13, kWidth, kHeight);
  CameraMotionOptions o;
  o.probe_every = 1;  // every frame a probe: each step is measured directly
  CameraMotionEstimator motion(o);
  for (int k = 0; k < 30; ++k) {
    const double gain = (k / 10) % 2 == 1 ? 1.35 : 1.0;
    ASSERT_OK_AND_ASSIGN(const FrameMotion fm, motion.Next(Camera(background, 500 + k, 2.0, gain, 80), {}, k / kFps));
    EXPECT_LT(fm.displacement_px, 0.1) << k;
    EXPECT_FALSE(motion.moving()) << k;
  }
}

TEST(CameraMotionEstimatorTest, PanningCameraBecomesMovingTwoFramesAfterTheFirstProbe) {
  const cv::Mat world = Texture(21, kWidth + 3 * 100, kHeight);
  const CameraMotionOptions o;
  CameraMotionEstimator motion(o);
  int moving_at = -1;
  for (int k = 0; k < 100; ++k) {
    const cv::Mat frame = Camera(PanFrame(world, k, 3), 200 + k, 2.0, 1.0, 85);
    ASSERT_OK_AND_ASSIGN(const FrameMotion fm, motion.Next(frame, {}, k / kFps));
    if (moving_at < 0 && motion.moving()) moving_at = k;
    if (motion.moving()) {
      ASSERT_TRUE(fm.estimated) << k;
      EXPECT_NEAR(fm.affine(0, 2), -3.0, 0.3) << k;
      EXPECT_NEAR(fm.affine(1, 2), 0.0, 0.3) << k;
    }
  }
  // First probe at frame 10, then confirm_frames per-frame estimates.
  EXPECT_EQ(moving_at, o.probe_every + o.confirm_frames);
}

TEST(CameraMotionEstimatorTest, FastPanBeyondTheProbesFlowReachBecomesMoving) {
  // 16 px per frame: 160 px between probes, beyond what the flow can follow
  // (the probe fails), while one frame's 16 px is well within reach.
  const cv::Mat world = Texture(23, kWidth + 16 * 40, kHeight);
  const CameraMotionOptions o;
  CameraMotionEstimator motion(o);
  int moving_at = -1;
  for (int k = 0; k < 40 && moving_at < 0; ++k) {
    ASSERT_OK_AND_ASSIGN(const FrameMotion fm, motion.Next(PanFrame(world, k, 16), {}, k / kFps));
    if (motion.moving()) {
      moving_at = k;
      EXPECT_NEAR(fm.affine(0, 2), -16.0, 0.3);
    }
  }
  EXPECT_EQ(moving_at, o.probe_every + o.confirm_frames);
}

TEST(CameraMotionEstimatorTest, ShakingCameraBecomesMoving) {
  const cv::Mat world = Texture(31, kWidth + 40, kHeight + 40);
  CameraMotionEstimator motion{CameraMotionOptions()};
  cv::RNG rng(5);
  for (int k = 0; k < 40; ++k) {
    const int dx = rng.uniform(-4, 5), dy = rng.uniform(-4, 5);
    const cv::Mat frame = world(cv::Rect(20 + dx, 20 + dy, kWidth, kHeight)).clone();
    ASSERT_THAT(motion.Next(frame, {}, k / kFps), IsOk());
  }
  EXPECT_TRUE(motion.moving());
}

TEST(CameraMotionEstimatorTest, OneBumpIsEstimatedButDoesNotMakeTheCameraMoving) {
  // The camera is knocked 12 px once, at frame 5, and stays put: the probe at
  // 10 is fast, the per-frame estimates after it are not.
  const cv::Mat world = Texture(41, kWidth + 20, kHeight);
  CameraMotionEstimator motion{CameraMotionOptions()};
  for (int k = 0; k < 40; ++k) {
    const cv::Mat frame = PanFrame(world, k < 5 ? 0 : 1, 12);
    ASSERT_OK_AND_ASSIGN(const FrameMotion fm, motion.Next(frame, {}, k / kFps));
    if (k == 10) {
      EXPECT_FALSE(fm.estimated);
      EXPECT_NEAR(fm.displacement_px, 12, 0.3);
    }
    if (k == 11) {
      EXPECT_TRUE(fm.estimated);  // suspect: the next frame is measured at once
      EXPECT_LT(fm.displacement_px, 0.05);
    }
    // Slow again: back to probing every 10 frames, from frame 11.
    if (k > 11) {
      EXPECT_EQ(fm.span_frames, (k - 11) % 10 == 0 ? 10 : 0) << k;
    }
    EXPECT_FALSE(motion.moving()) << k;
  }
}

TEST(CameraMotionEstimatorTest, BlankViewIsNeverEstimatedAndNeverAnError) {
  CameraMotionOptions o;
  o.probe_every = 1;
  CameraMotionEstimator motion(o);
  const cv::Mat grey_wall(kHeight, kWidth, CV_8UC3, cv::Scalar(128, 128, 128));
  for (int k = 0; k < 5; ++k) {
    ASSERT_OK_AND_ASSIGN(const FrameMotion fm, motion.Next(grey_wall, {}, k / kFps));
    EXPECT_FALSE(fm.estimated);
    EXPECT_EQ(fm.inliers, 0);
  }
  EXPECT_FALSE(motion.moving());
}

TEST(CameraMotionEstimatorTest, SameInputsGiveBitIdenticalOutputs) {
  const cv::Mat world = Texture(51, kWidth + 3 * 40, kHeight);
  CameraMotionEstimator a{CameraMotionOptions()}, b{CameraMotionOptions()};
  for (int k = 0; k < 40; ++k) {
    const cv::Mat frame = Camera(PanFrame(world, k, 3), 300 + k, 3.0, 1.0, 70);
    const std::vector<Box> boxes = {Box{100.0 + k, 200, 50, 120}};
    ASSERT_OK_AND_ASSIGN(const FrameMotion ma, a.Next(frame, boxes, k / kFps));
    ASSERT_OK_AND_ASSIGN(const FrameMotion mb, b.Next(frame, boxes, k / kFps));
    ExpectSameMotion(ma, mb, k);
  }
  EXPECT_EQ(a.Serialize(), b.Serialize());
}

TEST(CameraMotionEstimatorTest, OpenCvThreadCountDoesNotChangeTheOutput) {
  const cv::Mat world = Texture(52, kWidth + 3 * 30, kHeight);
  const int threads = cv::getNumThreads();
  std::string state[2];
  for (int run = 0; run < 2; ++run) {
    cv::setNumThreads(run == 0 ? std::max(2, cv::getNumberOfCPUs()) : 1);
    CameraMotionEstimator motion{CameraMotionOptions()};
    for (int k = 0; k < 30; ++k) {
      const cv::Mat frame = Camera(PanFrame(world, k, 3), 350 + k, 3.0, 1.0, 70);
      ASSERT_THAT(motion.Next(frame, {Box{200.0 + 2 * k, 150, 60, 150}}, k / kFps), IsOk());
    }
    EXPECT_TRUE(motion.moving());
    state[run] = motion.Serialize();
  }
  cv::setNumThreads(threads);
  EXPECT_EQ(state[0], state[1]);
}

TEST(CameraMotionEstimatorTest, DeserializedEstimatorContinuesBitIdentically) {
  // Snapshots taken while empty, static between probes, suspect and moving.
  const cv::Mat world = Texture(61, kWidth + 3 * 40, kHeight);
  const CameraMotionOptions o;
  std::vector<cv::Mat> frames;
  for (int k = 0; k < 40; ++k) frames.push_back(Camera(PanFrame(world, k, 3), 400 + k, 2.0, 1.0, 80));
  for (const int snapshot_at : {0, 4, 10, 11, 12, 20}) {
    CameraMotionEstimator original(o);
    absl::StatusOr<CameraMotionEstimator> restored = absl::InternalError("not yet");
    for (int k = 0; k < 40; ++k) {
      if (k == snapshot_at) {
        restored = CameraMotionEstimator::Deserialize(original.Serialize(), o);
        ASSERT_THAT(restored, IsOk());
        EXPECT_EQ(restored->Serialize(), original.Serialize());
        EXPECT_EQ(restored->moving(), original.moving());
      }
      const cv::Mat& frame = frames[k];
      const std::vector<Box> boxes = {Box{300, 100.0 + k, 60, 150}};
      ASSERT_OK_AND_ASSIGN(const FrameMotion a, original.Next(frame, boxes, k / kFps));
      if (k >= snapshot_at) {
        ASSERT_OK_AND_ASSIGN(const FrameMotion b, restored->Next(frame, boxes, k / kFps));
        ExpectSameMotion(a, b, k);
      }
    }
    EXPECT_TRUE(original.moving());
    EXPECT_EQ(restored->Serialize(), original.Serialize()) << "snapshot at " << snapshot_at;
  }
}

TEST(CameraMotionEstimatorTest, DeserializeRejectsTruncatedCorruptedAndForeignBytes) {
  const CameraMotionOptions o;
  CameraMotionEstimator motion(o);
  ASSERT_THAT(motion.Next(Texture(71, kWidth, kHeight), {}, 0), IsOk());
  const std::string bytes = motion.Serialize();
  for (const size_t length : {size_t{0}, size_t{3}, size_t{13}, size_t{40}, bytes.size() / 2, bytes.size() - 1}) {
    EXPECT_THAT(CameraMotionEstimator::Deserialize(bytes.substr(0, length), o),
                StatusIs(absl::StatusCode::kInvalidArgument, ::testing::_))
        << length;
  }
  std::string flipped = bytes;
  flipped[bytes.size() / 2] ^= 0x10;
  EXPECT_THAT(CameraMotionEstimator::Deserialize(flipped, o),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("checksum")));
  EXPECT_THAT(CameraMotionEstimator::Deserialize("MOAM and then some other model's bytes", o),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("magic")));
  CameraMotionOptions other = o;
  other.work_width = 160;
  EXPECT_THAT(CameraMotionEstimator::Deserialize(bytes, other),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("work_width")));
  CameraMotionOptions invalid = o;
  invalid.max_features = 0;
  EXPECT_THAT(CameraMotionEstimator::Deserialize(bytes, invalid),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("max_features")));
}

}  // namespace
}  // namespace moana::core
