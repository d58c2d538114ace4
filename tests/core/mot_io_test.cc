#include "core/mot/mot_io.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "tests/testing/status_matchers.h"

namespace moana::core {
namespace {

using ::moana::testing::IsOk;
using ::moana::testing::StatusIs;
using ::testing::HasSubstr;

class MotIoTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::path(MOANA_TEST_TMPDIR) /
           ("mot_io_" +
            std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
  }
  std::string Write(const std::string& rel, const std::string& text) {
    const std::filesystem::path p = dir_ / rel;
    std::filesystem::create_directories(p.parent_path());
    std::ofstream(p.string(), std::ios::binary) << text;
    return p.string();
  }
  std::string ReadAll(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), {});
  }
  std::filesystem::path dir_;
};

constexpr char kIni[] =
    "[Sequence]\nname=SEQ\nimDir=img1\nframeRate=7\nseqLength=5\nimWidth=768\nimHeight=576\n"
    "imExt=.jpg\n";

TEST_F(MotIoTest, ReadsSeqInfo) {
  ASSERT_OK_AND_ASSIGN(SeqInfo info, ReadSeqInfo(Write("seqinfo.ini", kIni)));
  EXPECT_EQ(info.name, "SEQ");
  EXPECT_EQ(info.im_dir, "img1");
  EXPECT_DOUBLE_EQ(info.frame_rate, 7);
  EXPECT_EQ(info.seq_length, 5);
  EXPECT_EQ(info.im_width, 768);
  EXPECT_EQ(info.im_height, 576);
  EXPECT_EQ(info.im_ext, ".jpg");
}

TEST_F(MotIoTest, SeqInfoRoundTripsAndAcceptsCrlf) {
  SeqInfo info;
  info.name = "X";
  info.frame_rate = 25;
  info.seq_length = 179;
  info.im_width = 640;
  info.im_height = 480;
  const std::string path = (dir_ / "w.ini").string();
  ASSERT_OK(WriteSeqInfo(path, info));
  ASSERT_OK_AND_ASSIGN(SeqInfo back, ReadSeqInfo(path));
  EXPECT_EQ(back.seq_length, 179);
  EXPECT_DOUBLE_EQ(back.frame_rate, 25);
  std::string crlf;
  for (char c : std::string(kIni)) crlf += c == '\n' ? std::string("\r\n") : std::string(1, c);
  ASSERT_OK_AND_ASSIGN(SeqInfo c, ReadSeqInfo(Write("crlf.ini", crlf)));
  EXPECT_EQ(c.im_ext, ".jpg");
  EXPECT_EQ(c.seq_length, 5);
}

TEST_F(MotIoTest, SeqInfoErrorsNameTheKey) {
  EXPECT_THAT(ReadSeqInfo((dir_ / "none.ini").string()),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("none.ini")));
  EXPECT_THAT(ReadSeqInfo(Write("a.ini", "[Sequence]\nframeRate=7\nimWidth=1\nimHeight=1\n")),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("seqLength is missing")));
  EXPECT_THAT(
      ReadSeqInfo(Write("b.ini", "[Sequence]\nframeRate=7\nseqLength=-3\nimWidth=1\nimHeight=1\n")),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("b.ini:3: key seqLength is '-3'")));
  EXPECT_THAT(
      ReadSeqInfo(Write("c.ini", "[Sequence]\nframeRate=abc\nseqLength=3\nimWidth=1\nimHeight=1\n")),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("frameRate")));
}

TEST_F(MotIoTest, ReadsMot15GroundTruthWithWorldCoordinates) {
  const std::string path = Write("gt.txt",
                                 "1,9,499,158,31.03,75.17,1,-4.1554,-7.3591,0\r\n"
                                 "\r\n"
                                 "1,15,258,219,32.913,88.702,0,-1,-1,-1\r\n"
                                 "2,9,497,158,31.03,75.17,1,-4.17,-7.31,0");
  ASSERT_OK_AND_ASSIGN(std::vector<MotRow> rows, ReadMotFile(path, MotFileKind::kGroundTruth));
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[0].frame, 1);
  EXPECT_EQ(rows[0].id, 9);
  EXPECT_DOUBLE_EQ(rows[0].box.left, 499);
  EXPECT_DOUBLE_EQ(rows[0].box.height, 75.17);
  ASSERT_TRUE(rows[0].world_x.has_value());
  EXPECT_DOUBLE_EQ(*rows[0].world_x, -4.1554);
  EXPECT_DOUBLE_EQ(*rows[0].world_y, -7.3591);
  EXPECT_EQ(rows[0].class_id, -1);
  EXPECT_DOUBLE_EQ(rows[1].conf, 0);
  EXPECT_FALSE(rows[1].world_x.has_value());
  EXPECT_EQ(rows[2].frame, 2);
}

TEST_F(MotIoTest, ReadsMot17GroundTruthClassAndVisibility) {
  const std::string path = Write("gt.txt", "1,1,912,484,97,109,0,7,1\n1,2,1338,418,167,379,1,1,0.25\n");
  ASSERT_OK_AND_ASSIGN(std::vector<MotRow> rows, ReadMotFile(path, MotFileKind::kGroundTruth));
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[0].class_id, 7);
  EXPECT_EQ(rows[1].class_id, 1);
  EXPECT_DOUBLE_EQ(rows[1].visibility, 0.25);
  EXPECT_FALSE(rows[1].world_x.has_value());
}

TEST_F(MotIoTest, ReadsSixColumnAndWhitespaceSeparatedRows) {
  const std::string path = Write("res.txt", "1 3 10 20 30 40\n2, 3, 11, 21, 30, 40, 0.9\n");
  ASSERT_OK_AND_ASSIGN(std::vector<MotRow> rows, ReadMotFile(path, MotFileKind::kResult));
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_DOUBLE_EQ(rows[0].box.top, 20);
  EXPECT_DOUBLE_EQ(rows[0].conf, 1);
  EXPECT_DOUBLE_EQ(rows[1].conf, 0.9);
  EXPECT_FALSE(rows[0].world_x.has_value());
}

TEST_F(MotIoTest, RejectsMalformedRowsNamingFileLineAndField) {
  struct Case {
    const char* text;
    const char* message;
  };
  const Case cases[] = {
      {"1,1,0,0,10,10,1\n1,2,0,0,-3,10,1\n", "bad.txt:2: field 5 (bb_width) is -3: must be > 0"},
      {"1,1,0,0,10,0,1\n", "bad.txt:1: field 6 (bb_height) is 0: must be > 0"},
      {"1,1,0,0,10,10,nan\n", "bad.txt:1: field 7 (conf) is nan: must be finite"},
      {"1,1,inf,0,10,10\n", "field 3 (bb_left) is inf: must be finite"},
      {"1,1,0,abc,10,10\n", "bad.txt:1: field 4 (bb_top) is 'abc': not a number"},
      {"0,1,0,0,10,10\n", "field 1 (frame) is 0: must be >= 1"},
      {"1.5,1,0,0,10,10\n", "field 1 (frame) is 1.5: must be an integer"},
      {"1,0,0,0,10,10\n", "field 2 (id) is 0: result ids must be >= 1"},
      {"1,1,0,0,10\n", "bad.txt:1: has 5 fields"},
      {"1,1,0,0,10,10,1,1,1,1,1\n", "has 11 fields"},
      {"1,1,,0,10,10\n", "field 3 (bb_left) is empty"},
      {"\n\n1,4,0,0,10,10\n1,4,5,5,10,10\n", "bad.txt:4: field 2 (id) is 4: id appears twice in frame 1"},
  };
  for (const Case& c : cases) {
    const std::string path = Write("bad.txt", c.text);
    EXPECT_THAT(ReadMotFile(path, MotFileKind::kResult),
                StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr(c.message)))
        << c.text;
  }
  // Detections may repeat ids (they are all -1).
  EXPECT_THAT(ReadMotFile(Write("det.txt", "1,-1,0,0,10,10,5\n1,-1,5,5,10,10,6\n"),
                          MotFileKind::kDetections),
              IsOk());
}

TEST_F(MotIoTest, MissingFileIsNotFound) {
  EXPECT_THAT(ReadMotFile((dir_ / "nope.txt").string(), MotFileKind::kResult),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("nope.txt")));
}

TEST_F(MotIoTest, MaxFrameRejectsRowsBeyondTheSequence) {
  const std::string path = Write("res.txt", "1,1,0,0,10,10\n6,1,0,0,10,10\n");
  EXPECT_THAT(ReadMotFile(path, MotFileKind::kResult, 5),
              StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("res.txt:2: field 1 (frame) is 6")));
  EXPECT_THAT(ReadMotFile(path, MotFileKind::kResult, 6), IsOk());
}

TEST_F(MotIoTest, WriteIsFixedFormatAndRoundTrips) {
  MotRow a;
  a.frame = 3;
  a.id = 7;
  a.box = Box{1.234, 5.678, 30, 60.005};
  a.conf = 0.5;
  a.world_x = 1.5;
  a.world_y = -2.25;
  a.world_z = 0;
  MotRow b;
  b.frame = 4;
  b.id = 8;
  b.box = Box{10, 20, 30, 40};
  const std::string path = (dir_ / "out.txt").string();
  ASSERT_OK(WriteMotFile(path, {a, b}));
  EXPECT_EQ(ReadAll(path),
            "3,7,1.23,5.68,30.00,60.01,0.5000,1.5000,-2.2500,0.0000\n"
            "4,8,10.00,20.00,30.00,40.00,1.0000,-1.0000,-1.0000,-1.0000\n");
  ASSERT_OK_AND_ASSIGN(std::vector<MotRow> back, ReadMotFile(path, MotFileKind::kResult));
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[0].id, 7);
  EXPECT_DOUBLE_EQ(*back[0].world_y, -2.25);
  EXPECT_FALSE(back[1].world_x.has_value());
  // Same rows, same bytes.
  const std::string again = (dir_ / "again.txt").string();
  ASSERT_OK(WriteMotFile(again, back));
  EXPECT_EQ(ReadAll(again), ReadAll(path));
}

TEST_F(MotIoTest, GroupByFrameFillsEmptyFrames) {
  MotRow r1;
  r1.frame = 1;
  MotRow r3;
  r3.frame = 3;
  const auto groups = GroupByFrame({r3, r1, r3});
  ASSERT_EQ(groups.size(), 3u);
  EXPECT_EQ(groups.at(1).size(), 1u);
  EXPECT_TRUE(groups.at(2).empty());
  EXPECT_EQ(groups.at(3).size(), 2u);
}

TEST_F(MotIoTest, LoadsSequenceFolder) {
  Write("SEQ/seqinfo.ini", kIni);
  Write("SEQ/det/det.txt", "1,-1,0,0,10,10,50,-1,-1,-1\n5,-1,0,0,10,10,60,-1,-1,-1\n");
  Write("SEQ/gt/gt.txt", "1,1,0,0,10,10,1,-1,-1,-1\n");
  std::filesystem::create_directories(dir_ / "SEQ" / "img1");
  ASSERT_OK_AND_ASSIGN(Sequence seq, LoadSequence((dir_ / "SEQ").string()));
  EXPECT_EQ(seq.info.seq_length, 5);
  EXPECT_EQ(seq.detections.size(), 2u);
  EXPECT_TRUE(seq.has_images);
  EXPECT_EQ(seq.ground_truth_path, (dir_ / "SEQ" / "gt" / "gt.txt").string());
  EXPECT_EQ(FramePath(seq, 12), (dir_ / "SEQ" / "img1" / "000012.jpg").string());
}

TEST_F(MotIoTest, LoadSequenceErrors) {
  std::filesystem::create_directories(dir_ / "EMPTY");
  EXPECT_THAT(LoadSequence((dir_ / "EMPTY").string()),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("seqinfo.ini is absent")));
  Write("SEQ/seqinfo.ini", kIni);
  Write("SEQ/det/det.txt", "1,-1,0,0,10,10,50\n6,-1,0,0,10,10,60\n");
  EXPECT_THAT(LoadSequence((dir_ / "SEQ").string()),
              StatusIs(absl::StatusCode::kOutOfRange, HasSubstr("det.txt:2")));
  std::filesystem::remove(dir_ / "SEQ" / "det" / "det.txt");
  ASSERT_OK_AND_ASSIGN(Sequence seq, LoadSequence((dir_ / "SEQ").string()));
  EXPECT_TRUE(seq.detections.empty());
  EXPECT_FALSE(seq.has_images);
  EXPECT_TRUE(seq.ground_truth_path.empty());
}

TEST(MotIoRealDataTest, ReadsPets) {
  const std::string dir = std::string(MOANA_DATA_DIR) + "/PETS09-S2L1";
  if (!std::filesystem::exists(dir + "/seqinfo.ini")) {
    GTEST_SKIP() << "MOTChallenge data not found at " << dir << " (MOANA_DATA_DIR)";
  }
  ASSERT_OK_AND_ASSIGN(Sequence seq, LoadSequence(dir));
  EXPECT_EQ(seq.info.seq_length, 795);
  EXPECT_EQ(seq.detections.size(), 5578u);
  ASSERT_OK_AND_ASSIGN(std::vector<MotRow> gt,
                       ReadMotFile(seq.ground_truth_path, MotFileKind::kGroundTruth));
  EXPECT_EQ(gt.size(), 4650u);
  for (const MotRow& r : gt) ASSERT_TRUE(r.world_x.has_value()) << r.frame << " " << r.id;
}

}  // namespace
}  // namespace moana::core
