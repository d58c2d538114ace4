// Online self-calibration in the service (issue 10): a stream opened without
// a calibration and with options.self_calibrate tracks in 2D, calibrates
// after its warm-up, reports the calibration in DescribeStream, stores it
// with the stream in SQLite, and keeps it across a server restart (the
// resumed stream goes on with the same camera).
#include <filesystem>
#include <memory>
#include <string>

#include "core/tracker/online_calibration.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "storage/sqlite_track_store.h"
#include "tests/server/server_process.h"
#include "tests/server/server_test_util.h"
#include "tests/testing/status_matchers.h"

namespace moana::testing {
namespace {

using ::testing::HasSubstr;

constexpr double kWarmupS = 8;  // the crossing preset runs at 10 fps: frame 81
constexpr int kSnapshotEvery = 10;

class SelfCalibrationServiceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const std::string dir = TestDir("SYNTH-CROSSING");
    absl::StatusOr<core::SynthOptions> options = core::SynthPreset("crossing");
    ASSERT_OK(options.status());
    ASSERT_OK(RenderOnce(*options, dir));
    ASSERT_OK_AND_ASSIGN(seq_, core::LoadSequence(dir));
    db_path_ = FreshDbPath("self_calibration_service");
  }

  absl::StatusOr<std::unique_ptr<server::MoanaServer>> Start() {
    server::ServerOptions options = TestOptions();
    options.db_path = db_path_;
    options.snapshot_interval_frames = kSnapshotEvery;
    return server::MoanaServer::Start(options);
  }

  // The sequence's open without its calibration, self-calibrating.
  v1::OpenStream Open() const {
    v1::OpenStream open = SequenceOpen(seq_, "selfcal");
    open.clear_calibration();
    open.mutable_options()->set_self_calibrate(true);
    open.mutable_options()->set_self_calibration_s(kWarmupS);
    return open;
  }

  // Sends frames [from, to] (boxes only: the image size comes from the open).
  void SendFrames(client::TrackStream& stream, int from, int to) {
    for (int f = from; f <= to; ++f) {
      ASSERT_OK_AND_ASSIGN(v1::FrameResult r, stream.Send(SequenceFrame(seq_, f, false)));
      ASSERT_FALSE(r.has_error()) << "frame " << f << ": " << r.error().message();
    }
  }

  core::Sequence seq_;
  std::string db_path_;
};

TEST_F(SelfCalibrationServiceTest, CalibrationAppearsAfterTheWarmUpAndSurvivesARestart) {
  std::string camera;
  {
    ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s, Start());
    ASSERT_OK_AND_ASSIGN(auto c, ConnectLocal(s->port()));
    ASSERT_OK_AND_ASSIGN(auto stream, c->OpenStream(Open()));
    SendFrames(*stream, 1, 40);
    ASSERT_OK_AND_ASSIGN(v1::StreamInfo warming, c->DescribeStream("selfcal"));
    EXPECT_EQ(warming.camera_state(), "none");
    ASSERT_TRUE(warming.has_self_calibration());
    EXPECT_EQ(warming.self_calibration().state(), "collecting");
    SendFrames(*stream, 41, 120);
    ASSERT_OK_AND_ASSIGN(v1::StreamInfo info, c->DescribeStream("selfcal"));
    const v1::SelfCalibration& cal = info.self_calibration();
    ASSERT_EQ(cal.state(), "adopted") << cal.reason();
    EXPECT_EQ(cal.frame_index(), 81);
    EXPECT_EQ(info.camera_state(), "in use") << info.camera_note();
    EXPECT_GT(cal.camera_height_m(), 1.0);
    EXPECT_THAT(core::ParseCamera(cal.camera(), "DescribeStream"), IsOk());
    camera = cal.camera();
    s->Shutdown();  // graceful: the stream is kept for a resume
  }
  {
    // Stored with the stream.
    storage::SqliteTrackStoreOptions so;
    so.path = db_path_;
    ASSERT_OK_AND_ASSIGN(std::unique_ptr<storage::SqliteTrackStore> db,
                         storage::SqliteTrackStore::Open(so));
    ASSERT_OK_AND_ASSIGN(storage::StreamInfo stored, db->GetStream("selfcal"));
    EXPECT_TRUE(stored.calibration.empty());
    ASSERT_OK_AND_ASSIGN(core::SelfCalibrationStatus status,
                         core::ParseSelfCalibrationText(stored.self_calibration));
    EXPECT_EQ(status.state, core::SelfCalibrationState::kAdopted);
    EXPECT_EQ(status.frame_index, 81);
    EXPECT_EQ(status.camera, camera);
    ASSERT_OK(db->Close(absl::Now() + absl::Seconds(10)));
  }
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s, Start());
  ASSERT_OK_AND_ASSIGN(auto c, ConnectLocal(s->port()));
  ASSERT_OK_AND_ASSIGN(auto stream, c->OpenStream(Open()));
  EXPECT_TRUE(stream->opened().resumed());
  EXPECT_EQ(stream->opened().last_frame_index(), 120);
  ASSERT_OK_AND_ASSIGN(v1::StreamInfo resumed, c->DescribeStream("selfcal"));
  EXPECT_EQ(resumed.self_calibration().state(), "adopted");
  EXPECT_EQ(resumed.self_calibration().camera(), camera);
  EXPECT_EQ(resumed.camera_state(), "in use");
  SendFrames(*stream, 121, 130);
  ASSERT_OK_AND_ASSIGN(v1::StreamInfo later, c->DescribeStream("selfcal"));
  EXPECT_EQ(later.self_calibration().camera(), camera);  // frozen by default
  EXPECT_EQ(later.last_frame_index(), 130);
}

TEST_F(SelfCalibrationServiceTest, BadSelfCalibrationOptionsAreRefusedNamingTheField) {
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s, Start());
  ASSERT_OK_AND_ASSIGN(auto c, ConnectLocal(s->port()));
  v1::OpenStream open = Open();
  open.mutable_options()->set_self_calibration_s(-1);
  absl::StatusOr<std::unique_ptr<client::TrackStream>> stream = c->OpenStream(open);
  EXPECT_THAT(stream, StatusIs(absl::StatusCode::kInvalidArgument,
                               HasSubstr("self_calibration_s")));
}

}  // namespace
}  // namespace moana::testing
