// Tests of core/geometry/self_calibration: synthetic poles from a known
// camera, and the real PETS09-S2L1 detections against the Tsai calibration
// (skipped when MOANA_DATA_DIR is absent).
#include "core/geometry/self_calibration.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "Eigen/Dense"
#include "core/common/random.h"
#include "core/geometry/camera.h"
#include "tests/testing/status_matchers.h"

namespace moana::core {
namespace {

using ::moana::testing::StatusIs;
using ::testing::HasSubstr;
constexpr double kDeg = 3.14159265358979323846 / 180;

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? NAN : v[v.size() / 2];
}

double Gaussian(common::Rng& rng) {
  const double u1 = std::max(rng.Uniform(), 1e-300), u2 = rng.Uniform();
  return std::sqrt(-2 * std::log(u1)) * std::cos(2 * M_PI * u2);
}

// Axis-aligned boxes of people standing on the ground, seen by `camera`,
// like a detector's output: the box runs from the image of its near edge on
// the ground to the top of the head `depth_m` farther away (the model of
// SelfCalibrationOptions::person_depth_m, its default unless given), plus a
// half width of 0.25 m.
std::vector<Box> SyntheticBoxes(const Camera& camera, int n, double height_sigma,
                                double outlier_fraction, uint64_t seed,
                                double depth_m = SelfCalibrationOptions{}.person_depth_m) {
  common::Rng rng(seed);
  std::vector<Box> boxes;
  const int w = camera.image_width(), h = camera.image_height();
  const Eigen::Vector3d c = camera.Center();
  while (static_cast<int>(boxes.size()) < n) {
    const Eigen::Vector2d px(w * rng.Uniform(), h * (0.3 + 0.7 * rng.Uniform()));
    const auto near = camera.BackProjectToPlane(px, 0);
    if (!near) continue;
    const Eigen::Vector3d away = Eigen::Vector3d(near->x() - c.x(), near->y() - c.y(), 0).normalized();
    const double height = 1.7 + height_sigma * Gaussian(rng);
    const auto head = camera.Project(*near + depth_m * away + Eigen::Vector3d(0, 0, height));
    const auto side = camera.Project(*near + Eigen::Vector3d(0.25, 0, 0));
    if (!head || !side || head->y() < 0) continue;
    const double half_w = std::max(2.0, 0.5 * (*side - px).norm() * 2);
    boxes.push_back(Box{px.x() - half_w, head->y(), 2 * half_w, px.y() - head->y()});
  }
  for (int i = 0; i < static_cast<int>(outlier_fraction * n); ++i) {
    // False positives: random boxes anywhere.
    Box& b = boxes[rng.Next() % boxes.size()];
    b.height *= 0.3 + 1.4 * rng.Uniform();
    b.top = h * 0.8 * rng.Uniform();
  }
  return boxes;
}

struct Truth {
  double f, tilt, roll, height;
};

void ExpectRecovers(const Truth& t, double height_sigma, double outliers, double tol) {
  const int w = 768, h = 576;
  ASSERT_OK_AND_ASSIGN(auto cam, MakeProjectionCamera(SelfCalibrationProjection(
                                                          t.f, t.tilt, t.roll, t.height, w / 2.0,
                                                          h / 2.0),
                                                      w, h));
  const std::vector<Box> boxes = SyntheticBoxes(*cam, 400, height_sigma, outliers, 17);
  ASSERT_OK_AND_ASSIGN(SelfCalibrationResult r,
                       SelfCalibrateDetailed(boxes, w, h, SelfCalibrationOptions{}));
  std::printf("synthetic (sigma %.2f m, %.0f%% outliers): f %.1f/%.1f tilt %.2f/%.2f deg roll "
              "%.2f/%.2f deg height %.3f/%.3f m, %d/%d inliers\n",
              height_sigma, 100 * outliers, r.focal_px, t.f, r.tilt_rad / kDeg, t.tilt / kDeg,
              r.roll_rad / kDeg, t.roll / kDeg, r.camera_height_m, t.height, r.num_inliers,
              r.num_boxes);
  EXPECT_NEAR(r.focal_px / t.f, 1, tol);
  EXPECT_NEAR(r.tilt_rad / t.tilt, 1, tol);
  EXPECT_NEAR(r.camera_height_m / t.height, 1, tol);
  EXPECT_NEAR(r.roll_rad, t.roll, 1 * kDeg);
}

TEST(SelfCalibrationTest, RecoversNoiseFreeCamera) {
  ExpectRecovers({900, 25 * kDeg, 0, 7.0}, 0.0, 0.0, 0.02);
}

TEST(SelfCalibrationTest, RecoversRolledCamera) {
  ExpectRecovers({1100, 18 * kDeg, 3 * kDeg, 5.0}, 0.0, 0.0, 0.03);
}

TEST(SelfCalibrationTest, RobustToHeightSpreadAndFalsePositives) {
  ExpectRecovers({900, 25 * kDeg, 0, 7.0}, 0.05, 0.15, 0.10);
}

TEST(SelfCalibrationTest, TooFewBoxesOrBadOptions) {
  std::vector<Box> boxes(5, Box{10, 10, 20, 50});
  EXPECT_THAT(SelfCalibrate(boxes, 640, 480, {}),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("person boxes")));
  // All people at one depth: no horizon.
  std::vector<Box> same(100, Box{10, 100, 20, 50});
  for (int i = 0; i < 100; ++i) same[i].left = 5.0 * i;
  EXPECT_THAT(SelfCalibrate(same, 640, 480, {}),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("one depth only")));
  SelfCalibrationOptions bad;
  bad.person_height_m = 0;
  EXPECT_THAT(SelfCalibrate(same, 640, 480, bad),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("person_height_m")));
  SelfCalibrationOptions bad_vp;
  bad_vp.vp_inlier_deg = 0;
  EXPECT_THAT(SelfCalibrate(same, 640, 480, bad_vp),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("vp_inlier_deg")));
}

// Thin vertical poles seen exactly by `camera` (head and foot projected), as
// foreground axes: the lean is measured.
std::vector<PoleSample> LeaningPoles(const Camera& camera, int n, double lean_noise_px,
                                     uint64_t seed) {
  common::Rng rng(seed);
  std::vector<PoleSample> out;
  const int w = camera.image_width(), h = camera.image_height();
  while (static_cast<int>(out.size()) < n) {
    const Eigen::Vector2d px(w * rng.Uniform(), h * (0.3 + 0.7 * rng.Uniform()));
    const auto foot = camera.BackProjectToPlane(px, 0);
    if (!foot) continue;
    const auto head = camera.Project(*foot + Eigen::Vector3d(0, 0, 1.7));
    if (!head || head->y() < 0) continue;
    PoleSample s;
    s.foot = px;
    s.head = *head + Eigen::Vector2d(lean_noise_px * Gaussian(rng), 0);
    s.from_foreground = true;
    s.score = 1;
    out.push_back(s);
  }
  return out;
}

TEST(SelfCalibrationTest, VanishingPointOfExactPolesIsTheProjectionOfTheVertical) {
  const auto p = SelfCalibrationProjection(1000, 20 * kDeg, 2 * kDeg, 6.0, 384, 288);
  ASSERT_OK_AND_ASSIGN(auto cam, MakeProjectionCamera(p, 768, 576));
  ASSERT_OK_AND_ASSIGN(VanishingPoint vp, VerticalVanishingPoint(LeaningPoles(*cam, 200, 0, 3), 1));
  const Eigen::Vector3d truth = p.col(2);
  const Eigen::Vector2d want = truth.head<2>() / truth.z();
  const Eigen::Vector2d got = vp.point.head<2>() / vp.point.z();
  EXPECT_LT((got - want).norm(), 1e-6 * want.norm()) << got.transpose() << " vs " << want.transpose();
  EXPECT_EQ(vp.num_inliers, 200);
}

TEST(SelfCalibrationTest, VanishingPointIgnoresOutlyingLeans) {
  const auto p = SelfCalibrationProjection(900, 25 * kDeg, 0, 7.0, 384, 288);
  ASSERT_OK_AND_ASSIGN(auto cam, MakeProjectionCamera(p, 768, 576));
  std::vector<PoleSample> poles = LeaningPoles(*cam, 300, 0, 4);
  for (int i = 0; i < 60; ++i) poles[i].head.x() += (i % 2 ? 25 : -25);  // 20 % bent poles
  ASSERT_OK_AND_ASSIGN(VanishingPoint vp, VerticalVanishingPoint(poles, 1));
  const Eigen::Vector3d truth = p.col(2);
  const Eigen::Vector2d want = truth.head<2>() / truth.z();
  EXPECT_LT((vp.point.head<2>() / vp.point.z() - want).norm(), 1e-6 * want.norm());
  EXPECT_EQ(vp.num_inliers, 240);
}

TEST(SelfCalibrationTest, ClosedFormFromVanishingPointAndHorizonIsExact) {
  for (const double roll : {-3 * kDeg, 0.0, 4 * kDeg}) {
    const auto p = SelfCalibrationProjection(1150, 17 * kDeg, roll, 7.0, 384, 288);
    const Eigen::Vector3d v = p.col(2);
    const Eigen::Vector3d horizon = Eigen::Vector3d(p.col(0)).cross(Eigen::Vector3d(p.col(1)));
    ASSERT_OK_AND_ASSIGN(VanishingPointCamera c, CameraFromVanishingPoint(
                                                     v.head<2>() / v.z(), horizon, {384, 288}));
    EXPECT_NEAR(c.focal_px, 1150, 1e-6);
    EXPECT_NEAR(c.tilt_rad, 17 * kDeg, 1e-9);
    EXPECT_NEAR(c.roll_rad, roll, 1e-9);
  }
  // A principal point beyond the vanishing point is no camera.
  EXPECT_THAT(CameraFromVanishingPoint({384, 200}, {0, 1, 100}, {384, 288}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("between")));
}

// Exact leaning poles (seed + 1) carrying the boxes of SyntheticBoxes
// (seed, no outliers): boxes for the head rows, leaning foreground axes for
// the vanishing point.
std::vector<PoleSample> PolesWithBoxes(const Camera& camera, int n, double height_sigma,
                                       uint64_t seed) {
  const std::vector<Box> boxes = SyntheticBoxes(camera, n, height_sigma, 0.0, seed);
  std::vector<PoleSample> samples = LeaningPoles(camera, n, 0.0, seed + 1);
  for (size_t i = 0; i < samples.size(); ++i) samples[i].box = boxes[i];
  return samples;
}

// The focal length is measured, not the prior's.
TEST(SelfCalibrationTest, LeaningPolesDetermineTheFocalLengthWithoutThePrior) {
  const double f = 1400;  // a 31 deg field of view, far from the 45 deg prior
  const auto p = SelfCalibrationProjection(f, 15 * kDeg, -2 * kDeg, 6.5, 384, 288);
  ASSERT_OK_AND_ASSIGN(auto cam, MakeProjectionCamera(p, 768, 576));
  const std::vector<PoleSample> samples = PolesWithBoxes(*cam, 400, 0.0, 5);
  ASSERT_OK_AND_ASSIGN(SelfCalibrationResult r,
                       SelfCalibrateFromPoles(samples, 768, 576, SelfCalibrationOptions{}));
  EXPECT_FALSE(r.focal_from_prior);
  // Exact: f is fitted to the head rows (with the body's depth) with the
  // tilt tied to the vanishing point. (The closed form with the pole-pair
  // horizon, which ignores the depth, is only its start: 1.2 % long here.)
  EXPECT_NEAR(r.focal_px / f, 1, 1e-6);
  EXPECT_NEAR(r.tilt_rad, 15 * kDeg, 1e-6);
  EXPECT_NEAR(r.roll_rad, -2 * kDeg, 1e-6);
  EXPECT_NEAR(r.camera_height_m / 6.5, 1, 1e-6);
  // Exact data: the bootstrap spread is (numerically) nil.
  EXPECT_LT(r.focal_sd_px, 1.0);
  // The same boxes without the lean: the prior decides, and says so.
  std::vector<Box> boxes;
  for (const PoleSample& s : samples) boxes.push_back(s.box);
  ASSERT_OK_AND_ASSIGN(SelfCalibrationResult b,
                       SelfCalibrateDetailed(boxes, 768, 576, SelfCalibrationOptions{}));
  EXPECT_TRUE(b.focal_from_prior);
}

// People of different heights (SD 0.12 m) under a camera like the generated
// `pets` sequence's: the horizon of pole pairs (the line through two heads
// meets the line through their feet on it only for equal heights) lies far
// off, and so did the closed-form f; the tied refinement keeps f and the
// height right, because it fits the median person, not pairs.
TEST(SelfCalibrationTest, FocalLengthStaysRightWhenPeopleDifferInHeight) {
  const double f = 639;
  const auto p = SelfCalibrationProjection(f, 33 * kDeg, 0, 8.5, 384, 288);
  ASSERT_OK_AND_ASSIGN(auto cam, MakeProjectionCamera(p, 768, 576));
  const std::vector<PoleSample> samples = PolesWithBoxes(*cam, 400, 0.12, 21);
  ASSERT_OK_AND_ASSIGN(SelfCalibrationResult r,
                       SelfCalibrateFromPoles(samples, 768, 576, SelfCalibrationOptions{}));
  std::printf("heights SD 0.12 m: f %.1f (true %.0f), tilt %.3f deg, height %.3f m\n", r.focal_px,
              f, r.tilt_rad / kDeg, r.camera_height_m);
  EXPECT_NEAR(r.focal_px / f, 1, 0.01);
  EXPECT_NEAR(r.tilt_rad, 33 * kDeg, 0.3 * kDeg);
  EXPECT_NEAR(r.camera_height_m / 8.5, 1, 0.02);
}

TEST(SelfCalibrationTest, UncertaintyGrowsWithNoiseAndIsReported) {
  const auto p = SelfCalibrationProjection(1100, 18 * kDeg, 0, 6.0, 384, 288);
  ASSERT_OK_AND_ASSIGN(auto cam, MakeProjectionCamera(p, 768, 576));
  const std::vector<Box> boxes = SyntheticBoxes(*cam, 300, 0.07, 0.05, 8);
  double last_sd = 0;
  for (const double noise_px : {0.5, 2.0, 6.0}) {
    std::vector<PoleSample> samples = LeaningPoles(*cam, 300, noise_px, 9);
    for (size_t i = 0; i < samples.size(); ++i) samples[i].box = boxes[i];
    ASSERT_OK_AND_ASSIGN(SelfCalibrationResult r,
                         SelfCalibrateFromPoles(samples, 768, 576, SelfCalibrationOptions{}));
    std::printf("lean noise %.1f px: f %.0f +- %.0f, tilt %.2f +- %.2f deg, height %.2f +- %.2f m\n",
                noise_px, r.focal_px, r.focal_sd_px, r.tilt_rad / kDeg, r.tilt_sd_rad / kDeg,
                r.camera_height_m, r.camera_height_sd_m);
    ASSERT_TRUE(std::isfinite(r.focal_sd_px) && std::isfinite(r.camera_height_sd_m));
    EXPECT_GT(r.focal_sd_px, last_sd);
    // The truth within three standard deviations (and the SD not absurd).
    EXPECT_LT(std::abs(r.focal_px - 1100), 3 * r.focal_sd_px + 1);
    EXPECT_LT(r.focal_sd_px, 0.2 * 1100);
    last_sd = r.focal_sd_px;
  }
}

TEST(SelfCalibrationTest, RefusesACameraAtHeadHeight) {
  const auto p = SelfCalibrationProjection(900, 4 * kDeg, 0, 1.9, 384, 288);
  ASSERT_OK_AND_ASSIGN(auto cam, MakeProjectionCamera(p, 768, 576));
  const std::vector<Box> boxes = SyntheticBoxes(*cam, 300, 0.05, 0.0, 10);
  EXPECT_THAT(SelfCalibrateDetailed(boxes, 768, 576, SelfCalibrationOptions{}),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("head height")));
}

TEST(SelfCalibrationTest, RefusesACameraLookingStraightDown) {
  const auto p = SelfCalibrationProjection(700, 80 * kDeg, 0, 12.0, 384, 288);
  ASSERT_OK_AND_ASSIGN(auto cam, MakeProjectionCamera(p, 768, 576));
  const std::vector<Box> boxes = SyntheticBoxes(*cam, 300, 0.0, 0.0, 11);
  EXPECT_THAT(SelfCalibrateDetailed(boxes, 768, 576, SelfCalibrationOptions{}),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("self-calibration")));
}

TEST(SelfCalibrationTest, WorldFrameConvention) {
  const auto p = SelfCalibrationProjection(1000, 20 * kDeg, 0, 4.0, 320, 240);
  ASSERT_OK_AND_ASSIGN(auto cam, MakeProjectionCamera(p, 640, 480));
  EXPECT_NEAR((cam->Center() - Eigen::Vector3d(0, 0, 4)).norm(), 0, 1e-9);
  // The principal point sees the ground straight ahead along +Y.
  const auto g = cam->BackProjectToPlane(Eigen::Vector2d(320, 240), 0);
  ASSERT_TRUE(g.has_value());
  EXPECT_NEAR(g->x(), 0, 1e-9);
  EXPECT_NEAR(g->y(), 4.0 / std::tan(20 * kDeg), 1e-9);
}

TEST(SelfCalibrationTest, PetsDetectionsAgreeWithTsaiCalibration) {
  const std::string dir = std::string(MOANA_DATA_DIR) + "/PETS09-S2L1";
  if (!std::filesystem::exists(dir + "/det/det.txt") ||
      !std::filesystem::exists(dir + "/calib/View_001.xml")) {
    GTEST_SKIP() << "PETS09-S2L1 not found under MOANA_DATA_DIR=" << MOANA_DATA_DIR;
  }
  std::ifstream in(dir + "/det/det.txt");
  std::string line;
  std::vector<Box> boxes;
  std::map<int, std::vector<Box>> by_frame;
  while (std::getline(in, line)) {
    int frame, id;
    Box b;
    double score;
    if (std::sscanf(line.c_str(), "%d,%d,%lf,%lf,%lf,%lf,%lf", &frame, &id, &b.left, &b.top,
                    &b.width, &b.height, &score) != 7 || score <= 50) {
      continue;
    }
    boxes.push_back(b);
    by_frame[frame].push_back(b);
  }
  ASSERT_GT(boxes.size(), 1000u);
  ASSERT_OK_AND_ASSIGN(SelfCalibrationResult r,
                       SelfCalibrateDetailed(boxes, 768, 576, SelfCalibrationOptions{}));
  ASSERT_OK_AND_ASSIGN(auto tsai, LoadCamera(dir + "/calib/View_001.xml"));
  // Tsai reference: height, tilt of the optical axis (ray of the image
  // centre), focal length in vertical pixels (from two rays).
  const Eigen::Vector3d c = tsai->Center();
  const auto g = tsai->BackProjectToPlane(Eigen::Vector2d(384, 288), 0);
  ASSERT_TRUE(g.has_value());
  const Eigen::Vector3d axis = (*g - c).normalized();
  const double tsai_tilt = std::asin(-axis.z());
  // Ground distances between pairs of detections of one frame.
  std::vector<double> rel_err, abs_err;
  for (const auto& [frame, fb] : by_frame) {
    for (size_t i = 0; i < fb.size(); ++i) {
      for (size_t j = i + 1; j < fb.size(); ++j) {
        auto a0 = tsai->BackProjectToPlane({fb[i].foot_x(), fb[i].foot_y()}, 0);
        auto b0 = tsai->BackProjectToPlane({fb[j].foot_x(), fb[j].foot_y()}, 0);
        auto a1 = r.camera->BackProjectToPlane({fb[i].foot_x(), fb[i].foot_y()}, 0);
        auto b1 = r.camera->BackProjectToPlane({fb[j].foot_x(), fb[j].foot_y()}, 0);
        if (!a0 || !b0 || !a1 || !b1) continue;
        const double d0 = (*a0 - *b0).norm(), d1 = (*a1 - *b1).norm();
        if (d0 < 1.0) continue;
        abs_err.push_back(std::abs(d1 - d0));
        rel_err.push_back(std::abs(d1 - d0) / d0);
      }
    }
  }
  std::printf("PETS self-calibration from %d boxes (%d inliers, median |head residual| %.3f): "
              "f %.0f px (Tsai %.0f), tilt %.1f deg (Tsai %.1f), roll %.2f deg, height %.2f m "
              "(Tsai %.2f); pairwise ground distance error median %.2f m (%.1f%%) over %zu "
              "pairs\n",
              r.num_boxes, r.num_inliers, r.median_abs_residual, r.focal_px, 5.5549 / 4.65e-3,
              r.tilt_rad / kDeg, tsai_tilt / kDeg, r.roll_rad / kDeg, r.camera_height_m, c.z(),
              Median(abs_err), 100 * Median(rel_err), rel_err.size());
  // With the focal length known, the rest of the camera follows the data.
  SelfCalibrationOptions known_f;
  known_f.focal_px = 5.5549 / 4.65e-3;
  ASSERT_OK_AND_ASSIGN(SelfCalibrationResult rk, SelfCalibrateDetailed(boxes, 768, 576, known_f));
  std::printf("PETS self-calibration with f fixed to Tsai's: tilt %.1f deg, roll %.2f deg, "
              "height %.2f m\n",
              rk.tilt_rad / kDeg, rk.roll_rad / kDeg, rk.camera_height_m);
  EXPECT_DOUBLE_EQ(rk.focal_px, known_f.focal_px);
  EXPECT_NEAR(r.camera_height_m / c.z(), 1, 0.3);
  EXPECT_NEAR(r.tilt_rad, tsai_tilt, 8 * kDeg);
  EXPECT_LT(Median(rel_err), 0.2);
}

}  // namespace
}  // namespace moana::core
