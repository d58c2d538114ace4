// Crops mode: a box's template patch made where the frame is decoded gives,
// with the frame's size and the occluders, exactly the observation that
// extraction from the frame gives (so the server never needs the frame),
// and the tracker takes the patches in place of the image.
#include "core/appearance/crops.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "core/appearance/appearance_model.h"
#include "core/common/random.h"
#include "core/tracker/tracker.h"
#include "tests/testing/images.h"
#include "tests/testing/status_matchers.h"

namespace moana::core {
namespace {

using ::moana::testing::StatusIs;
using ::testing::HasSubstr;

constexpr int kImgW = 320, kImgH = 240;

cv::Mat TexturedImage(uint64_t seed) {
  return testing::SmoothRandomImage(seed, cv::Size(kImgW, kImgH), cv::Size(40, 30));
}

// What a model learns from one observation, as bytes: equal bytes mean the
// observations agree in every feature and mask cell the update reads.
std::string Learned(const AppearanceOptions& o, const Observation& obs) {
  AppearanceModel model(o);
  common::Rng rng(7);
  model.Update(obs, rng);
  return model.Serialize();
}

struct Case {
  Box box;
  std::vector<Box> occluders;
};

std::vector<Case> Cases() {
  return {
      {{100, 40, 80, 160}, {}},                         // inside, shrunk
      {{10.3, 20.7, 30.2, 41.9}, {}},                   // inside, enlarged, fractional
      {{-15, 30, 60, 120}, {}},                         // over the left border
      {{290.5, 180.25, 50, 90}, {}},                    // over the right and bottom borders
      {{100, 40, 80, 160}, {{130, 100, 80, 160}}},      // half hidden
      {{100, 40, 80, 160}, {{0, 0, 320, 240}}},         // fully hidden: empty
      {{400, 40, 80, 160}, {}},                         // outside: empty
      {{318.5, 40, 30, 60}, {}},                        // 1.5 px inside: empty
  };
}

TEST(CropsTest, PatchPlusFrameSizeGivesExactlyTheFramesObservation) {
  const cv::Mat frame = TexturedImage(3);
  for (bool histogram : {false, true}) {
    AppearanceOptions o;
    o.use_gradient = true;
    if (histogram) o.representation = AppearanceOptions::Representation::kHistogram;
    const FeatureExtractor extractor(o);
    for (const Case& c : Cases()) {
      SCOPED_TRACE(::testing::PrintToString(std::vector<double>{c.box.left, c.box.top, c.box.width,
                                                              c.box.height}));
      ASSERT_OK_AND_ASSIGN(Observation direct, extractor.Extract(frame, c.box, c.occluders));
      ASSERT_OK_AND_ASSIGN(cv::Mat patch, extractor.MakeTemplate(frame, c.box));
      EXPECT_EQ(patch.cols, 64);
      EXPECT_EQ(patch.rows, 64);
      EXPECT_EQ(patch.type(), CV_8UC3);
      ASSERT_OK_AND_ASSIGN(Observation from_patch, extractor.ExtractFromTemplate(
                                                       patch, frame.size(), c.box, c.occluders));
      EXPECT_EQ(from_patch.empty(), direct.empty());
      EXPECT_EQ(from_patch.visible_cells(), direct.visible_cells());
      EXPECT_EQ(from_patch.visible_fraction(), direct.visible_fraction());
      EXPECT_EQ(Learned(o, from_patch), Learned(o, direct));
    }
  }
}

TEST(CropsTest, AnotherFramesPatchGivesAnotherObservation) {
  // The comparison above can fail: a patch of other pixels is told apart.
  AppearanceOptions o;
  const FeatureExtractor extractor(o);
  const Box box{100, 40, 80, 160};
  ASSERT_OK_AND_ASSIGN(Observation direct, extractor.Extract(TexturedImage(3), box, {}));
  ASSERT_OK_AND_ASSIGN(cv::Mat other, extractor.MakeTemplate(TexturedImage(4), box));
  ASSERT_OK_AND_ASSIGN(Observation from_other,
                       extractor.ExtractFromTemplate(other, cv::Size(kImgW, kImgH), box, {}));
  EXPECT_NE(Learned(o, from_other), Learned(o, direct));
}

TEST(CropsTest, CellsOutsideTheImageAreBlackAndAnOutsideBoxIsAllBlack) {
  const FeatureExtractor extractor{AppearanceOptions()};
  const cv::Mat white(kImgH, kImgW, CV_8UC3, cv::Scalar::all(255));
  ASSERT_OK_AND_ASSIGN(cv::Mat half, extractor.MakeTemplate(white, {-40, 0, 80, 160}));
  EXPECT_EQ(half.at<cv::Vec3b>(32, 0), cv::Vec3b(0, 0, 0));
  EXPECT_EQ(half.at<cv::Vec3b>(32, 63), cv::Vec3b(255, 255, 255));
  ASSERT_OK_AND_ASSIGN(cv::Mat outside, extractor.MakeTemplate(white, {400, 0, 80, 160}));
  EXPECT_EQ(cv::countNonZero(outside.reshape(1)), 0);
}

TEST(CropsTest, MakeTemplateRejectsBadInput) {
  const FeatureExtractor extractor{AppearanceOptions()};
  const cv::Mat frame = TexturedImage(1);
  EXPECT_THAT(extractor.MakeTemplate(cv::Mat(), {0, 0, 10, 10}).status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("CV_8UC3")));
  EXPECT_THAT(extractor.MakeTemplate(frame, {0, 0, NAN, 10}).status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("non-finite")));
  EXPECT_THAT(extractor.MakeTemplate(frame, {0, 0, 10, 10}, 0).status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("scale")));
  EXPECT_THAT(extractor.ExtractFromTemplate(cv::Mat(32, 32, CV_8UC3), frame.size(),
                                            {0, 0, 10, 10}, {})
                  .status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("64x64")));
  EXPECT_THAT(extractor.ExtractFromTemplate(cv::Mat(64, 64, CV_8UC3), cv::Size(0, 0),
                                            {0, 0, 10, 10}, {})
                  .status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("image size")));
}

TEST(CropsTest, MakeCropsNamesTheDetectionAndCropBytesAreRowMajorBgr) {
  const FeatureExtractor extractor{AppearanceOptions()};
  const cv::Mat frame = TexturedImage(2);
  std::vector<Detection> dets = {{{10, 10, 40, 80}, 1, -1}, {{50, 20, 30, 60}, 1, -1}};
  ASSERT_OK_AND_ASSIGN(std::vector<cv::Mat> crops, MakeCrops(extractor, frame, dets));
  ASSERT_EQ(crops.size(), 2u);
  const std::string bytes = CropBytes(crops[1]);
  ASSERT_EQ(bytes.size(), 64u * 64 * 3);
  const cv::Vec3b px = crops[1].at<cv::Vec3b>(5, 7);
  EXPECT_EQ(static_cast<uint8_t>(bytes[(5 * 64 + 7) * 3 + 0]), px[0]);
  EXPECT_EQ(static_cast<uint8_t>(bytes[(5 * 64 + 7) * 3 + 2]), px[2]);
  dets[1].box.width = INFINITY;
  EXPECT_THAT(MakeCrops(extractor, frame, dets).status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("detections[1]")));
}

TEST(CropsTest, ReducedDecodeFactorKeepsEveryBoxAtTemplateResolution) {
  AppearanceOptions o;  // 64 x 64
  auto det = [](double w, double h) { return Detection{{0, 0, w, h}, 1, -1}; };
  EXPECT_EQ(ReducedDecodeFactor({det(300, 300)}, o, 1.0, 4), 4);
  EXPECT_EQ(ReducedDecodeFactor({det(300, 300), det(130, 400)}, o, 1.0, 4), 2);
  EXPECT_EQ(ReducedDecodeFactor({det(300, 300), det(60, 400)}, o, 1.0, 4), 1);
  EXPECT_EQ(ReducedDecodeFactor({det(300, 300)}, o, 1.0, 2), 2);
  EXPECT_EQ(ReducedDecodeFactor({det(300, 300)}, o, 1.0, 1), 1);
  EXPECT_EQ(ReducedDecodeFactor({det(64, 128)}, o, 0.5, 4), 2);
  EXPECT_EQ(ReducedDecodeFactor({}, o, 1.0, 4), 4);
}

TEST(CropsTest, TrackerTakesCropsInsteadOfTheImageWithTheSameResult) {
  // Two trackers, one fed the frames, one the crops of the same frames:
  // the same outcomes and points, step by step (camera motion off: the
  // crops tracker has no frames to estimate it from).
  TrackerOptions o = TrackerOptions::Tuned();
  o.frame_rate_hz = 10;
  o.compensate_camera_motion = false;
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<Tracker> full, Tracker::Create(o, nullptr));
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<Tracker> crops, Tracker::Create(o, nullptr));
  const FeatureExtractor extractor(o.appearance);
  int tracked = 0;
  for (int f = 1; f <= 30; ++f) {
    cv::Mat frame = TexturedImage(100 + f % 3);
    FrameInput a;
    a.frame_index = f;
    a.timestamp_s = (f - 1) * 0.1;
    a.detections = {{{20.0 + 2 * f, 40, 40, 100}, 50, -1},
                    {{200.0 - 2 * f, 50, 42, 104}, 50, -1},
                    {{300.0, 100, 40, 100}, 50, -1}};  // over the right border
    a.image = &frame;
    FrameInput b = a;
    b.image = nullptr;
    ASSERT_OK_AND_ASSIGN(b.crops, MakeCrops(extractor, frame, b.detections));
    b.image_size = frame.size();
    ASSERT_OK_AND_ASSIGN(StepResult ra, full->Step(a));
    ASSERT_OK_AND_ASSIGN(StepResult rb, crops->Step(b));
    ASSERT_EQ(ra.detections.size(), rb.detections.size());
    for (size_t j = 0; j < ra.detections.size(); ++j) {
      EXPECT_EQ(ra.detections[j].track_id, rb.detections[j].track_id) << "frame " << f;
      tracked += ra.detections[j].track_id > 0;
    }
    ASSERT_EQ(ra.points.size(), rb.points.size());
  }
  EXPECT_GT(tracked, 0);
  EXPECT_EQ(full->Snapshot(), crops->Snapshot());
}

TEST(CropsTest, TrackerRejectsCropsThatDoNotFitTheDetections) {
  TrackerOptions o = TrackerOptions::Tuned();
  o.frame_rate_hz = 10;
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<Tracker> t, Tracker::Create(o, nullptr));
  FrameInput in;
  in.frame_index = 1;
  in.detections = {{{20, 40, 40, 100}, 50, -1}, {{100, 40, 40, 100}, 50, -1}};
  in.image_size = cv::Size(kImgW, kImgH);
  in.crops = {cv::Mat(64, 64, CV_8UC3, cv::Scalar::all(0))};
  EXPECT_THAT(t->Step(in).status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("1 patches for 2")));
  in.crops.push_back(cv::Mat(32, 64, CV_8UC3));
  EXPECT_THAT(t->Step(in).status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("crops[1]")));
  in.crops[1] = cv::Mat(64, 64, CV_8UC3, cv::Scalar::all(0));
  in.image_size = cv::Size();
  EXPECT_THAT(t->Step(in).status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("image_size")));
  in.image_size = cv::Size(kImgW, kImgH);
  EXPECT_OK(t->Step(in).status());
}

}  // namespace
}  // namespace moana::core
