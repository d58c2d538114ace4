// The queries of a self-calibrated stream (issue 10, "in the service"; issue
// 11): a stream opened without a camera, with options.self_calibrate, tracks
// in 2D, adopts its self-calibrated camera at frame 81 of the crossing preset
// and goes on in metres. The web API and the gRPC queries must then say, per
// point, which points are ground metres (those the tracker made with the
// camera: its live replies' has_ground) and which are image pixels, with the
// tracker's own numbers for the ground points.
#include <filesystem>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <thread>
#include <utility>

#include "absl/strings/str_format.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"
#include "tests/server/server_test_util.h"
#include "tests/testing/status_matchers.h"

// Last: glibc's <resolv.h>, which httplib.h includes, defines _res, a
// parameter name in Eigen's headers.
#include <httplib.h>

namespace moana::testing {
namespace {

using json = nlohmann::json;

constexpr char kStream[] = "selfcal-web";
constexpr double kWarmupS = 8;       // the crossing preset runs at 10 fps: adopted at frame 81
constexpr int64_t kAdoptionFrame = 81;
constexpr int kLastFrame = 140;

// What the tracker replied for one point.
struct Replied {
  bool ground = false;
  double x = 0, y = 0;          // ground_x_m / ground_y_m
  double foot_x = 0, foot_y = 0;  // the box's foot point, pixels
};

class HttpSelfCalibrationTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const std::string dir = TestDir("SYNTH-CROSSING");
    absl::StatusOr<core::SynthOptions> synth = core::SynthPreset("crossing");
    ASSERT_TRUE(synth.ok()) << synth.status();
    ASSERT_TRUE(RenderOnce(*synth, dir).ok());
    absl::StatusOr<core::Sequence> seq = core::LoadSequence(dir);
    ASSERT_TRUE(seq.ok()) << seq.status();
    server::ServerOptions options = TestOptions();
    options.db_path = absl::StrCat(TestDir("http_self_calibration"), "/api.db");
    for (const char* suffix : {"", "-wal", "-shm"}) {
      std::filesystem::remove(options.db_path + suffix);
    }
    options.http_listen_address = "127.0.0.1:0";
    absl::StatusOr<std::unique_ptr<server::MoanaServer>> s = server::MoanaServer::Start(options);
    ASSERT_TRUE(s.ok()) << s.status();
    server_ = s->release();
    replied_ = new std::map<std::pair<int64_t, int64_t>, Replied>();

    client::ClientOptions co;
    co.address = absl::StrCat("127.0.0.1:", server_->port());
    absl::StatusOr<std::unique_ptr<client::TrackerClient>> c = client::TrackerClient::Connect(co);
    ASSERT_TRUE(c.ok()) << c.status();
    v1::OpenStream open = SequenceOpen(*seq, kStream);
    open.clear_calibration();
    open.mutable_options()->set_self_calibrate(true);
    open.mutable_options()->set_self_calibration_s(kWarmupS);
    absl::StatusOr<std::unique_ptr<client::TrackStream>> stream = (*c)->OpenStream(open);
    ASSERT_TRUE(stream.ok()) << stream.status();
    for (int f = 1; f <= kLastFrame; ++f) {
      absl::StatusOr<v1::FrameResult> r = (*stream)->Send(SequenceFrame(*seq, f, false));
      ASSERT_TRUE(r.ok()) << r.status();
      ASSERT_FALSE(r->has_error()) << "frame " << f << ": " << r->error().message();
      for (const v1::TrackPoint& p : r->points()) {
        Replied& out = (*replied_)[{p.track_id(), p.timestamp_us()}];
        out.ground = p.has_ground();
        out.x = p.ground_x_m();
        out.y = p.ground_y_m();
        out.foot_x = p.box().left() + p.box().width() / 2;
        out.foot_y = p.box().top() + p.box().height();
      }
    }
    ASSERT_TRUE((*stream)->Finish().ok());
    ASSERT_TRUE((*c)->CloseStream(kStream).ok());
    const absl::Status closed = WaitClosedInStore(*server_, kStream);
    ASSERT_TRUE(closed.ok()) << closed;
  }

  static void TearDownTestSuite() {
    delete server_;
    server_ = nullptr;
    delete replied_;
    replied_ = nullptr;
  }

  void SetUp() override {
    ASSERT_NE(server_, nullptr);
    ASSERT_FALSE(replied_->empty());
  }

  static json GetJson(const std::string& path, int expected_status = 200) {
    httplib::Client c("127.0.0.1", server_->http_port());
    c.set_read_timeout(20, 0);
    httplib::Result res = c.Get(path.c_str());
    EXPECT_TRUE(res) << path << ": " << httplib::to_string(res.error());
    if (!res) return nullptr;
    EXPECT_EQ(res->status, expected_status) << path << ": " << res->body;
    json j = json::parse(res->body, nullptr, /*allow_exceptions=*/false);
    EXPECT_FALSE(j.is_discarded()) << path << ": not JSON: " << res->body;
    return j;
  }

  static std::set<int64_t> TrackIds() {
    std::set<int64_t> ids;
    for (const auto& [key, r] : *replied_) ids.insert(key.first);
    return ids;
  }

  static const Replied* Find(int64_t track_id, int64_t t_ms) {
    // The API's times are milliseconds (floored); the crossing preset's
    // frames are 100 ms apart, so a millisecond names one reply.
    for (auto it = replied_->lower_bound({track_id, t_ms * 1000});
         it != replied_->end() && it->first.first == track_id && it->first.second < (t_ms + 1) * 1000;
         ++it) {
      return &it->second;
    }
    return nullptr;
  }

  static server::MoanaServer* server_;
  static std::map<std::pair<int64_t, int64_t>, Replied>* replied_;  // (track, t_us)
};

server::MoanaServer* HttpSelfCalibrationTest::server_ = nullptr;
std::map<std::pair<int64_t, int64_t>, Replied>* HttpSelfCalibrationTest::replied_ = nullptr;

TEST_F(HttpSelfCalibrationTest, TheStreamSaysItsPointsAreMixedAndFromWhichFrameOnTheyAreGround) {
  const json s = GetJson(absl::StrCat("/api/v1/streams/", kStream));
  EXPECT_EQ(s["space"], "mixed");
  EXPECT_EQ(s["ground_from_frame"], kAdoptionFrame);
  EXPECT_EQ(s["self_calibration"]["state"], "adopted");
  EXPECT_EQ(s["self_calibration"]["frame_index"], kAdoptionFrame);
}

TEST_F(HttpSelfCalibrationTest, EachPointSaysItsSpaceAndGroundPointsAreTheTrackersMetres) {
  int ground = 0, image = 0, image_after = 0;
  for (int64_t id : TrackIds()) {
    const json j = GetJson(absl::StrCat("/api/v1/tracks/", kStream, ":", id, "/points?_size=1000"));
    ASSERT_TRUE(j["next"].is_null()) << "one page per track";
    for (const json& p : j["rows"]) {
      const Replied* r = Find(id, p["t"].get<int64_t>());
      ASSERT_NE(r, nullptr) << "track " << id << " t " << p["t"];
      const int64_t frame = p["frame"].get<int64_t>();
      if (r->ground) {
        ++ground;
        EXPECT_EQ(p["space"], "ground_m") << "track " << id << " frame " << frame;
        EXPECT_DOUBLE_EQ(p["x"].get<double>(), r->x);
        EXPECT_DOUBLE_EQ(p["y"].get<double>(), r->y);
      } else {
        ++image;
        if (frame >= kAdoptionFrame) ++image_after;
        EXPECT_EQ(p["space"], "image_px") << "track " << id << " frame " << frame;
        EXPECT_DOUBLE_EQ(p["x"].get<double>(), r->foot_x);
        EXPECT_DOUBLE_EQ(p["y"].get<double>(), r->foot_y);
      }
      if (frame >= kAdoptionFrame) {
        EXPECT_EQ(p["space"], "ground_m") << "after the adoption: track " << id << " frame " << frame;
      }
    }
  }
  EXPECT_GT(ground, 50);
  EXPECT_GT(image, 50);
  EXPECT_EQ(image_after, 0);
}

TEST_F(HttpSelfCalibrationTest, TrajectoriesSplitIntoSegmentsOfOneSpace) {
  const json j = GetJson(absl::StrCat("/api/v1/trajectories?stream=", kStream,
                                      "&max_points=10000&_size=1000"));
  ASSERT_FALSE(j["rows"].empty());
  int crossing = 0;
  for (const json& row : j["rows"]) {
    const json& seg = row["segments"];
    ASSERT_FALSE(seg.empty()) << row["id"];
    EXPECT_EQ(seg.front()["from"], 0);
    EXPECT_EQ(seg.back()["to"], row["t"].size());
    for (size_t k = 0; k < seg.size(); ++k) {
      if (k > 0) {
        EXPECT_EQ(seg[k]["from"], seg[k - 1]["to"]);
        EXPECT_NE(seg[k]["space"], seg[k - 1]["space"]);
      }
      const int64_t track = row["track_id"];
      for (size_t i = seg[k]["from"].get<size_t>(); i < seg[k]["to"].get<size_t>(); ++i) {
        const Replied* r = Find(track, row["t"][i].get<int64_t>());
        ASSERT_NE(r, nullptr);
        EXPECT_EQ(seg[k]["space"], r->ground ? "ground_m" : "image_px") << row["id"] << " #" << i;
        EXPECT_DOUBLE_EQ(row["x"][i].get<double>(), r->ground ? r->x : r->foot_x);
      }
    }
    if (seg.size() == 2 && seg[0]["space"] == "image_px") {
      ++crossing;
      EXPECT_EQ(row["space"], "mixed");
    }
  }
  EXPECT_GT(crossing, 0) << "some track lives through the switch";
}

TEST_F(HttpSelfCalibrationTest, TheSpaceParameterKeepsOnePart) {
  int ground = 0;
  for (const auto& [key, r] : *replied_) ground += r.ground ? 1 : 0;
  const json g = GetJson(absl::StrCat("/api/v1/trajectories?stream=", kStream,
                                      "&space=ground_m&max_points=10000&_size=1000"));
  int got = 0;
  for (const json& row : g["rows"]) {
    got += static_cast<int>(row["t"].size());
    for (const json& seg : row["segments"]) EXPECT_EQ(seg["space"], "ground_m");
  }
  EXPECT_EQ(got, ground);
  const json bad = GetJson(absl::StrCat("/api/v1/trajectories?space=metres"), 400);
  EXPECT_THAT(bad["error"].get<std::string>(), ::testing::HasSubstr("space="));
}

TEST_F(HttpSelfCalibrationTest, SnapshotAfterTheSwitchIsOnTheGround) {
  // The middle ground point of a track, and the snapshot at its time.
  const json traj = GetJson(absl::StrCat("/api/v1/trajectories?stream=", kStream,
                                         "&space=ground_m&max_points=10000&_size=1000"));
  ASSERT_FALSE(traj["rows"].empty());
  const json& row = traj["rows"][0];
  const int64_t t_ms = row["t"][row["t"].size() / 2];
  const json snap = GetJson(absl::StrCat("/api/v1/snapshot?stream=", kStream, "&t=", t_ms / 1000,
                                         ".", absl::StrFormat("%03d", t_ms % 1000)));
  bool found = false;
  for (const json& p : snap["rows"]) {
    if (p["id"] != row["id"]) continue;
    found = true;
    EXPECT_EQ(p["space"], "ground_m");
    const Replied* r = Find(row["track_id"], t_ms);
    ASSERT_NE(r, nullptr);
    EXPECT_NEAR(p["x"].get<double>(), r->x, 1e-6);
    EXPECT_NEAR(p["y"].get<double>(), r->y, 1e-6);
  }
  EXPECT_TRUE(found) << row["id"] << " at " << t_ms;
}

TEST_F(HttpSelfCalibrationTest, GrpcQueriesSayHasGroundPerPoint) {
  client::ClientOptions co;
  co.address = absl::StrCat("127.0.0.1:", server_->port());
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<client::TrackerClient> c, client::TrackerClient::Connect(co));
  v1::QueryTrajectoriesRequest q;
  q.set_stream_id(kStream);
  ASSERT_OK_AND_ASSIGN(std::vector<v1::TrackPoint> points, c->QueryAllPoints(q));
  ASSERT_EQ(points.size(), replied_->size());
  for (const v1::TrackPoint& p : points) {
    auto it = replied_->find({p.track_id(), p.timestamp_us()});
    ASSERT_NE(it, replied_->end());
    EXPECT_EQ(p.has_ground(), it->second.ground) << p.track_id() << " frame " << p.frame_index();
    if (p.has_ground()) {
      EXPECT_DOUBLE_EQ(p.ground_x_m(), it->second.x);
    }
  }
}

}  // namespace
}  // namespace moana::testing
