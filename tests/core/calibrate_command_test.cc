// `moana calibrate`: the offline self-calibration of a sequence writes a
// camera file that LoadCamera reads, close to the generator's true camera,
// and refuses (exit 1, with the reason) when the data cannot determine one.
#include "core/cli/calibrate_command.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <string>
#include <vector>

#include "core/geometry/camera.h"
#include "core/synth/synth.h"
#include "tests/testing/render_once.h"
#include "tests/testing/status_matchers.h"

namespace moana::cli {
namespace {

using ::moana::testing::IsOk;
using ::moana::testing::StatusIs;
using ::testing::HasSubstr;

std::string Rendered(const std::string& preset) {
  const std::string dir =
      std::string(MOANA_TEST_TMPDIR) + "/calibrate_command/" + preset;
  absl::StatusOr<core::SynthOptions> options = core::SynthPreset(preset);
  EXPECT_THAT(options, IsOk());
  EXPECT_THAT(testing::RenderOnce(*options, dir), IsOk());
  return dir;
}

int Calibrate(std::vector<std::string> args) {
  std::vector<const char*> argv;
  for (const std::string& a : args) argv.push_back(a.c_str());
  return RunCalibrateCommand(static_cast<int>(argv.size()), argv.data());
}

// The true camera's height, from the calib file the generator wrote.
double TrueHeight(const std::string& dir) {
  std::vector<std::string> files;
  for (const auto& e : std::filesystem::directory_iterator(dir + "/calib")) {
    files.push_back(e.path().string());
  }
  EXPECT_EQ(files.size(), 1u);
  absl::StatusOr<std::unique_ptr<core::Camera>> truth = core::LoadCamera(files[0]);
  EXPECT_THAT(truth, IsOk());
  return (*truth)->Center().z();
}

TEST(CalibrateCommandTest, WritesACameraFileThatLoadCameraReads) {
  const std::string dir = Rendered("crossing");
  const std::string out = dir + "-camera.txt";
  std::filesystem::remove(out);
  ASSERT_EQ(Calibrate({dir, "-o", out, "--quiet"}), 0);
  absl::StatusOr<std::unique_ptr<core::Camera>> camera = core::LoadCamera(out);
  ASSERT_THAT(camera, IsOk());
  EXPECT_EQ((*camera)->image_width(), 640);
  EXPECT_NEAR((*camera)->Center().z(), TrueHeight(dir), 0.3 * TrueHeight(dir));
}

TEST(CalibrateCommandTest, BoxesOnlySaysTheFocalLengthCameFromThePrior) {
  const std::string dir = Rendered("crossing");
  absl::StatusOr<core::Sequence> seq = core::LoadSequence(dir);
  ASSERT_THAT(seq, IsOk());
  absl::StatusOr<CalibrateRun> run =
      CalibrateSequence(*seq, /*seconds=*/0, /*use_frames=*/false, 1.7, /*progress=*/false);
  ASSERT_THAT(run, IsOk());
  EXPECT_TRUE(run->result.focal_from_prior);
  EXPECT_EQ(run->result.num_lean_poles, 0);
  EXPECT_EQ(run->frames, seq->info.seq_length);
  EXPECT_GT(run->poles, 100);
}

TEST(CalibrateCommandTest, TooFewPeopleIsRefusedWithTheReason) {
  const std::string dir = Rendered("ci");  // 320x240, 4 small people, 6 s
  absl::StatusOr<core::Sequence> seq = core::LoadSequence(dir);
  ASSERT_THAT(seq, IsOk());
  EXPECT_THAT(CalibrateSequence(*seq, 2.0, false, 1.7, false),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("poles")));
  EXPECT_EQ(Calibrate({dir, "-o", dir + "-none.txt", "--seconds", "2", "--quiet"}), 1);
  EXPECT_FALSE(std::filesystem::exists(dir + "-none.txt"));
}

TEST(CalibrateCommandTest, BadArgumentsExitTwo) {
  const std::string dir = Rendered("ci");
  EXPECT_EQ(Calibrate({dir}), 2);                                          // no -o
  EXPECT_EQ(Calibrate({dir, "-o", "/tmp/x.txt", "--seconds", "-1"}), 2);
  EXPECT_EQ(Calibrate({dir, "-o", "/tmp/x.txt", "--person-height", "17"}), 2);
  EXPECT_EQ(Calibrate({dir + "/missing", "-o", "/tmp/x.txt"}), 2);
  EXPECT_EQ(Calibrate({dir, "-o", "/tmp/x.txt", "--frobnicate", "1"}), 2);
}

}  // namespace
}  // namespace moana::cli
