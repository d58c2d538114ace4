#include "core/appearance/appearance_model.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <optional>
#include <string>
#include <vector>

#include "core/appearance/appearance_kernels.h"
#include "opencv2/imgproc.hpp"
#include "tests/testing/images.h"
#include "tests/testing/status_matchers.h"

namespace moana::core {
namespace {

using ::moana::testing::IsOk;
using ::moana::testing::StatusIs;
using ::testing::HasSubstr;
namespace ai = appearance_internal;

constexpr int kImgW = 320, kImgH = 240;
const Box kBox{100, 40, 80, 160};

// Smooth random content (so that noisy copies still match) with a seed.
cv::Mat SmoothImage(uint64_t seed) {
  return testing::SmoothRandomImage(seed, cv::Size(kImgW, kImgH), cv::Size(16, 12));
}

cv::Mat NoiseImage(uint64_t seed) {
  cv::RNG rng(seed);
  cv::Mat img(kImgH, kImgW, CV_8UC3);
  rng.fill(img, cv::RNG::UNIFORM, 0, 256);
  return img;
}

cv::Mat AddNoise(const cv::Mat& img, uint64_t seed, int amplitude) {
  cv::RNG rng(seed);
  cv::Mat noise(img.size(), CV_16SC3);
  rng.fill(noise, cv::RNG::UNIFORM, -amplitude, amplitude + 1);
  cv::Mat out;
  cv::Mat img16;
  img.convertTo(img16, CV_16SC3);
  cv::Mat sum = img16 + noise;
  sum.convertTo(out, CV_8UC3);
  return out;
}

cv::Mat Solid(int b, int g, int r) { return cv::Mat(kImgH, kImgW, CV_8UC3, cv::Scalar(b, g, r)); }

Observation Extract(const AppearanceOptions& o, const cv::Mat& img, const Box& box = kBox,
                    std::vector<Box> occluders = {}) {
  FeatureExtractor extractor(o);
  absl::StatusOr<Observation> obs = extractor.Extract(img, box, occluders);
  EXPECT_TRUE(obs.ok()) << obs.status();
  return obs.ok() ? *std::move(obs) : Observation();
}

// Deterministic options: every visible cell learns on every update.
AppearanceOptions AlwaysLearn(int n) {
  AppearanceOptions o;
  o.normalize_by_stored = false;  // eq. 10 exactly as printed (dn)
  o.samples = n;
  o.adaptive_update = false;
  o.spatial_weighting = false;
  return o;
}

TEST(AppearanceOptionsTest, DefaultsAreValid) { EXPECT_OK(AppearanceOptions().Validate()); }

TEST(AppearanceOptionsTest, ValidateNamesTheField) {
  AppearanceOptions o;
  o.normalize_by_stored = false;  // eq. 10 exactly as printed (dn)
  o.template_width = 0;
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("template_width")));
  o = {};
  o.template_height = 5000;
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("template_height")));
  o = {};
  o.samples = 0;
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("samples")));
  o = {};
  o.samples = 256;
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("samples")));
  o = {};
  o.tau_color = 0;
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("tau_color")));
  o = {};
  o.tau_lbp = 300;
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("tau_lbp")));
  o = {};
  o.tau_gradient = std::nan("");
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("tau_gradient")));
  o = {};
  o.use_rgb = o.use_lbp = o.use_gradient = false;
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("use_rgb")));
}

TEST(FeatureExtractorTest, RejectsBadImageAndNonFiniteBoxes) {
  FeatureExtractor extractor{AppearanceOptions()};
  cv::Mat grey(kImgH, kImgW, CV_8UC1, cv::Scalar(0));
  EXPECT_THAT(extractor.Extract(grey, kBox, {}), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("CV_8UC3")));
  EXPECT_THAT(extractor.Extract(cv::Mat(), kBox, {}), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("CV_8UC3")));
  Box nan_box = kBox;
  nan_box.width = std::nan("");
  EXPECT_THAT(extractor.Extract(Solid(1, 2, 3), nan_box, {}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("non-finite")));
  Box inf_box = kBox;
  inf_box.left = INFINITY;
  EXPECT_THAT(extractor.Extract(Solid(1, 2, 3), kBox, {inf_box}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("occluders[0]")));
}

TEST(FeatureExtractorTest, FullyVisibleBoxHasWholeEllipse) {
  const Observation obs = Extract(AppearanceOptions(), SmoothImage(1));
  EXPECT_FALSE(obs.empty());
  EXPECT_DOUBLE_EQ(obs.visible_fraction(), 1.0);
  // The maximum ellipse of a 64 x 64 template covers about pi/4 of it.
  EXPECT_NEAR(obs.visible_cells(), 64 * 64 * M_PI / 4, 40);
}

TEST(FeatureExtractorTest, TinyOrOutsideBoxesGiveEmptyObservations) {
  const cv::Mat img = SmoothImage(2);
  EXPECT_TRUE(Extract(AppearanceOptions(), img, Box{10, 10, 1, 1}).empty());
  EXPECT_TRUE(Extract(AppearanceOptions(), img, Box{10, 10, 1.5, 50}).empty());
  EXPECT_TRUE(Extract(AppearanceOptions(), img, Box{10, 10, 0, 50}).empty());
  EXPECT_TRUE(Extract(AppearanceOptions(), img, Box{10, 10, -5, 50}).empty());
  EXPECT_TRUE(Extract(AppearanceOptions(), img, Box{kImgW + 5, 10, 40, 50}).empty());
  EXPECT_TRUE(Extract(AppearanceOptions(), img, Box{-100, -100, 50, 50}).empty());
  // Only 1 px inside the image horizontally.
  EXPECT_TRUE(Extract(AppearanceOptions(), img, Box{-39, 10, 40, 50}).empty());
  // 3 px inside: a sliver, not empty.
  const Observation sliver = Extract(AppearanceOptions(), img, Box{-37, 10, 40, 50});
  EXPECT_FALSE(sliver.empty());
  EXPECT_LT(sliver.visible_fraction(), 0.1);
}

TEST(FeatureExtractorTest, PartsOutsideTheImageAreMasked) {
  const cv::Mat img = SmoothImage(3);
  const Observation left_half = Extract(AppearanceOptions(), img, Box{-40, 20, 80, 160});
  EXPECT_NEAR(left_half.visible_fraction(), 0.5, 0.03);
  const Observation bottom = Extract(AppearanceOptions(), img, Box{100, kImgH - 40, 80, 160});
  // The top quarter of the ellipse: a segment of (theta - sin theta) / 2 pi,
  // theta = 2 acos(1/2).
  const double theta = 2 * std::acos(0.5);
  EXPECT_NEAR(bottom.visible_fraction(), (theta - std::sin(theta)) / (2 * M_PI), 0.03);
}

TEST(FeatureExtractorTest, OccludersRemoveTheCoveredCells) {
  const cv::Mat img = SmoothImage(4);
  const Box right_half{kBox.center_x(), 0, 500, 500};
  const Observation half = Extract(AppearanceOptions(), img, kBox, {right_half});
  EXPECT_NEAR(half.visible_fraction(), 0.5, 0.03);
  // A model of the unoccluded target still recognises it exactly when the
  // occluded half of the image is replaced by something else.
  AppearanceOptions o = AlwaysLearn(4);
  AppearanceModel model(o);
  common::Rng rng(1);
  model.Update(Extract(o, img), rng);
  cv::Mat covered = img.clone();
  covered(cv::Rect(static_cast<int>(kBox.center_x()), 0, kImgW - static_cast<int>(kBox.center_x()), kImgH))
      .setTo(cv::Scalar(255, 0, 255));
  EXPECT_DOUBLE_EQ(model.Similarity(Extract(o, covered, kBox, {right_half})), 1.0 / 4);
  EXPECT_LT(model.Similarity(Extract(o, covered, kBox)), 0.6 / 4);
}

TEST(FeatureExtractorTest, FarAwayAndDegenerateOccludersAreHarmless) {
  const cv::Mat img = SmoothImage(4);
  const Observation obs = Extract(AppearanceOptions(), img, kBox,
                                  {Box{1e300, 1e300, 1e300, 1e300}, Box{-1e300, -1e300, 10, 10},
                                   Box{kBox.left, kBox.top, 0, kBox.height}, Box{kBox.left, kBox.top, -5, 5}});
  EXPECT_DOUBLE_EQ(obs.visible_fraction(), 1.0);
  const Observation huge = Extract(AppearanceOptions(), img, Box{-1e12, -1e12, 2e12, 2e12});
  EXPECT_GE(huge.visible_fraction(), 0.0);
}

TEST(FeatureExtractorTest, FullyOccludedGivesEmptyObservationThatChangesNothing) {
  const cv::Mat img = SmoothImage(5);
  const Observation hidden = Extract(AppearanceOptions(), img, kBox, {Box{0, 0, kImgW, kImgH}});
  EXPECT_TRUE(hidden.empty());
  EXPECT_EQ(hidden.visible_fraction(), 0.0);
  AppearanceOptions o;
  o.normalize_by_stored = false;  // eq. 10 exactly as printed (dn)
  AppearanceModel model(o);
  common::Rng rng(7);
  model.Update(Extract(o, img), rng);
  const std::string before = model.Serialize();
  const auto rng_before = rng.state();
  model.Update(hidden, rng);
  EXPECT_EQ(model.Serialize(), before);
  EXPECT_EQ(rng.state(), rng_before);
  EXPECT_EQ(model.Similarity(hidden), 0.0);
}

TEST(AppearanceModelTest, EmptyModelHasZeroSimilarity) {
  AppearanceOptions o;
  o.normalize_by_stored = false;  // eq. 10 exactly as printed (dn)
  AppearanceModel model(o);
  EXPECT_TRUE(model.empty());
  EXPECT_EQ(model.Similarity(Extract(o, SmoothImage(6))), 0.0);
  EXPECT_EQ(model.Similarity(Observation()), 0.0);
}

TEST(AppearanceModelTest, SelfSimilarityIsStoredSamplesOverN) {
  const AppearanceOptions o = AlwaysLearn(5);
  const Observation obs = Extract(o, SmoothImage(7));
  AppearanceModel model(o);
  common::Rng rng(3);
  for (int i = 1; i <= 5; ++i) {
    model.Update(obs, rng);
    EXPECT_FALSE(model.empty());
    // Every visible cell holds i copies of the observation: i / n.
    EXPECT_DOUBLE_EQ(model.Similarity(obs), i / 5.0);
  }
  model.Update(obs, rng);
  EXPECT_DOUBLE_EQ(model.Similarity(obs), 1.0);
}

TEST(AppearanceModelTest, VeryDifferentImageHasZeroSimilarity) {
  const AppearanceOptions o = AlwaysLearn(5);
  AppearanceModel model(o);
  common::Rng rng(3);
  for (int i = 0; i < 5; ++i) model.Update(Extract(o, Solid(10, 10, 10)), rng);
  EXPECT_EQ(model.Similarity(Extract(o, Solid(240, 240, 240))), 0.0);
  EXPECT_EQ(model.Similarity(Extract(o, NoiseImage(8))), 0.0);
}

TEST(AppearanceModelTest, SimilarityStaysInUnitInterval) {
  AppearanceOptions o;
  o.normalize_by_stored = false;  // eq. 10 exactly as printed (dn)
  o.samples = 6;
  AppearanceModel model(o);
  common::Rng rng(11);
  const cv::Mat base = SmoothImage(9);
  for (int i = 0; i < 20; ++i) {
    model.Update(Extract(o, AddNoise(base, 100 + i, 25)), rng);
    const double s = model.Similarity(Extract(o, AddNoise(base, 200 + i, 25)));
    EXPECT_GE(s, 0.0);
    EXPECT_LE(s, 1.0);
  }
  EXPECT_GT(model.Similarity(Extract(o, base)), 0.3);
}

TEST(AppearanceModelTest, AdaptiveRateLearnsMatchesAndRarelyOutliers) {
  AppearanceOptions o;
  o.normalize_by_stored = false;  // eq. 10 exactly as printed (dn)
  o.samples = 10;
  o.spatial_weighting = false;
  const cv::Mat a = SmoothImage(10);
  const cv::Mat b = Solid(0, 255, 0);
  const Observation obs_a = Extract(o, a), obs_b = Extract(o, b);
  AppearanceModel model(o);
  common::Rng rng(5);
  model.Update(obs_a, rng);  // first sample: always learnt without spatial weighting
  EXPECT_DOUBLE_EQ(model.Similarity(obs_a), 1.0 / 10);
  AppearanceModel matching = model;
  matching.Update(obs_a, rng);
  EXPECT_GT(matching.Similarity(obs_a), 0.99 * 2 / 10);
  AppearanceModel outlier = model;
  outlier.Update(obs_b, rng);
  EXPECT_LT(outlier.Similarity(obs_b), 0.01 / 10);

  // The prose reading learns what differs instead.
  o.learn_novel = true;
  AppearanceModel novel(o);
  novel.Update(obs_a, rng);
  AppearanceModel novel_match = novel;
  novel_match.Update(obs_a, rng);
  EXPECT_LT(novel_match.Similarity(obs_a), 1.01 / 10);
  novel.Update(obs_b, rng);
  EXPECT_GT(novel.Similarity(obs_b), 0.99 / 10);
}

TEST(AppearanceModelTest, SpatialWeightingLearnsLessAwayFromTheCentre) {
  // Sum of counts over a region / (cells x n) measures how often it learnt.
  auto region_rates = [](bool spatial) {
    AppearanceOptions o = AlwaysLearn(255);
    o.spatial_weighting = spatial;
    const cv::Mat img = SmoothImage(12);
    AppearanceModel model(o);
    common::Rng rng(17);
    const Observation full = Extract(o, img);
    for (int i = 0; i < 60; ++i) model.Update(full, rng);
    // Centre: a box around the middle; edge: the top sixth of the box.
    const Box centre_only{kBox.left + 30, kBox.top + 60, 20, 40};
    std::vector<Box> hide_rim = {Box{0, 0, kImgW, centre_only.top},
                                 Box{0, centre_only.bottom(), kImgW, kImgH},
                                 Box{0, 0, centre_only.left, kImgH},
                                 Box{centre_only.right(), 0, kImgW, kImgH}};
    const double centre = model.Similarity(Extract(o, img, kBox, hide_rim));
    const double edge =
        model.Similarity(Extract(o, img, kBox, {Box{0, kBox.top + kBox.height / 6, kImgW, kImgH}}));
    return std::pair{centre * 255 / 60, edge * 255 / 60};
  };
  const auto [centre, edge] = region_rates(true);
  EXPECT_GT(centre, 0.98);
  // Top rows are about half a box height from u_c: G ~ exp(-28^2 / 16384).
  EXPECT_LT(edge, centre - 0.03);
  EXPECT_GT(edge, 0.85);
  const auto [flat_centre, flat_edge] = region_rates(false);
  EXPECT_DOUBLE_EQ(flat_centre, 1.0);
  EXPECT_DOUBLE_EQ(flat_edge, 1.0);
}

TEST(AppearanceModelTest, FullCellsReplaceARandomSample) {
  const AppearanceOptions o = AlwaysLearn(3);
  const Observation a = Extract(o, Solid(10, 10, 10)), b = Extract(o, Solid(240, 240, 240));
  AppearanceModel model(o);
  common::Rng rng(21);
  for (int i = 0; i < 3; ++i) model.Update(a, rng);
  const size_t full_bytes = model.MemoryBytes();
  model.Update(b, rng);
  EXPECT_DOUBLE_EQ(model.Similarity(a), 2.0 / 3);
  EXPECT_DOUBLE_EQ(model.Similarity(b), 1.0 / 3);
  EXPECT_EQ(model.MemoryBytes(), full_bytes);  // no growth past n
  model.Update(b, rng);
  // Random slots: some cells replaced the same slot twice, some another one.
  const double sa = model.Similarity(a);
  EXPECT_GT(sa, 1.0 / 3 + 0.05);
  EXPECT_LT(sa, 2.0 / 3 - 0.05);
  for (int i = 0; i < 40; ++i) model.Update(b, rng);
  EXPECT_LT(model.Similarity(a), 0.01);
  EXPECT_GT(model.Similarity(b), 0.99);
}

TEST(AppearanceModelTest, SameSeedSameModel) {
  AppearanceOptions o;
  o.normalize_by_stored = false;  // eq. 10 exactly as printed (dn)
  o.samples = 8;
  const cv::Mat base = SmoothImage(13);
  auto build = [&](uint64_t seed) {
    AppearanceModel model(o);
    common::Rng rng(seed);
    for (int i = 0; i < 12; ++i) model.Update(Extract(o, AddNoise(base, i, 30)), rng);
    return model.Serialize();
  };
  EXPECT_EQ(build(1), build(1));
  EXPECT_NE(build(1), build(2));
}

TEST(AppearanceModelTest, RawPixelTemplateKeepsTheLastObservation) {
  AppearanceOptions o;
  o.normalize_by_stored = false;  // eq. 10 exactly as printed (dn)
  o.raw_pixel_template = true;
  const Observation a = Extract(o, SmoothImage(14)), b = Extract(o, SmoothImage(15));
  AppearanceModel model(o);
  common::Rng rng(1);
  model.Update(a, rng);
  EXPECT_DOUBLE_EQ(model.Similarity(a), 1.0);
  model.Update(b, rng);
  EXPECT_DOUBLE_EQ(model.Similarity(b), 1.0);
  EXPECT_LT(model.Similarity(a), 0.5);
  EXPECT_EQ(rng.state(), common::Rng(1).state());
}

TEST(AppearanceModelTest, HistogramModeIgnoresLayout) {
  AppearanceOptions o = AlwaysLearn(4);
  o.representation = AppearanceOptions::Representation::kHistogram;
  o.use_lbp = false;
  ASSERT_OK(o.Validate());
  const cv::Mat img = SmoothImage(16);
  cv::Mat mirrored;
  cv::flip(img, mirrored, 1);
  const Box mirrored_box{kImgW - kBox.right(), kBox.top, kBox.width, kBox.height};
  AppearanceModel model(o);
  common::Rng rng(2);
  model.Update(Extract(o, img), rng);
  EXPECT_DOUBLE_EQ(model.Similarity(Extract(o, img)), 1.0 / 4);
  // A colour histogram does not see the mirror; a pixel template does.
  EXPECT_NEAR(model.Similarity(Extract(o, mirrored, mirrored_box)), 1.0 / 4, 0.1 / 4);
  EXPECT_LT(model.Similarity(Extract(o, Solid(0, 255, 0))), 0.8 / 4);
  AppearanceOptions p = AlwaysLearn(4);
  p.use_lbp = false;
  AppearanceModel pixel(p);
  pixel.Update(Extract(p, img), rng);
  EXPECT_LT(pixel.Similarity(Extract(p, mirrored, mirrored_box)), 0.7 / 4);

  // All groups, adaptive: stays in range and recognises itself best.
  AppearanceOptions h;
  h.normalize_by_stored = false;  // eq. 10 exactly as printed (dn)
  h.representation = AppearanceOptions::Representation::kHistogram;
  h.use_gradient = true;
  h.samples = 5;
  AppearanceModel hist(h);
  for (int i = 0; i < 8; ++i) hist.Update(Extract(h, AddNoise(img, i, 10)), rng);
  const double self = hist.Similarity(Extract(h, img));
  const double other = hist.Similarity(Extract(h, NoiseImage(3)));
  EXPECT_GT(self, other);
  EXPECT_LE(self, 1.0);
  EXPECT_GE(other, 0.0);
  ASSERT_OK_AND_ASSIGN(AppearanceModel back, AppearanceModel::Deserialize(hist.Serialize(), h));
  EXPECT_EQ(back.Similarity(Extract(h, img)), self);
}

TEST(AppearanceModelTest, SerializeRoundTripsAndRejectsCorruption) {
  AppearanceOptions o;
  o.normalize_by_stored = false;  // eq. 10 exactly as printed (dn)
  o.samples = 7;
  AppearanceModel model(o);
  common::Rng rng(4);
  const cv::Mat base = SmoothImage(17);
  for (int i = 0; i < 9; ++i) model.Update(Extract(o, AddNoise(base, i, 20)), rng);
  const std::string bytes = model.Serialize();
  EXPECT_EQ(bytes.substr(0, 4), "MOAM");
  ASSERT_OK_AND_ASSIGN(AppearanceModel back, AppearanceModel::Deserialize(bytes, o));
  EXPECT_EQ(back.Serialize(), bytes);
  const Observation probe = Extract(o, AddNoise(base, 99, 20));
  EXPECT_EQ(back.Similarity(probe), model.Similarity(probe));
  EXPECT_GT(model.MemoryBytes(), 7u * 4 * 64 * 64);
  // Updating the restored model continues identically.
  common::Rng r1(9), r2(9);
  model.Update(probe, r1);
  back.Update(probe, r2);
  EXPECT_EQ(back.Serialize(), model.Serialize());

  // Empty model round trip.
  ASSERT_OK_AND_ASSIGN(AppearanceModel empty_back, AppearanceModel::Deserialize(AppearanceModel(o).Serialize(), o));
  EXPECT_TRUE(empty_back.empty());

  std::string bad = bytes;
  bad[0] = 'X';
  EXPECT_THAT(AppearanceModel::Deserialize(bad, o), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("magic")));
  bad = bytes;
  bad[4] = 9;
  EXPECT_THAT(AppearanceModel::Deserialize(bad, o), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("version")));
  bad = bytes;
  bad[bytes.size() / 2] ^= 0x10;
  EXPECT_THAT(AppearanceModel::Deserialize(bad, o), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("checksum")));
  EXPECT_THAT(AppearanceModel::Deserialize(bytes.substr(0, bytes.size() - 1), o),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("size")));
  EXPECT_THAT(AppearanceModel::Deserialize("MOA", o), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("short")));
  AppearanceOptions other = o;
  other.template_width = 32;
  EXPECT_THAT(AppearanceModel::Deserialize(bytes, other),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("options do not match")));
  other = o;
  other.samples = 8;
  EXPECT_THAT(AppearanceModel::Deserialize(bytes, other),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("options do not match")));
  other = o;
  other.use_gradient = true;
  EXPECT_THAT(AppearanceModel::Deserialize(bytes, other),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("options do not match")));
}

// ---------------------------------------------------------------- kernels

class KernelGuard {
 public:
  explicit KernelGuard(ai::Kernel k) { ai::SetKernelForTesting(k); }
  ~KernelGuard() { ai::SetKernelForTesting(std::nullopt); }
};

struct KernelCase {
  const char* name;
  AppearanceOptions options;
};

std::vector<KernelCase> KernelCases() {
  std::vector<KernelCase> cases;
  AppearanceOptions o;
  o.normalize_by_stored = false;  // eq. 10 exactly as printed (dn)
  cases.push_back({"default_rgb_lbp", o});
  o.samples = 75;
  cases.push_back({"n75", o});
  o = {};
  o.use_gradient = true;
  cases.push_back({"all_groups_shared_tau", o});
  o.tau_color = 25;
  o.tau_lbp = 40;
  o.tau_gradient = 17.5;
  cases.push_back({"all_groups_own_tau", o});
  o = {};
  o.use_rgb = false;
  o.tau_lbp = 12;
  cases.push_back({"lbp_only", o});
  o = {};
  o.use_rgb = o.use_lbp = false;
  o.use_gradient = true;
  cases.push_back({"gradient_only", o});
  o = {};
  o.template_width = 37;
  o.template_height = 23;
  o.samples = 9;
  cases.push_back({"odd_template", o});
  o.learn_novel = true;
  cases.push_back({"odd_template_learn_novel", o});
  return cases;
}

// Per kernel: the similarities of a sequence of probes and the final model.
std::pair<std::vector<double>, std::string> RunSequence(const AppearanceOptions& o, ai::Kernel kernel) {
  KernelGuard guard(kernel);
  const cv::Mat base = SmoothImage(18);
  AppearanceModel model(o);
  common::Rng rng(77);
  std::vector<double> sims;
  for (int i = 0; i < 30; ++i) {
    const Box box{kBox.left + (i % 5) - 2, kBox.top + (i % 3), kBox.width, kBox.height};
    const std::vector<Box> occ = i % 4 == 0 ? std::vector<Box>{Box{0, 0, kBox.left + 20, kImgH}} : std::vector<Box>{};
    const Observation obs = Extract(o, AddNoise(base, 1000 + i, 8 + i), box, occ);
    sims.push_back(model.Similarity(obs));
    model.Update(obs, rng);
  }
  sims.push_back(model.Similarity(Extract(o, NoiseImage(5))));
  return {sims, model.Serialize()};
}

TEST(AppearanceKernelTest, AllPathsAreBitExact) {
  for (const KernelCase& c : KernelCases()) {
    SCOPED_TRACE(c.name);
    ASSERT_OK(c.options.Validate());
    const auto reference = RunSequence(c.options, ai::Kernel::kScalar);
    EXPECT_GT(reference.first.back() + reference.first[reference.first.size() - 2], 0.0);
    for (ai::Kernel k : {ai::Kernel::kAvx2, ai::Kernel::kAvx512}) {
      if (!ai::KernelSupported(k)) {
        std::printf("kernel %s not supported on this CPU: not compared\n", ai::KernelName(k));
        continue;
      }
      SCOPED_TRACE(ai::KernelName(k));
      const auto got = RunSequence(c.options, k);
      EXPECT_EQ(got.first, reference.first);
      EXPECT_TRUE(got.second == reference.second);
    }
  }
}

TEST(AppearanceKernelTest, RawKernelsAgreeOnRandomPlanes) {
  // Random bytes with random counts, masks and thresholds, unit count not a
  // multiple of the block.
  common::Rng rng(123);
  for (int trial = 0; trial < 40; ++trial) {
    const int units = 1 + static_cast<int>(rng.Below(700));
    const int padded = (units + 63) / 64 * 64;
    const int channels = 6;
    const int n = 1 + static_cast<int>(rng.Below(40));
    const size_t plane = padded + 64;
    std::vector<uint8_t> obs(channels * padded, 0), mask(padded, 0), counts(padded, 0),
        samples(n * channels * plane, 0);
    const int spread = 1 + static_cast<int>(rng.Below(256));
    for (int c = 0; c < channels; ++c) {
      for (int u = 0; u < units; ++u) obs[c * padded + u] = static_cast<uint8_t>(rng.Below(256));
    }
    for (int u = 0; u < units; ++u) {
      mask[u] = rng.Below(4) ? 0xFF : 0;
      counts[u] = static_cast<uint8_t>(rng.Below(n + 1));
      for (int k = 0; k < n; ++k) {
        for (int c = 0; c < channels; ++c) {
          const int v = obs[c * padded + u] + static_cast<int>(rng.Below(2 * spread + 1)) - spread;
          samples[(k * channels + c) * plane + u] = static_cast<uint8_t>(std::clamp(v, 0, 255));
        }
      }
    }
    ai::PlanarView v;
    v.obs = obs.data();
    v.obs_stride = padded;
    v.mask = mask.data();
    v.counts = counts.data();
    v.samples = samples.data();
    v.plane_stride = plane;
    v.channels = channels;
    v.units = units;
    v.padded_units = padded;
    v.num_samples = n;
    ai::MatchSpec s;
    const int groups = 1 + static_cast<int>(rng.Below(7));
    s.color = groups & 1 ? 0 : -1;
    s.lbp = groups & 2 ? 3 : -1;
    s.grad = groups & 4 ? 4 : -1;
    s.color_t = 1 + rng.Below(65025);
    s.lbp_limit = 1 + rng.Below(255);
    s.lbp_t = s.lbp_limit * s.lbp_limit - rng.Below(s.lbp_limit * 2 - 1);
    s.grad_t = 1 + rng.Below(65025);
    const uint64_t ref = ai::CountMatches(ai::Kernel::kScalar, v, s);
    std::vector<uint16_t> ref_key(padded);
    ai::MinKey(ai::Kernel::kScalar, v, s, ref_key.data());
    for (ai::Kernel k : {ai::Kernel::kAvx2, ai::Kernel::kAvx512}) {
      if (!ai::KernelSupported(k)) continue;
      SCOPED_TRACE(::testing::Message() << ai::KernelName(k) << " trial " << trial);
      EXPECT_EQ(ai::CountMatches(k, v, s), ref);
      std::vector<uint16_t> key(padded);
      ai::MinKey(k, v, s, key.data());
      EXPECT_EQ(key, ref_key);
    }
  }
}

TEST(AppearanceKernelTest, LearningRatesAgreeAndFollowTheFormula) {
  common::Rng rng(31);
  for (int trial = 0; trial < 20; ++trial) {
    const int w = 1 + static_cast<int>(rng.Below(70)), h = 1 + static_cast<int>(rng.Below(70));
    std::vector<uint32_t> gx(w), gy(h), t(w * h);
    std::vector<uint8_t> mask(w * h);
    // Fixed-point values in [0, 2^15], the ends included.
    auto fixed = [&] { return rng.Below(8) == 0 ? 32768u : static_cast<uint32_t>(rng.Below(32769)); };
    for (auto& g : gx) g = fixed();
    for (auto& g : gy) g = fixed();
    for (auto& v : t) v = fixed();
    for (auto& m : mask) m = rng.Below(3) ? 0xFF : 0;
    std::vector<uint32_t> ref(w * h);
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) {
        const uint64_t g = (static_cast<uint64_t>(gx[x]) * gy[y] + 16384) >> 15;
        ref[y * w + x] = mask[y * w + x] ? static_cast<uint32_t>(g * t[y * w + x]) : 0;
      }
    }
    for (ai::Kernel k : {ai::Kernel::kScalar, ai::Kernel::kAvx2, ai::Kernel::kAvx512}) {
      if (!ai::KernelSupported(k)) continue;
      SCOPED_TRACE(::testing::Message() << ai::KernelName(k) << " trial " << trial);
      std::vector<uint32_t> alpha(w * h, 7);
      ai::LearningRates(k, gx.data(), gy.data(), w, h, t.data(), mask.data(), alpha.data());
      EXPECT_EQ(alpha, ref);
    }
  }
}

TEST(AppearanceKernelTest, ActiveKernelIsSupported) {
  EXPECT_TRUE(ai::KernelSupported(ai::ActiveKernel()));
  EXPECT_TRUE(ai::KernelSupported(ai::Kernel::kScalar));
  std::printf("active appearance kernel: %s\n", ai::KernelName(ai::ActiveKernel()));
}

}  // namespace
}  // namespace moana::core

namespace moana::core {
namespace {

TEST(AppearanceModelTest, StoredNormalisationScoresTheFractionOfStoredSamplesThatMatch) {
  AppearanceOptions o = AlwaysLearn(5);
  o.normalize_by_stored = true;
  const Observation same = Extract(o, SmoothImage(7));
  AppearanceModel model(o);
  common::Rng rng(3);
  model.Update(same, rng);
  // One stored sample per visible cell, all matching: 1, where the paper's
  // dn normalisation would give 1/5.
  EXPECT_DOUBLE_EQ(model.Similarity(same), 1.0);
  model.Update(same, rng);
  EXPECT_DOUBLE_EQ(model.Similarity(same), 1.0);
  // A different image still scores low.
  EXPECT_LT(model.Similarity(Extract(o, NoiseImage(11))), 0.2);
}

}  // namespace
}  // namespace moana::core
