#include "core/synth/synth.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "Eigen/Core"
#include "core/geometry/camera.h"
#include "core/synth/synth_command.h"
#include "core/synth/synth_world.h"
#include "opencv2/core.hpp"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "tests/testing/status_matchers.h"

namespace moana::core {
namespace {

namespace fs = std::filesystem;
using ::moana::testing::IsOk;
using ::moana::testing::StatusIs;
using ::testing::HasSubstr;

constexpr double kPi = 3.14159265358979323846;

std::string FreshDir(const std::string& name) {
  const fs::path dir = fs::path(MOANA_TEST_TMPDIR) / "synth_test" / name;
  std::error_code ec;
  fs::remove_all(dir, ec);
  fs::create_directories(dir.parent_path(), ec);
  return dir.string();
}

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::vector<std::vector<double>> ReadCsv(const std::string& path) {
  std::vector<std::vector<double>> rows;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    std::vector<double> row;
    std::stringstream ss(line);
    std::string field;
    while (std::getline(ss, field, ',')) row.push_back(std::stod(field));
    rows.push_back(row);
  }
  return rows;
}

// Our own reader of the "moana-camera v1" text, independent of core/geometry.
Eigen::Matrix<double, 3, 4> ReadProjection(const std::string& path, int* w, int* h) {
  std::ifstream in(path);
  std::string line;
  std::vector<std::string> lines;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    lines.push_back(line);
  }
  Eigen::Matrix<double, 3, 4> p = Eigen::Matrix<double, 3, 4>::Zero();
  EXPECT_GE(lines.size(), 6u);
  if (lines.size() < 6) return p;
  EXPECT_EQ(lines[0], "moana-camera v1");
  std::stringstream size(lines[1]);
  std::string key;
  size >> key >> *w >> *h;
  EXPECT_EQ(key, "image_size");
  EXPECT_EQ(lines[2], "projection");
  for (int r = 0; r < 3; ++r) {
    std::stringstream ss(lines[3 + r]);
    for (int c = 0; c < 4; ++c) ss >> p(r, c);
  }
  return p;
}

SynthOptions CiOptions(int frames) {
  auto o = SynthPreset("ci");
  EXPECT_THAT(o, IsOk());
  SynthOptions options = *o;
  options.frames = frames;
  return options;
}

TEST(SynthTest, SameSeedGivesByteIdenticalFilesAndAnotherSeedDiffers) {
  SynthOptions options = CiOptions(25);
  const std::string a = FreshDir("det_a"), b = FreshDir("det_b"), c = FreshDir("det_c");
  ASSERT_OK(GenerateSequence(options, a));
  ASSERT_OK(GenerateSequence(options, b));
  for (const char* file : {"gt/gt.txt", "det/det.txt", "img1/000001.jpg", "img1/000017.jpg",
                           "calib/camera.txt", "seqinfo.ini"}) {
    const std::string fa = ReadAll(a + "/" + file);
    EXPECT_FALSE(fa.empty()) << file;
    EXPECT_EQ(fa, ReadAll(b + "/" + file)) << file;
  }
  options.seed = 2;
  ASSERT_OK(GenerateSequence(options, c));
  EXPECT_NE(ReadAll(a + "/gt/gt.txt"), ReadAll(c + "/gt/gt.txt"));
  EXPECT_NE(ReadAll(a + "/det/det.txt"), ReadAll(c + "/det/det.txt"));
  EXPECT_NE(ReadAll(a + "/img1/000017.jpg"), ReadAll(c + "/img1/000017.jpg"));
}

TEST(SynthTest, WritesMotChallengeLayout) {
  const SynthOptions options = CiOptions(12);
  const std::string dir = FreshDir("layout");
  ASSERT_OK(GenerateSequence(options, dir));
  EXPECT_EQ(ReadAll(dir + "/seqinfo.ini"),
            "[Sequence]\nname=SYNTH-CI\nimDir=img1\nframeRate=10\nseqLength=12\nimWidth=320\n"
            "imHeight=240\nimExt=.jpg\n");
  for (int f = 1; f <= 12; ++f) {
    char name[32];
    std::snprintf(name, sizeof(name), "/img1/%06d.jpg", f);
    const cv::Mat img = cv::imread(dir + name);
    ASSERT_FALSE(img.empty()) << name;
    EXPECT_EQ(img.cols, 320);
    EXPECT_EQ(img.rows, 240);
  }
  EXPECT_FALSE(fs::exists(dir + "/img1/000013.jpg"));
  const auto gt = ReadCsv(dir + "/gt/gt.txt");
  ASSERT_FALSE(gt.empty());
  int last_frame = 0;
  for (const auto& row : gt) {
    ASSERT_EQ(row.size(), 10u);
    EXPECT_GE(row[0], last_frame);
    last_frame = static_cast<int>(row[0]);
    EXPECT_GE(row[1], 1);
    EXPECT_GT(row[4], 0);
    EXPECT_GT(row[5], 0);
    EXPECT_EQ(row[6], 1);
    EXPECT_EQ(row[9], -1);
    // At least partly inside the image.
    EXPECT_LT(row[2], 320);
    EXPECT_GT(row[2] + row[4], 0);
    EXPECT_LT(row[3], 240);
    EXPECT_GT(row[3] + row[5], 0);
  }
  const auto det = ReadCsv(dir + "/det/det.txt");
  ASSERT_FALSE(det.empty());
  for (const auto& row : det) {
    ASSERT_EQ(row.size(), 10u);
    EXPECT_EQ(row[1], -1);
    EXPECT_GE(row[6], 0);
    EXPECT_LE(row[6], 100);
    EXPECT_GE(row[2], 0);
    EXPECT_LE(row[2] + row[4], 320.01);
  }
  // The exact text format of a row.
  const std::string first = ReadAll(dir + "/gt/gt.txt").substr(0, ReadAll(dir + "/gt/gt.txt").find('\n'));
  EXPECT_THAT(first, ::testing::MatchesRegex(
                         "1,[0-9]+,-?[0-9]+\\.[0-9][0-9],-?[0-9]+\\.[0-9][0-9],[0-9]+\\.[0-9][0-9],"
                         "[0-9]+\\.[0-9][0-9],1\\.0000,-?[0-9]+\\.[0-9]{4},-?[0-9]+\\.[0-9]{4},-1\\.0000"));
}

TEST(SynthTest, GroundTruthWorldPointProjectsToBoxBottomCentre) {
  for (const char* preset : {"ci", "tud", "pets"}) {
    ASSERT_OK_AND_ASSIGN(SynthOptions options, SynthPreset(preset));
    options.frames = 40;
    options.write_images = false;
    const std::string dir = FreshDir(std::string("proj_") + preset);
    ASSERT_OK(GenerateSequence(options, dir));
    EXPECT_FALSE(fs::exists(dir + "/img1/000001.jpg"));
    int w = 0, h = 0;
    const Eigen::Matrix<double, 3, 4> p = ReadProjection(dir + "/calib/camera.txt", &w, &h);
    EXPECT_EQ(w, options.width);
    EXPECT_EQ(h, options.height);
    const auto gt = ReadCsv(dir + "/gt/gt.txt");
    ASSERT_GT(gt.size(), 20u) << preset;
    for (const auto& row : gt) {
      const Eigen::Vector3d q = p * Eigen::Vector4d(row[7], row[8], 0, 1);
      ASSERT_GT(q.z(), 0);
      EXPECT_NEAR(q.x() / q.z(), row[2] + 0.5 * row[4], 1.0) << preset << " frame " << row[0];
      EXPECT_NEAR(q.y() / q.z(), row[3] + row[5], 1.0) << preset << " frame " << row[0];
      // A person 1.5-1.95 m tall: the head top projects near the box top.
      const Eigen::Vector3d top15 = p * Eigen::Vector4d(row[7], row[8], 1.5, 1);
      const Eigen::Vector3d top20 = p * Eigen::Vector4d(row[7], row[8], 2.0, 1);
      EXPECT_LE(top20.y() / top20.z(), row[3] + 1.0);
      EXPECT_GE(top15.y() / top15.z(), row[3] - 1.0);
    }
  }
}

TEST(SynthTest, DetectorRecallHighForVisiblePeopleWithSomeFalsePositives) {
  ASSERT_OK_AND_ASSIGN(SynthOptions options, SynthPreset("pets"));
  options.frames = 300;
  ASSERT_OK_AND_ASSIGN(SynthSummary s, SimulateSequence(options));
  std::map<std::pair<int, int>, const SynthDetection*> by_truth;
  int false_positives = 0;
  double fp_score = 0, tp_score = 0;
  for (const SynthDetection& d : s.detections) {
    if (d.truth_id < 0) {
      ++false_positives;
      fp_score += d.score;
    } else {
      by_truth[{d.frame, d.truth_id}] = &d;
      tp_score += d.score;
    }
  }
  int visible = 0, visible_hit = 0, hidden = 0, hidden_hit = 0, matched = 0;
  double iou = 0;
  for (const SynthTruth& t : s.truth) {
    const auto it = by_truth.find({t.frame, t.id});
    const bool hit = it != by_truth.end();
    if (t.visibility >= 0.7 && t.box.height >= 16) {
      ++visible;
      visible_hit += hit;
    }
    if (t.visibility < 0.2) {
      ++hidden;
      hidden_hit += hit;
    }
    if (hit) {
      ++matched;
      iou += Iou(t.box, it->second->box);
    }
  }
  ASSERT_GT(visible, 500);
  EXPECT_GT(static_cast<double>(visible_hit) / visible, 0.88);
  EXPECT_LT(static_cast<double>(visible_hit) / visible, 0.99);
  EXPECT_EQ(hidden_hit, 0) << hidden << " rows under 20 % visible";
  ASSERT_GT(matched, 0);
  EXPECT_GT(iou / matched, 0.6);
  // ~0.4 false positives per frame.
  EXPECT_GT(false_positives, 40);
  EXPECT_LT(false_positives, 250);
  EXPECT_GT(tp_score / matched, fp_score / false_positives + 20);
}

TEST(SynthTest, OcclusionPresetHasLongOcclusions) {
  ASSERT_OK_AND_ASSIGN(SynthOptions options, SynthPreset("occlusion"));
  ASSERT_OK_AND_ASSIGN(SynthSummary s, SimulateSequence(options));
  // Rows wholly inside the image but mostly hidden: occluded, not clipped.
  std::map<int, std::vector<const SynthTruth*>> by_id;
  int hidden_inside = 0;
  for (const SynthTruth& t : s.truth) {
    by_id[t.id].push_back(&t);
    const bool inside = t.box.left >= 0 && t.box.top >= 0 && t.box.right() <= options.width &&
                        t.box.bottom() <= options.height;
    if (inside && t.visibility < 0.3) ++hidden_inside;
  }
  EXPECT_GT(hidden_inside, 10);
  // Someone fully seen (>= 80 %) is then hidden (< 50 %) for at least 5
  // frames in a row and later fully seen again.
  int long_occlusions = 0;
  for (const auto& [id, rows] : by_id) {
    int run = 0, longest = 0;
    bool seen_before = false;
    for (const SynthTruth* t : rows) {
      if (t->visibility < 0.5) {
        longest = std::max(longest, ++run);
        continue;
      }
      run = 0;
      if (t->visibility >= 0.8) {
        if (seen_before && longest >= 5) ++long_occlusions;
        seen_before = true;
        longest = 0;
      }
    }
  }
  EXPECT_GE(long_occlusions, 1);
}

TEST(SynthTest, PeopleEnterAndLeaveAndWalkAtRealisticSpeeds) {
  SynthOptions options = CiOptions(300);
  ASSERT_OK_AND_ASSIGN(SynthSummary s, SimulateSequence(options));
  std::map<int, std::vector<const SynthTruth*>> by_id;
  for (const SynthTruth& t : s.truth) by_id[t.id].push_back(&t);
  int entered = 0, left = 0;
  for (const auto& [id, rows] : by_id) {
    if (rows.front()->frame > 1) ++entered;
    if (rows.back()->frame < options.frames) ++left;
    for (size_t i = 1; i < rows.size(); ++i) {
      if (rows[i]->frame != rows[i - 1]->frame + 1) continue;
      const double step = std::hypot(rows[i]->world_x - rows[i - 1]->world_x,
                                     rows[i]->world_y - rows[i - 1]->world_y);
      EXPECT_LT(step * options.fps, 1.6 * 1.6) << "id " << id << " frame " << rows[i]->frame;
    }
  }
  EXPECT_GE(entered, 3);
  EXPECT_GE(left, 3);
  EXPECT_GT(s.people, 6);
}

// Mean colour of the centre of the torso of a person rendered alone.
cv::Vec3d TorsoColour(const SynthCamera& cam, const SynthPerson& p) {
  cv::Mat img(cam.height, cam.width, CV_8UC3, cv::Scalar(100, 100, 100));
  DrawPerson(cam, p, img);
  const auto box = PersonBox(cam, p);
  EXPECT_TRUE(box.has_value());
  if (!box) return {};
  const cv::Rect r(static_cast<int>(box->center_x() - 0.12 * box->width),
                   static_cast<int>(box->top + 0.25 * box->height),
                   std::max(1, static_cast<int>(0.24 * box->width)),
                   std::max(1, static_cast<int>(0.2 * box->height)));
  const cv::Scalar m = cv::mean(img(r & cv::Rect(0, 0, img.cols, img.rows)));
  return {m[0], m[1], m[2]};
}

TEST(SynthTest, ShirtFrontDiffersFromBackDependingOnWalkingDirection) {
  const SynthCamera cam = MakeSynthCamera(640, 480, 5, 30, 60);
  common::Rng rng(3);
  for (int k = 0; k < 6; ++k) {
    SynthPerson p;
    p.pos = Eigen::Vector2d(0, 8);
    p.phase = 0;
    p.look = RandomLook(rng, /*similar=*/k % 2 == 1);
    p.heading = -kPi / 2;  // towards the camera: the front is seen
    const cv::Vec3d front = TorsoColour(cam, p);
    p.heading = kPi / 2;  // away: the back is seen
    const cv::Vec3d back = TorsoColour(cam, p);
    EXPECT_GT(cv::norm(front - back), 25) << "look " << k;
    // Walking sideways shows neither the front pattern nor the back.
    p.heading = 0;
    EXPECT_TRUE(PersonBox(cam, p).has_value());
  }
}

TEST(SynthTest, NearerPersonOccludesFartherOne) {
  ASSERT_OK_AND_ASSIGN(SynthOptions options, SynthPreset("tud"));
  options.frames = 179;
  ASSERT_OK_AND_ASSIGN(SynthSummary s, SimulateSequence(options));
  int occluded_by_people = 0;
  for (const SynthTruth& t : s.truth) {
    const bool inside = t.box.left >= 0 && t.box.right() <= options.width;
    if (inside && t.visibility < 0.6) ++occluded_by_people;
  }
  EXPECT_GT(occluded_by_people, 20);
}

TEST(SynthTest, PixelsDrawnBySimilarClothesPresetAreSimilar) {
  ASSERT_OK_AND_ASSIGN(SynthOptions options, SynthPreset("similar"));
  common::Rng rng(5);
  const SynthLook a = RandomLook(rng, true);
  const SynthLook b = RandomLook(rng, true);
  EXPECT_LT(cv::norm(a.shirt - b.shirt), 20);
  EXPECT_TRUE(options.similar_clothes);
  const SynthLook c = RandomLook(rng, false);
  const SynthLook d = RandomLook(rng, false);
  const SynthLook e = RandomLook(rng, false);
  EXPECT_GT(std::max({cv::norm(c.shirt - d.shirt), cv::norm(c.shirt - e.shirt), cv::norm(d.shirt - e.shirt)}), 20);
}

// Counts walking-direction reversals (over 100 degrees within 0.5 s) in
// the ground truth, and how many of them happened while hidden.
std::pair<int, int> Reversals(const SynthSummary& s, double fps) {
  std::map<int, std::vector<const SynthTruth*>> by_id;
  for (const SynthTruth& t : s.truth) by_id[t.id].push_back(&t);
  int reversals = 0, hidden = 0;
  const int lag = std::max(1, static_cast<int>(std::lround(0.25 * fps)));
  for (const auto& [id, rows] : by_id) {
    for (size_t i = 2 * lag; i < rows.size(); ++i) {
      const SynthTruth& a = *rows[i - 2 * lag];
      const SynthTruth& b = *rows[i - lag];
      const SynthTruth& c = *rows[i];
      if (c.frame - a.frame != 2 * lag) continue;  // left the image in between
      const double v1x = b.world_x - a.world_x, v1y = b.world_y - a.world_y;
      const double v2x = c.world_x - b.world_x, v2y = c.world_y - b.world_y;
      const double n1 = std::hypot(v1x, v1y), n2 = std::hypot(v2x, v2y);
      if (n1 < 1e-6 || n2 < 1e-6) continue;
      if ((v1x * v2x + v1y * v2y) / (n1 * n2) < std::cos(100.0 * M_PI / 180)) {
        ++reversals;
        if (b.visibility < 0.5) ++hidden;
        i += 2 * lag;  // count each turn once
      }
    }
  }
  return {reversals, hidden};
}

TEST(SynthTest, CrossingPresetTurnsPeopleBackWhileHidden) {
  ASSERT_OK_AND_ASSIGN(SynthOptions o, SynthPreset("crossing"));
  o.write_images = false;
  ASSERT_OK_AND_ASSIGN(SynthSummary turning, SimulateSequence(o));
  const auto [reversals, hidden] = Reversals(turning, o.fps);
  EXPECT_GE(reversals, 3);
  EXPECT_GE(hidden, reversals / 2);  // they turn out of sight
  o.turn_when_hidden = 0;
  ASSERT_OK_AND_ASSIGN(SynthSummary straight, SimulateSequence(o));
  EXPECT_EQ(Reversals(straight, o.fps).first, 0);
  o.turn_when_hidden = -1;
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("turn_when_hidden")));
}

TEST(SynthTest, EveryPresetIsValid) {
  const std::vector<std::string> names = SynthPresetNames();
  EXPECT_THAT(names, ::testing::ElementsAre("pets", "tud", "crowd", "similar", "occlusion", "crossing", "ci",
                                            "pets-prob", "tud-margin", "grid", "pan", "shake", "lowfps",
                                            "highfps", "small", "large"));
  for (const std::string& name : names) {
    ASSERT_OK_AND_ASSIGN(SynthOptions o, SynthPreset(name));
    EXPECT_OK(o.Validate()) << name;
    EXPECT_FALSE(SynthPresetDescription(name).empty());
  }
  ASSERT_OK_AND_ASSIGN(SynthOptions pets, SynthPreset("pets"));
  EXPECT_EQ(pets.width, 768);
  EXPECT_EQ(pets.height, 576);
  EXPECT_EQ(pets.fps, 7);
  EXPECT_EQ(pets.frames, 795);
  ASSERT_OK_AND_ASSIGN(SynthOptions tud, SynthPreset("tud"));
  EXPECT_EQ(tud.frames, 179);
  EXPECT_EQ(tud.fps, 25);
  EXPECT_THAT(SynthPreset("petz"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("petz")));
}

TEST(SynthTest, BadOptionsAreRejectedNamingTheField) {
  const SynthOptions good = CiOptions(5);
  struct Case {
    const char* field;
    SynthOptions options;
  };
  std::vector<Case> cases;
  auto add = [&](const char* field, auto mutate) {
    SynthOptions o = good;
    mutate(o);
    cases.push_back({field, o});
  };
  add("width", [](SynthOptions& o) { o.width = 10; });
  add("height", [](SynthOptions& o) { o.height = 100000; });
  add("fps", [](SynthOptions& o) { o.fps = 0; });
  add("fps", [](SynthOptions& o) { o.fps = std::nan(""); });
  add("frames", [](SynthOptions& o) { o.frames = 0; });
  add("people", [](SynthOptions& o) { o.people = -1; });
  add("camera_tilt_deg", [](SynthOptions& o) { o.camera_tilt_deg = 90; });
  add("speed_max_mps", [](SynthOptions& o) { o.speed_max_mps = 0.5; });
  add("jpeg_quality", [](SynthOptions& o) { o.jpeg_quality = 0; });
  add("detector_recall", [](SynthOptions& o) { o.detector_recall = 1.5; });
  add("name", [](SynthOptions& o) { o.name = "a\nb"; });
  add("score_model", [](SynthOptions& o) { o.score_model = static_cast<ScoreModel>(7); });
  add("score_floor", [](SynthOptions& o) {
    o.score_model = ScoreModel::kProbability;
    o.score_floor = 2;
  });
  add("score_floor", [](SynthOptions& o) { o.score_floor = std::nan(""); });
  add("score_floor", [](SynthOptions& o) { o.score_floor = -1; });  // below kAcf's 0
  add("jitter_style", [](SynthOptions& o) { o.jitter_style = static_cast<JitterStyle>(5); });
  add("grid_scale_step", [](SynthOptions& o) { o.grid_scale_step = 1; });
  add("grid_stride_px", [](SynthOptions& o) { o.grid_stride_px = 0; });
  add("box_bias", [](SynthOptions& o) { o.box_bias = 0.5; });
  add("pan_deg_per_s", [](SynthOptions& o) { o.pan_deg_per_s = 100; });
  add("pan_sweep_deg", [](SynthOptions& o) { o.pan_sweep_deg = -1; });
  add("pan_sweep_period_s", [](SynthOptions& o) { o.pan_sweep_period_s = 0; });
  add("shake_px", [](SynthOptions& o) { o.shake_px = -1; });
  for (const Case& c : cases) {
    EXPECT_THAT(c.options.Validate(), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr(c.field)));
    const std::string dir = FreshDir("bad");
    EXPECT_THAT(GenerateSequence(c.options, dir),
                StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr(c.field)));
    EXPECT_FALSE(fs::exists(dir)) << "nothing is written for bad options";
  }
}

TEST(SynthTest, RefusesNonEmptyFolderUnlessOverwrite) {
  SynthOptions options = CiOptions(3);
  const std::string dir = FreshDir("overwrite");
  ASSERT_OK(GenerateSequence(options, dir));
  EXPECT_THAT(GenerateSequence(options, dir),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr(dir)));
  options.overwrite = true;
  options.frames = 2;
  ASSERT_OK(GenerateSequence(options, dir));
  EXPECT_TRUE(fs::exists(dir + "/img1/000002.jpg"));
  EXPECT_FALSE(fs::exists(dir + "/img1/000003.jpg")) << "stale frames are removed";
}

TEST(SynthTest, UnwritableFolderErrorNamesThePath) {
  const std::string dir = FreshDir("unwritable");
  fs::create_directories(dir);
  std::ofstream(dir + "/file") << "x";
  const std::string target = dir + "/file/seq";
  const absl::Status status = GenerateSequence(CiOptions(2), target);
  EXPECT_FALSE(status.ok());
  EXPECT_THAT(std::string(status.message()), HasSubstr(target));
}

TEST(SynthTest, CommandParsesFlagsAndExitsTwoOnBadInput) {
  const std::string dir = FreshDir("command");
  const char* ok_args[] = {dir.c_str(), "--preset", "ci", "--frames", "4", "--seed", "9", "--quiet"};
  EXPECT_EQ(RunSynthCommand(8, ok_args), 0);
  EXPECT_TRUE(fs::exists(dir + "/img1/000004.jpg"));
  EXPECT_FALSE(fs::exists(dir + "/img1/000005.jpg"));
  EXPECT_THAT(ReadAll(dir + "/seqinfo.ini"), HasSubstr("seqLength=4"));
  // Again without --overwrite: refused.
  EXPECT_EQ(RunSynthCommand(8, ok_args), 2);
  const char* overwrite_args[] = {dir.c_str(), "--preset", "ci", "--frames", "3",
                                  "--people", "2", "--overwrite", "--quiet"};
  EXPECT_EQ(RunSynthCommand(9, overwrite_args), 0);
  const char* list[] = {"--list-presets"};
  EXPECT_EQ(RunSynthCommand(1, list), 0);
  const std::string bad_dir = FreshDir("command_bad");
  const char* bad_preset[] = {bad_dir.c_str(), "--preset", "nope", "--quiet"};
  EXPECT_EQ(RunSynthCommand(4, bad_preset), 2);
  const char* bad_frames[] = {bad_dir.c_str(), "--preset", "ci", "--frames", "0", "--quiet"};
  EXPECT_EQ(RunSynthCommand(6, bad_frames), 2);
  const char* bad_flag[] = {bad_dir.c_str(), "--preset", "ci", "--bogus", "1", "--quiet"};
  EXPECT_EQ(RunSynthCommand(6, bad_flag), 2);
  const char* no_dir[] = {"--preset", "ci", "--quiet"};
  EXPECT_EQ(RunSynthCommand(3, no_dir), 2);
  const char* bad_seed[] = {bad_dir.c_str(), "--seed", "x", "--quiet"};
  EXPECT_EQ(RunSynthCommand(4, bad_seed), 2);
  const char* bad_model[] = {bad_dir.c_str(), "--preset", "ci", "--score-model", "svm", "--quiet"};
  EXPECT_EQ(RunSynthCommand(6, bad_model), 2);
  const char* bad_floor[] = {bad_dir.c_str(), "--preset", "ci", "--score-model", "probability",
                             "--score-floor", "3", "--quiet"};
  EXPECT_EQ(RunSynthCommand(8, bad_floor), 2);
  EXPECT_FALSE(fs::exists(bad_dir));
}

TEST(SynthTest, SimulateMatchesWrittenFiles) {
  SynthOptions options = CiOptions(15);
  options.write_images = false;
  const std::string dir = FreshDir("simulate");
  SynthSummary written;
  ASSERT_OK(GenerateSequence(options, dir, &written));
  ASSERT_OK_AND_ASSIGN(SynthSummary simulated, SimulateSequence(options));
  ASSERT_EQ(simulated.truth.size(), written.truth.size());
  ASSERT_EQ(simulated.detections.size(), written.detections.size());
  EXPECT_EQ(ReadCsv(dir + "/gt/gt.txt").size(), simulated.truth.size());
  EXPECT_EQ(ReadCsv(dir + "/det/det.txt").size(), simulated.detections.size());
  for (size_t i = 0; i < simulated.truth.size(); ++i) {
    EXPECT_EQ(simulated.truth[i].box, written.truth[i].box);
  }
}

// Integration with core/geometry: the written calibration loads, and the
// ground-truth boxes measure as people of 1.5-1.95 m standing at their
// world points.
TEST(SynthTest, CalibrationLoadsAndBoxesMeasureAsPeople) {
  ASSERT_OK_AND_ASSIGN(SynthOptions options, SynthPreset("pets"));
  options.frames = 30;
  options.write_images = false;
  const std::string dir = FreshDir("geometry");
  ASSERT_OK(GenerateSequence(options, dir));
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<Camera> camera, LoadCamera(dir + "/calib/camera.txt"));
  EXPECT_EQ(camera->image_width(), options.width);
  EXPECT_EQ(camera->image_height(), options.height);
  int measured = 0;
  for (const auto& row : ReadCsv(dir + "/gt/gt.txt")) {
    const Box box{row[2], row[3], row[4], row[5]};
    if (box.left < 0 || box.top < 0 || box.right() > options.width || box.bottom() > options.height) {
      continue;
    }
    ASSERT_OK_AND_ASSIGN(BoxGeometry g, MeasureBox(*camera, box));
    EXPECT_NEAR(g.foot_m.x(), row[7], 0.05);
    EXPECT_NEAR(g.foot_m.y(), row[8], 0.05);
    EXPECT_GT(g.height_m, 1.4);
    EXPECT_LT(g.height_m, 2.1);
    ++measured;
  }
  EXPECT_GT(measured, 50);
}

TEST(SynthTest, IlluminationDriftsOverTime) {
  auto mean_grey = [](const std::string& path) {
    const cv::Mat img = cv::imread(path, cv::IMREAD_GRAYSCALE);
    EXPECT_FALSE(img.empty()) << path;
    return img.empty() ? 0.0 : cv::mean(img)[0];
  };
  SynthOptions options = CiOptions(80);
  options.people = 0;
  options.false_positives_per_frame = 0;
  const std::string drift = FreshDir("drift"), steady = FreshDir("steady");
  ASSERT_OK(GenerateSequence(options, drift));
  options.illumination_drift = 0;
  ASSERT_OK(GenerateSequence(options, steady));
  double drift_range = 0, steady_range = 0;
  for (const char* frame : {"/img1/000020.jpg", "/img1/000040.jpg", "/img1/000080.jpg"}) {
    drift_range = std::max(drift_range, std::abs(mean_grey(drift + frame) -
                                                 mean_grey(drift + "/img1/000001.jpg")));
    steady_range = std::max(steady_range, std::abs(mean_grey(steady + frame) -
                                                   mean_grey(steady + "/img1/000001.jpg")));
  }
  EXPECT_GT(drift_range, 2.0);
  EXPECT_LT(steady_range, 0.5);
}

// ------------------------------------------------- detector and camera variants

// FNV-1a 64 of a file's bytes.
uint64_t Fnv1a(const std::string& bytes) {
  uint64_t h = 0xcbf29ce484222325ULL;
  for (const unsigned char c : bytes) h = (h ^ c) * 0x100000001b3ULL;
  return h;
}

TEST(SynthTest, CiPresetTextFilesKeepTheirDigests) {
  // Pinned before the score models, grid jitter and camera motion were
  // added: options at their defaults must give the same sequence as before.
  ASSERT_OK_AND_ASSIGN(SynthOptions options, SynthPreset("ci"));
  options.write_images = false;
  const std::string dir = FreshDir("ci_digest");
  ASSERT_OK(GenerateSequence(options, dir));
  EXPECT_EQ(Fnv1a(ReadAll(dir + "/gt/gt.txt")), 0xb6001c0b48b6e84bULL);
  EXPECT_EQ(Fnv1a(ReadAll(dir + "/det/det.txt")), 0x3710fad6ce2efe7bULL);
  EXPECT_EQ(Fnv1a(ReadAll(dir + "/calib/camera.txt")), 0x082332a4eb96501bULL);
}

// Detections split into true and false positives.
struct Split {
  std::vector<const SynthDetection*> tp, fp;
};

Split SplitDetections(const SynthSummary& s) {
  Split out;
  for (const SynthDetection& d : s.detections) (d.truth_id < 0 ? out.fp : out.tp).push_back(&d);
  return out;
}

double MeanScore(const std::vector<const SynthDetection*>& dets) {
  double sum = 0;
  for (const SynthDetection* d : dets) sum += d->score;
  return dets.empty() ? 0 : sum / dets.size();
}

TEST(SynthTest, ProbabilityScoresLieInUnitIntervalAndRespectTheFloor) {
  ASSERT_OK_AND_ASSIGN(SynthOptions options, SynthPreset("pets-prob"));
  options.frames = 250;
  EXPECT_EQ(options.score_model, ScoreModel::kProbability);
  EXPECT_EQ(options.score_floor, 0.5);
  ASSERT_OK_AND_ASSIGN(SynthSummary floored, SimulateSequence(options));
  ASSERT_GT(floored.detections.size(), 300u);
  for (const SynthDetection& d : floored.detections) {
    EXPECT_GE(d.score, 0.5);
    EXPECT_LE(d.score, 1.0);
  }
  options.score_floor = -std::numeric_limits<double>::infinity();
  ASSERT_OK_AND_ASSIGN(SynthSummary all, SimulateSequence(options));
  int below = 0;
  for (const SynthDetection& d : all.detections) {
    EXPECT_GE(d.score, 0.0);
    EXPECT_LE(d.score, 1.0);
    below += d.score < 0.5;
  }
  EXPECT_GT(below, 50) << "false positives and hidden people score under the floor";
  // The floor only removes rows: everything at or above it is as before.
  EXPECT_EQ(floored.detections.size(), all.detections.size() - below);
  // Fully visible true positives mostly score 0.8-0.99.
  int visible = 0, confident = 0;
  std::map<std::pair<int, int>, double> visibility;
  for (const SynthTruth& t : all.truth) visibility[{t.frame, t.id}] = t.visibility;
  for (const SynthDetection* d : SplitDetections(all).tp) {
    if (visibility[{d->frame, d->truth_id}] < 0.9 || d->box.height < 50) continue;
    ++visible;
    confident += d->score >= 0.8 && d->score <= 0.995;
  }
  ASSERT_GT(visible, 200);
  EXPECT_GT(static_cast<double>(confident) / visible, 0.85);
}

TEST(SynthTest, MarginScoresIncludeNegatives) {
  ASSERT_OK_AND_ASSIGN(SynthOptions options, SynthPreset("tud-margin"));
  EXPECT_EQ(options.score_model, ScoreModel::kMargin);
  ASSERT_OK_AND_ASSIGN(SynthSummary s, SimulateSequence(options));
  const Split split = SplitDetections(s);
  ASSERT_GT(split.fp.size(), 40u);
  int negative = 0;
  for (const SynthDetection& d : s.detections) {
    negative += d.score < 0;
    EXPECT_GT(d.score, -3);
    EXPECT_LT(d.score, 5);
  }
  EXPECT_GT(negative, 20);
  for (const SynthDetection* d : split.fp) {
    EXPECT_GE(d->score, -1.0);
    EXPECT_LE(d->score, 1.0);
  }
  EXPECT_GT(MeanScore(split.tp), 1.5);
}

TEST(SynthTest, TruePositivesScoreHigherThanFalsePositivesAndRiseWithVisibility) {
  for (const ScoreModel model : {ScoreModel::kAcf, ScoreModel::kProbability, ScoreModel::kMargin}) {
    ASSERT_OK_AND_ASSIGN(SynthOptions options, SynthPreset("tud"));
    options.score_model = model;
    options.false_positives_per_frame = 1.5;
    ASSERT_OK_AND_ASSIGN(SynthSummary s, SimulateSequence(options));
    const Split split = SplitDetections(s);
    ASSERT_GT(split.fp.size(), 100u) << ScoreModelName(model);
    EXPECT_GT(MeanScore(split.tp), MeanScore(split.fp)) << ScoreModelName(model);
    // The distributions overlap, as a real detector's do.
    double tp_min = 1e9, fp_max = -1e9;
    for (const SynthDetection* d : split.tp) tp_min = std::min(tp_min, d->score);
    for (const SynthDetection* d : split.fp) fp_max = std::max(fp_max, d->score);
    EXPECT_LT(tp_min, fp_max) << ScoreModelName(model);
    // A low score carries information: partly hidden people score lower.
    std::map<std::pair<int, int>, double> visibility;
    for (const SynthTruth& t : s.truth) visibility[{t.frame, t.id}] = t.visibility;
    std::vector<const SynthDetection*> hidden, seen;
    for (const SynthDetection* d : split.tp) {
      const double v = visibility[{d->frame, d->truth_id}];
      if (v < 0.6) hidden.push_back(d);
      if (v >= 0.9) seen.push_back(d);
    }
    ASSERT_GT(hidden.size(), 10u) << ScoreModelName(model);
    EXPECT_GT(MeanScore(seen), MeanScore(hidden)) << ScoreModelName(model);
  }
}

TEST(SynthTest, ScoreModelChangesScoresOnlyNotBoxes) {
  SynthOptions options = CiOptions(60);
  ASSERT_OK_AND_ASSIGN(SynthSummary acf, SimulateSequence(options));
  options.score_model = ScoreModel::kMargin;
  ASSERT_OK_AND_ASSIGN(SynthSummary margin, SimulateSequence(options));
  ASSERT_EQ(acf.detections.size(), margin.detections.size());
  for (size_t i = 0; i < acf.detections.size(); ++i) {
    EXPECT_EQ(acf.detections[i].box, margin.detections[i].box) << i;
  }
}

TEST(SynthTest, GridJitterQuantisesPositionsAndScales) {
  ASSERT_OK_AND_ASSIGN(SynthOptions options, SynthPreset("grid"));
  options.frames = 100;
  // Fraction of unclipped true positives whose box is on the grid.
  auto on_grid = [](const SynthOptions& o, const SynthSummary& s) {
    int total = 0, on = 0;
    for (const SynthDetection& d : s.detections) {
      const Box& b = d.box;
      if (d.truth_id < 0 || b.left <= 0 || b.top <= 0 || b.right() >= o.width || b.bottom() >= o.height) {
        continue;  // clipped boxes leave the grid
      }
      ++total;
      const double k_h = std::log(b.height) / std::log(o.grid_scale_step);
      const double k_w = std::log(b.width) / std::log(o.grid_scale_step);
      const double stride = o.grid_stride_px * b.height / 100;
      const bool ok = std::abs(k_h - std::round(k_h)) < 1e-6 && std::abs(k_w - std::round(k_w)) < 1e-6 &&
                      std::abs(b.left / stride - std::round(b.left / stride)) < 1e-6 &&
                      std::abs(b.top / stride - std::round(b.top / stride)) < 1e-6;
      on += ok;
    }
    EXPECT_GT(total, 200);
    return total == 0 ? 0.0 : static_cast<double>(on) / total;
  };
  ASSERT_OK_AND_ASSIGN(SynthSummary grid, SimulateSequence(options));
  EXPECT_EQ(on_grid(options, grid), 1.0);
  // Distinct heights come in few steps: about log(range)/log(1.09).
  std::set<double> heights;
  for (const SynthDetection& d : grid.detections) {
    if (d.truth_id >= 0) heights.insert(d.box.height);
  }
  EXPECT_LT(heights.size(), 60u);
  options.jitter_style = JitterStyle::kGaussian;
  ASSERT_OK_AND_ASSIGN(SynthSummary gaussian, SimulateSequence(options));
  EXPECT_LT(on_grid(options, gaussian), 0.05);
}

TEST(SynthTest, BoxBiasIsConsistentForEachPerson) {
  // Mean over a person's detections of the foot offset, as a fraction of the
  // box height; with a bias the means spread out between people.
  auto spread = [](const SynthSummary& s) {
    std::map<std::pair<int, int>, const SynthTruth*> truth;
    for (const SynthTruth& t : s.truth) truth[{t.frame, t.id}] = &t;
    std::map<int, std::pair<double, int>> by_id;
    for (const SynthDetection& d : s.detections) {
      if (d.truth_id < 0) continue;
      const SynthTruth* t = truth[{d.frame, d.truth_id}];
      if (t->box.bottom() >= 480 || d.box.bottom() >= 480) continue;
      auto& [sum, n] = by_id[d.truth_id];
      sum += (d.box.bottom() - t->box.bottom()) / t->box.height;
      ++n;
    }
    double s2 = 0;
    int ids = 0;
    for (const auto& [id, sn] : by_id) {
      if (sn.second < 10) continue;
      const double mean = sn.first / sn.second;
      s2 += mean * mean;
      ++ids;
    }
    EXPECT_GT(ids, 5);
    return ids == 0 ? 0.0 : std::sqrt(s2 / ids);
  };
  ASSERT_OK_AND_ASSIGN(SynthOptions options, SynthPreset("tud"));
  ASSERT_OK_AND_ASSIGN(SynthSummary plain, SimulateSequence(options));
  options.box_bias = 0.08;
  ASSERT_OK_AND_ASSIGN(SynthSummary biased, SimulateSequence(options));
  EXPECT_GT(spread(biased), 0.04);
  EXPECT_LT(spread(plain), 0.02);
}

// Sub-pixel shift of frame b against frame a over a central window of the
// ground (phase correlation of the grey images).
cv::Point2d FrameShift(const std::string& a, const std::string& b, const cv::Rect& window) {
  cv::Mat ga = cv::imread(a, cv::IMREAD_GRAYSCALE), gb = cv::imread(b, cv::IMREAD_GRAYSCALE);
  EXPECT_FALSE(ga.empty() || gb.empty()) << a << " " << b;
  if (ga.empty() || gb.empty()) return {};
  cv::Mat fa, fb;
  ga(window).convertTo(fa, CV_64F);
  gb(window).convertTo(fb, CV_64F);
  return cv::phaseCorrelate(fa, fb);
}

SynthOptions EmptyScene(int frames) {
  SynthOptions o = CiOptions(frames);
  o.width = 640;
  o.height = 480;
  o.people = 0;
  o.false_positives_per_frame = 0;
  o.noise_sigma = 0;
  o.illumination_drift = 0;
  o.pillars = 0;
  return o;
}

TEST(SynthTest, PanningCameraMovesTheBackgroundByThePanAndWritesNoCalib) {
  SynthOptions o = EmptyScene(3);
  o.pan_deg_per_s = 5;  // 0.5 degrees a frame at 10 fps
  const std::string dir = FreshDir("pan");
  ASSERT_OK(GenerateSequence(o, dir));
  EXPECT_FALSE(fs::exists(dir + "/calib/camera.txt"));
  EXPECT_FALSE(fs::exists(dir + "/calib"));
  EXPECT_TRUE(fs::exists(dir + "/gt/gt.txt"));
  o.people = 4;
  o.false_positives_per_frame = 1;
  o.write_images = false;
  const std::string rows = FreshDir("pan_rows");
  ASSERT_OK(GenerateSequence(o, rows));
  const auto det = ReadCsv(rows + "/det/det.txt");
  ASSERT_FALSE(det.empty());
  for (const auto& row : det) {
    EXPECT_EQ(row[7], -1) << "no world columns a single homography could be fitted to";
    EXPECT_EQ(row[8], -1);
  }
  bool gt_world = false;
  for (const auto& row : ReadCsv(rows + "/gt/gt.txt")) gt_world |= row[7] != -1 || row[8] != -1;
  EXPECT_TRUE(gt_world);
  o.people = 0;
  o.false_positives_per_frame = 0;
  o.write_images = true;
  // At the image centre a yaw about the world vertical moves the image
  // sideways by f tan(dyaw) cos(tilt); panning right moves the scene left.
  const double f = 0.5 * o.width / std::tan(0.5 * o.camera_hfov_deg * kPi / 180);
  const double expected = f * std::tan(0.5 * kPi / 180) * std::cos(o.camera_tilt_deg * kPi / 180);
  const cv::Rect window(200, 260, 240, 160);
  for (const char* next : {"/img1/000002.jpg", "/img1/000003.jpg"}) {
    const cv::Point2d shift = FrameShift(dir + "/img1/000001.jpg", dir + next, window);
    const double frames = next[11] - '1';
    EXPECT_NEAR(shift.x, -expected * frames, 0.2 * expected * frames + 0.5) << next;
    EXPECT_NEAR(shift.y, 0, 1.0) << next;
  }
  // A static camera: the same background every frame.
  o.pan_deg_per_s = 0;
  const std::string still = FreshDir("still");
  ASSERT_OK(GenerateSequence(o, still));
  EXPECT_TRUE(fs::exists(still + "/calib/camera.txt"));
  const cv::Point2d none = FrameShift(still + "/img1/000001.jpg", still + "/img1/000003.jpg", window);
  EXPECT_NEAR(none.x, 0, 0.1);
  EXPECT_NEAR(none.y, 0, 0.1);
}

TEST(SynthTest, PanningCameraGroundTruthFollowsTheCameraAndKeepsWorldPoints) {
  // The camera of frame f is the static one turned by the sweep's yaw; each
  // gt world point seen through it lands on its box's bottom centre.
  ASSERT_OK_AND_ASSIGN(SynthOptions o, SynthPreset("pan"));
  o.frames = 80;
  ASSERT_OK_AND_ASSIGN(SynthSummary s, SimulateSequence(o));
  ASSERT_GT(s.truth.size(), 100u);
  double largest_yaw = 0;
  for (const SynthTruth& t : s.truth) {
    const double time_s = (t.frame - 1) / o.fps;
    const double yaw = o.pan_deg_per_s * time_s +
                       o.pan_sweep_deg * std::sin(2 * kPi * time_s / o.pan_sweep_period_s);
    largest_yaw = std::max(largest_yaw, std::abs(yaw));
    const SynthCamera cam = MakeSynthCamera(o.width, o.height, o.camera_height_m, o.camera_tilt_deg,
                                            o.camera_hfov_deg, yaw);
    const auto foot = cam.Project(Eigen::Vector3d(t.world_x, t.world_y, 0));
    ASSERT_TRUE(foot.has_value());
    EXPECT_NEAR(foot->x(), t.box.center_x(), 1e-6) << "frame " << t.frame;
    EXPECT_NEAR(foot->y(), t.box.bottom(), 1e-6) << "frame " << t.frame;
  }
  EXPECT_GT(largest_yaw, 15);
}

TEST(SynthTest, ShakingCameraChangesTheImageOffsetEveryFrame) {
  SynthOptions o = EmptyScene(8);
  o.fps = 25;
  o.shake_px = 3;
  const std::string dir = FreshDir("shake");
  ASSERT_OK(GenerateSequence(o, dir));
  EXPECT_FALSE(fs::exists(dir + "/calib/camera.txt"));
  const cv::Rect window(200, 260, 240, 160);
  int moved = 0;
  double largest = 0;
  for (int f = 2; f <= 8; ++f) {
    char a[32], b[32];
    std::snprintf(a, sizeof(a), "/img1/%06d.jpg", f - 1);
    std::snprintf(b, sizeof(b), "/img1/%06d.jpg", f);
    const cv::Point2d shift = FrameShift(dir + a, dir + b, window);
    const double norm = std::hypot(shift.x, shift.y);
    moved += norm > 0.5;
    largest = std::max(largest, norm);
  }
  EXPECT_GE(moved, 5);
  EXPECT_LT(largest, 20);
  EXPECT_GT(largest, 1);
}

TEST(SynthTest, FrameRateAndSizePresetsHaveWhatTheirNamesSay) {
  ASSERT_OK_AND_ASSIGN(SynthOptions low, SynthPreset("lowfps"));
  EXPECT_EQ(low.fps, 5);
  ASSERT_OK_AND_ASSIGN(SynthOptions high, SynthPreset("highfps"));
  EXPECT_EQ(high.fps, 30);
  // Median height of the people wholly in the image.
  auto median_height = [](const std::string& preset) {
    auto o = SynthPreset(preset);
    EXPECT_THAT(o, IsOk());
    o->frames = 30;
    auto s = SimulateSequence(*o);
    EXPECT_THAT(s, IsOk());
    std::vector<double> h;
    for (const SynthTruth& t : s->truth) {
      if (t.box.top >= 0 && t.box.left >= 0 && t.box.right() <= o->width && t.box.bottom() <= o->height) {
        h.push_back(t.box.height);
      }
    }
    EXPECT_GT(h.size(), 20u) << preset;
    if (h.empty()) return 0.0;
    std::nth_element(h.begin(), h.begin() + h.size() / 2, h.end());
    return h[h.size() / 2];
  };
  const double small = median_height("small");
  EXPECT_GT(small, 40);
  EXPECT_LT(small, 60);
  EXPECT_GT(median_height("large"), 250);
  for (const char* moving : {"pan", "shake"}) {
    ASSERT_OK_AND_ASSIGN(SynthOptions o, SynthPreset(moving));
    EXPECT_TRUE(o.CameraMoves()) << moving;
  }
}

TEST(SynthTest, ScoreModelAndJitterNamesParse) {
  EXPECT_THAT(ParseScoreModel("probability"), IsOk());
  EXPECT_EQ(*ParseScoreModel("margin"), ScoreModel::kMargin);
  EXPECT_EQ(*ParseScoreModel(ScoreModelName(ScoreModel::kAcf)), ScoreModel::kAcf);
  EXPECT_THAT(ParseScoreModel("svm"), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("margin")));
  EXPECT_EQ(*ParseJitterStyle("grid"), JitterStyle::kGrid);
  EXPECT_THAT(ParseJitterStyle("box"), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("gaussian")));
}

TEST(SynthTest, CommandTakesDetectorAndCameraFlagsAndHelpListsPresets) {
  const std::string dir = FreshDir("command_variants");
  const char* args[] = {dir.c_str(), "--preset", "ci", "--frames", "3", "--score-model", "probability",
                        "--score-floor", "0.6", "--jitter", "grid", "--shake-px", "2", "--quiet"};
  EXPECT_EQ(RunSynthCommand(14, args), 0);
  EXPECT_FALSE(fs::exists(dir + "/calib/camera.txt"));
  for (const auto& row : ReadCsv(dir + "/det/det.txt")) {
    EXPECT_GE(row[6], 0.6);
    EXPECT_LE(row[6], 1.0);
  }
  ::testing::internal::CaptureStdout();
  const char* help[] = {"--help"};
  EXPECT_EQ(RunSynthCommand(1, help), 0);
  const std::string out = ::testing::internal::GetCapturedStdout();
  for (const std::string& name : SynthPresetNames()) EXPECT_THAT(out, HasSubstr(name));
  EXPECT_THAT(out, HasSubstr("--score-model"));
}

}  // namespace
}  // namespace moana::core
