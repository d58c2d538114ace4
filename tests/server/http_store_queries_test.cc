// The web API's store-side work (issue 11): `tracks` answered from the
// store's per-track summaries gives byte for byte what reading every point
// gives (ground, image and self-calibrating streams; windows, boxes, space
// filters, paging); a query over the store's per-query time limit is
// answered 504 in the one error shape, naming the limit, and the next one
// is answered. The API is called in process (Api::Handle) on a generated
// SQLite store.
#include <atomic>
#include <cmath>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"
#include "server/http/api.h"
#include "storage/sqlite_track_store.h"
#include "tests/server/server_test_util.h"
#include "tests/testing/status_matchers.h"

namespace moana::testing {
namespace {

using ::testing::HasSubstr;
using json = nlohmann::json;

constexpr int64_t kT0 = 1'700'000'000'000'000;

// Every call to the wrapped store but TrackSummaries, which it does not
// have (the interface's default): the API then reads the points.
class PointsOnlyStore : public storage::TrackStore {
 public:
  explicit PointsOnlyStore(storage::TrackStore* s) : s_(s) {}
  absl::StatusOr<storage::Ticket> OpenStream(const storage::StreamInfo& i) override {
    return s_->OpenStream(i);
  }
  absl::StatusOr<storage::Ticket> CloseStream(absl::string_view id, int64_t t) override {
    return s_->CloseStream(id, t);
  }
  absl::StatusOr<storage::Ticket> AppendPoints(absl::string_view id,
                                               absl::Span<const storage::PointRecord> p) override {
    return s_->AppendPoints(id, p);
  }
  absl::StatusOr<storage::Ticket> UpdateTrackState(absl::string_view id, int64_t track,
                                                   storage::TrackState st, int64_t t) override {
    return s_->UpdateTrackState(id, track, st, t);
  }
  absl::StatusOr<storage::Ticket> PutGallery(absl::string_view id,
                                             const storage::GalleryEntry& e) override {
    return s_->PutGallery(id, e);
  }
  absl::StatusOr<storage::Ticket> PutSelfCalibration(absl::string_view id,
                                                     absl::string_view text) override {
    return s_->PutSelfCalibration(id, text);
  }
  absl::StatusOr<storage::Ticket> PutSnapshot(absl::string_view id,
                                              const storage::SnapshotRecord& r) override {
    return s_->PutSnapshot(id, r);
  }
  absl::Status WaitDurable(storage::Ticket t, absl::Time d) override { return s_->WaitDurable(t, d); }
  absl::Status Flush(absl::Time d) override { return s_->Flush(d); }
  storage::Ticket durable_through() const override { return s_->durable_through(); }
  absl::StatusOr<int64_t> DurableFrameIndex(absl::string_view id) const override {
    return s_->DurableFrameIndex(id);
  }
  storage::StoreHealth health() const override { return s_->health(); }
  absl::StatusOr<storage::PointPage> QueryPoints(const storage::PointQuery& q) override {
    return s_->QueryPoints(q);
  }
  absl::StatusOr<std::vector<storage::PointRecord>> GetTrackPoints(absl::string_view id,
                                                                   int64_t track) override {
    return s_->GetTrackPoints(id, track);
  }
  absl::StatusOr<storage::TrackInfo> GetTrack(absl::string_view id, int64_t track) override {
    return s_->GetTrack(id, track);
  }
  absl::StatusOr<std::vector<storage::TrackInfo>> TracksActiveAt(absl::string_view id,
                                                                 int64_t t) override {
    return s_->TracksActiveAt(id, t);
  }
  absl::StatusOr<std::vector<storage::GalleryEntry>> GetGallery(absl::string_view id,
                                                                int64_t track) override {
    return s_->GetGallery(id, track);
  }
  absl::StatusOr<std::vector<storage::StreamInfo>> ListStreams(absl::string_view site) override {
    return s_->ListStreams(site);
  }
  absl::StatusOr<storage::StreamInfo> GetStream(absl::string_view id) override {
    return s_->GetStream(id);
  }
  absl::StatusOr<storage::SnapshotRecord> LatestSnapshot(absl::string_view id) override {
    return s_->LatestSnapshot(id);
  }
  absl::Status Close(absl::Time d) override { return s_->Close(d); }

 private:
  storage::TrackStore* s_;
};

http::ApiResponse Get(const http::Api& api, const std::string& path_and_query) {
  http::ApiRequest r;
  const size_t q = path_and_query.find('?');
  r.path = path_and_query.substr(0, q);
  if (q != std::string::npos) {
    for (absl::string_view kv : absl::StrSplit(path_and_query.substr(q + 1), '&')) {
      const size_t eq = kv.find('=');
      r.params.emplace(std::string(kv.substr(0, eq)),
                       eq == absl::string_view::npos ? "" : std::string(kv.substr(eq + 1)));
    }
  }
  return api.Handle(r);
}

storage::PointRecord P(int64_t track, int64_t t_us, double x, double y, double foot_x,
                       double foot_y, bool metric) {
  storage::PointRecord p;
  p.track_id = track;
  p.timestamp_us = t_us;
  p.frame_index = (t_us - kT0) / 100'000;
  p.box = {foot_x - 10, foot_y - 40, 20, 40};
  p.ground_x_m = x;
  p.ground_y_m = y;
  p.confidence = 0.9;
  p.metric = metric;
  return p;
}

// Three streams, one of each space: "g" (a camera: ground metres), "i" (no
// camera: image pixels) and "m" (self-calibrating: metric from frame 30
// on). Ten tracks each, of various lengths, some written again.
void WriteStreams(storage::TrackStore& store) {
  for (const char* id : {"g", "i", "m"}) {
    storage::StreamInfo s;
    s.stream_id = id;
    s.site = "site";
    s.opened_at_us = kT0;
    if (std::string(id) == "g") s.calibration = "a camera";
    if (std::string(id) == "m") s.self_calibration = "moana-self-calibration v1\nstate adopted\n";
    ASSERT_OK(store.OpenStream(s).status());
    for (int frame = 0; frame < 60; ++frame) {
      std::vector<storage::PointRecord> pts;
      for (int64_t track = 1; track <= 10; ++track) {
        const int begin = static_cast<int>(track * 5 - 5);
        const int end = begin + 3 + static_cast<int>(track * 7 % 30);
        if (frame < begin || frame > end) continue;
        const double a = 0.1 * frame + track;
        pts.push_back(P(track, kT0 + frame * 100'000, 3 * std::cos(a) + track, 2 * std::sin(a),
                        300 + 40 * std::cos(a) + 10 * track, 200 + 30 * std::sin(a),
                        std::string(id) == "m" && frame >= 30 && track != 7));
      }
      ASSERT_OK(store.AppendPoints(id, pts).status());
    }
    // Frames 20..24 of track 5 written again, moved.
    for (int frame = 20; frame < 25; ++frame) {
      ASSERT_OK(store.AppendPoints(id, {P(5, kT0 + frame * 100'000, frame, 1, 310 + frame, 250,
                                          false)})
                    .status());
    }
  }
  ASSERT_OK(store.Flush(absl::Now() + absl::Seconds(30)));
}

TEST(HttpStoreQueriesTest, TracksFromTheSummariesEqualTracksFromThePoints) {
  storage::SqliteTrackStoreOptions o;
  o.path = FreshDbPath("http_store_queries");
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<storage::SqliteTrackStore> store,
                       storage::SqliteTrackStore::Open(o));
  WriteStreams(*store);
  PointsOnlyStore points_only(store.get());
  const http::Api summaries(http::ApiOptions{}, store.get(), nullptr, nullptr);
  const http::Api scan(http::ApiOptions{}, &points_only, nullptr, nullptr);

  const json all = json::parse(Get(summaries, "/api/v1/tracks?_size=1000").body);
  ASSERT_EQ(all["total"], 30) << all.dump();
  // Each kind of summary is there: ground, image, and a mixed stream's
  // ground-only, image-only and mixed tracks.
  std::set<std::string> spaces;
  for (const json& t : all["rows"]) {
    if (t.contains("space")) spaces.insert(t["space"].get<std::string>());
  }
  EXPECT_EQ(spaces, (std::set<std::string>{"ground_m", "image_px", "mixed"}));

  for (const std::string query : {
           "_size=1000", "_size=4", "stream=g", "stream=i", "stream=m&_size=1000",
           "start=1700000002&end=1700000003", "min_duration_s=2.5&_size=1000",
           "space=ground_m&_size=1000", "space=image_px&_size=1000",
           "bbox=2,-1,6,1&_size=1000", "bbox=300,150,350,210&_size=1000",
           "bbox=-100,-100,100,100&stream=g", "bbox=50,50,60,60", "_shape=columns&_size=1000"}) {
    const http::ApiResponse a = Get(summaries, "/api/v1/tracks?" + query);
    const http::ApiResponse b = Get(scan, "/api/v1/tracks?" + query);
    EXPECT_EQ(a.status, 200) << query << ": " << a.body;
    EXPECT_EQ(a.status, b.status) << query;
    EXPECT_EQ(a.body, b.body) << query;
  }
  // The same pages.
  const json first = json::parse(Get(summaries, "/api/v1/tracks?_size=4").body);
  const std::string next = first["next"];
  EXPECT_EQ(Get(summaries, "/api/v1/tracks?_size=4&_next=" + next).body,
            Get(scan, "/api/v1/tracks?_size=4&_next=" + next).body);
}

// The store's time limit, with a clock that advances 10 s at each look
// while `step_us` says so: the first progress check after the limit stops
// the query, however fast the machine.
TEST(HttpStoreQueriesTest, AQueryOverTheTimeLimitIs504AndTheNextOneIsAnswered) {
  auto now_us = std::make_shared<std::atomic<int64_t>>(0);
  auto step_us = std::make_shared<std::atomic<int64_t>>(0);
  storage::SqliteTrackStoreOptions o;
  o.path = FreshDbPath("http_store_queries");
  o.query_time_limit = absl::Seconds(2);
  o.query_time_limit_name = "--db-query-time-limit";
  o.query_clock = [now_us, step_us] {
    return absl::FromUnixMicros(now_us->fetch_add(step_us->load()));
  };
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<storage::SqliteTrackStore> store,
                       storage::SqliteTrackStore::Open(o));
  WriteStreams(*store);
  // Enough points that reading them takes many progress checks.
  std::vector<storage::PointRecord> many;
  for (int i = 0; i < 5000; ++i) {
    many.push_back(P(1 + i % 4, kT0 + i * 1000, i * 0.01, 0, 300, 200, false));
  }
  ASSERT_OK(store->AppendPoints("g", many).status());
  ASSERT_OK(store->Flush(absl::Now() + absl::Seconds(30)));
  const http::Api api(http::ApiOptions{}, store.get(), nullptr, nullptr);
  const std::string path = "/api/v1/trajectories?stream=g&_size=1000";
  EXPECT_EQ(Get(api, path).status, 200);

  step_us->store(10'000'000);
  const http::ApiResponse slow = Get(api, path);
  EXPECT_EQ(slow.status, 504) << slow.body;
  const json error = json::parse(slow.body);
  EXPECT_EQ(error["ok"], false);
  EXPECT_EQ(error["status"], 504);
  EXPECT_THAT(error["error"].get<std::string>(), HasSubstr("time limit of 2s"));
  EXPECT_THAT(error["error"].get<std::string>(), HasSubstr("--db-query-time-limit"));

  step_us->store(0);
  const http::ApiResponse again = Get(api, path);
  EXPECT_EQ(again.status, 200) << again.body;
  EXPECT_EQ(json::parse(again.body)["total"], 10);
}


// moana-server gives its store the limit of --db-query-time-limit, and
// names the flag in the error.
TEST(HttpStoreQueriesTest, TheServerSetsTheStoresQueryTimeLimit) {
  server::ServerOptions options = TestOptions();
  options.db_path = FreshDbPath("http_store_queries");
  options.db_query_time_limit_s = 0.5;
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s, server::MoanaServer::Start(options));
  auto* store = dynamic_cast<storage::SqliteTrackStore*>(s->store());
  ASSERT_NE(store, nullptr);
  EXPECT_EQ(store->options().query_time_limit, absl::Milliseconds(500));
  EXPECT_THAT(store->options().query_time_limit_name, HasSubstr("--db-query-time-limit"));
}

// stats/quality on a store whose findings are known by construction. Ground
// stream "q" (10 Hz, people walking 1 m/s): q:2 has 5 points (short); q:3
// has a 2.1 s gap, then a 5 m teleport in 0.1 s (a jump); q:4 ends and q:5
// starts 1 s later 0.5 m away (a switch), q:6 starts then too but 98 m
// away; q:7 has a run of interpolated points (bridged). Image stream "qi"
// (boxes 100 px high, 1 height/s): qi:1 jumps 6 heights in 0.1 s; qi:2
// starts 0.5 s after qi:1 ended, 0.5 heights away (a switch).
TEST(HttpStoreQueriesTest, QualityFindsWhatTheStoreWasBuiltWith) {
  storage::SqliteTrackStoreOptions o;
  o.path = FreshDbPath("http_store_queries");
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<storage::SqliteTrackStore> store,
                       storage::SqliteTrackStore::Open(o));
  storage::StreamInfo q;
  q.stream_id = "q";
  q.calibration = "a camera";
  q.opened_at_us = kT0;
  storage::StreamInfo qi;
  qi.stream_id = "qi";
  qi.opened_at_us = kT0;
  ASSERT_OK(store->OpenStream(q).status());
  ASSERT_OK(store->OpenStream(qi).status());
  const auto at = [](double s) { return kT0 + static_cast<int64_t>(std::llround(s * 1e6)); };
  std::vector<storage::PointRecord> g;
  const auto walk = [&](int64_t track, double t0, double x0, double y, int n) {
    for (int i = 0; i < n; ++i) g.push_back(P(track, at(t0 + 0.1 * i), x0 + 0.1 * i, y, 0, 0, true));
  };
  walk(1, 0, 0, 0, 50);
  walk(2, 0, 50, 50, 5);
  for (int i = 0; i < 40; ++i) {
    if (i >= 10 && i < 30) continue;
    g.push_back(P(3, at(0.1 * i), 100 + 0.1 * i + (i >= 35 ? 5 : 0), 0, 0, 0, true));
  }
  walk(4, 0, 200, 0, 20);
  walk(5, 2.9, 202.4, 0, 20);
  walk(6, 2.9, 300, 0, 20);
  walk(7, 0, 400, 0, 20);
  for (storage::PointRecord& p : g) p.interpolated = p.track_id == 7 && p.frame_index >= 5 && p.frame_index < 10;
  ASSERT_OK(store->AppendPoints("q", g).status());
  std::vector<storage::PointRecord> im;
  for (int i = 0; i < 30; ++i) {
    im.push_back(P(1, at(0.1 * i), 0, 0, 100 + 10 * i + (i >= 15 ? 600 : 0), 300, false));
    im.push_back(P(2, at(3.4 + 0.1 * i), 0, 0, 990 + 50 + 10 * i, 300, false));
  }
  for (storage::PointRecord& p : im) p.box = {p.box.foot_x() - 20, p.box.foot_y() - 100, 40, 100};
  ASSERT_OK(store->AppendPoints("qi", im).status());
  ASSERT_OK(store->Flush(absl::Now() + absl::Seconds(30)));
  const http::Api api(http::ApiOptions{}, store.get(), nullptr, nullptr);

  const http::ApiResponse resp = Get(api, "/api/v1/stats/quality");
  ASSERT_EQ(resp.status, 200) << resp.body;
  const json j = json::parse(resp.body);
  EXPECT_EQ(j["tracks"], 9);
  EXPECT_EQ(j["thresholds"]["max_speed_mps"], 7.0);
  ASSERT_EQ(j["short_tracks"]["count"], 1) << j.dump(1);
  EXPECT_EQ(j["short_tracks"]["rows"][0]["id"], "q:2");
  EXPECT_EQ(j["short_tracks"]["rows"][0]["point_count"], 5);

  ASSERT_EQ(j["fragments"]["count"], 2) << j.dump(1);
  EXPECT_EQ(j["fragments"]["tracks"], 2);
  const json& gap = j["fragments"]["rows"][0];
  EXPECT_EQ(gap["id"], "q:3");
  EXPECT_EQ(gap["kind"], "gap");
  EXPECT_NEAR(gap["gap_s"].get<double>(), 2.1, 1e-9);
  const json& bridged = j["fragments"]["rows"][1];
  EXPECT_EQ(bridged["id"], "q:7");
  EXPECT_EQ(bridged["kind"], "bridged");
  EXPECT_EQ(bridged["from_ms"], kT0 / 1000 + 400);
  EXPECT_EQ(bridged["to_ms"], kT0 / 1000 + 1000);

  ASSERT_EQ(j["jumps"]["count"], 2) << j.dump(1);
  const json& jump = j["jumps"]["rows"][0];
  EXPECT_EQ(jump["id"], "q:3");
  EXPECT_EQ(jump["space"], "ground_m");
  EXPECT_EQ(jump["from_ms"], kT0 / 1000 + 3400);
  EXPECT_NEAR(jump["speed"].get<double>(), 51, 1e-6);
  const json& image_jump = j["jumps"]["rows"][1];
  EXPECT_EQ(image_jump["id"], "qi:1");
  EXPECT_EQ(image_jump["space"], "image_px");
  EXPECT_NEAR(image_jump["distance"].get<double>(), 610, 1e-9);
  EXPECT_NEAR(image_jump["speed"].get<double>(), 61, 1e-6);  // 6.1 heights in 0.1 s

  ASSERT_EQ(j["id_switches"]["count"], 2) << j.dump(1);
  const json& sw = j["id_switches"]["rows"][0];
  EXPECT_EQ(sw["ended"], "q:4");
  EXPECT_EQ(sw["started"], "q:5");
  EXPECT_NEAR(sw["gap_s"].get<double>(), 1.0, 1e-9);
  EXPECT_NEAR(sw["distance"].get<double>(), 0.5, 1e-9);
  const json& image_sw = j["id_switches"]["rows"][1];
  EXPECT_EQ(image_sw["ended"], "qi:1");
  EXPECT_EQ(image_sw["started"], "qi:2");
  EXPECT_NEAR(image_sw["distance"].get<double>(), 0.5, 1e-9);  // box heights

  // The thresholds are the request's.
  const json loose = json::parse(
      Get(api, "/api/v1/stats/quality?short_points=3&max_speed_mps=60&switch_dist_m=0.4&stream=q")
          .body);
  EXPECT_EQ(loose["tracks"], 7);
  EXPECT_EQ(loose["short_tracks"]["count"], 0);
  EXPECT_EQ(loose["jumps"]["count"], 0);
  EXPECT_EQ(loose["id_switches"]["count"], 0);
  EXPECT_EQ(loose["fragments"]["count"], 2);
  // Rows are capped by _size; the counts are not.
  const json capped = json::parse(Get(api, "/api/v1/stats/quality?_size=1").body);
  EXPECT_EQ(capped["jumps"]["count"], 2);
  EXPECT_EQ(capped["jumps"]["rows"].size(), 1u);
  const http::ApiResponse bad = Get(api, "/api/v1/stats/quality?max_speed_mps=fast");
  EXPECT_EQ(bad.status, 400);
  EXPECT_THAT(bad.body, HasSubstr("max_speed_mps"));
}

}  // namespace
}  // namespace moana::testing
