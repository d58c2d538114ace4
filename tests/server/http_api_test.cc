// The web API (server/http/) inside moana-server, in process on 127.0.0.1:0
// with a temp-file SQLite store holding one replay of the synthetic "ci"
// sequence: every endpoint's happy path against what the replay returned,
// paging with _next complete and stable, errors that name the parameter,
// 404s, read-only methods, bearer tokens, and an OpenAPI document that lists
// every route.
#include <filesystem>
#include <map>
#include <set>
#include <thread>

#include "absl/strings/escaping.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"
#include "core/tracker/online_calibration.h"
#include "tests/server/server_test_util.h"
#include "tests/testing/status_matchers.h"

// Last: glibc's <resolv.h>, which httplib.h includes, defines _res, a
// parameter name in Eigen's headers.
#include <httplib.h>

namespace moana::testing {
namespace {

using ::testing::HasSubstr;
using json = nlohmann::json;

constexpr char kStream[] = "ci-web";

// One server and one stored replay for the whole suite: the replay is the
// expensive part, and every test only reads.
class HttpApiTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    absl::StatusOr<core::Sequence> seq = LoadCiSequence();
    ASSERT_TRUE(seq.ok()) << seq.status();
    const std::string db = absl::StrCat(TestDir("http"), "/api.db");
    for (const char* suffix : {"", "-wal", "-shm"}) std::filesystem::remove(db + suffix);
    server::ServerOptions options = TestOptions();
    options.db_path = db;
    options.http_listen_address = "127.0.0.1:0";
    absl::StatusOr<std::unique_ptr<server::MoanaServer>> s = server::MoanaServer::Start(options);
    ASSERT_TRUE(s.ok()) << s.status();
    server_ = s->release();
    client::ClientOptions co;
    co.address = absl::StrCat("127.0.0.1:", server_->port());
    absl::StatusOr<std::unique_ptr<client::TrackerClient>> c = client::TrackerClient::Connect(co);
    ASSERT_TRUE(c.ok()) << c.status();
    client::ReplayOptions replay;
    replay.stream_id = kStream;
    absl::StatusOr<client::ReplayResult> r = client::ReplaySequence(**c, *seq, replay);
    ASSERT_TRUE(r.ok()) << r.status();
    rows_ = new std::vector<core::MotRow>(r->rows);
    replay_mot_ = new std::string();
    const std::string mot_path = absl::StrCat(TestDir("http"), "/replay.txt");
    ASSERT_TRUE(core::WriteMotFile(mot_path, r->rows).ok());
    *replay_mot_ = ReadAll(mot_path);
    const absl::Status closed = WaitClosedInStore(*server_, kStream);
    ASSERT_TRUE(closed.ok()) << closed;
  }

  static void TearDownTestSuite() {
    delete server_;
    server_ = nullptr;
    delete rows_;
    delete replay_mot_;
  }

  void SetUp() override { ASSERT_NE(server_, nullptr); }

  static httplib::Client Client() {
    httplib::Client c("127.0.0.1", server_->http_port());
    c.set_read_timeout(20, 0);
    return c;
  }

  // GET path; the body parsed as JSON (a failed test and null when not).
  static json GetJson(const std::string& path, int expected_status = 200) {
    httplib::Client c = Client();
    httplib::Result res = c.Get(path.c_str());
    EXPECT_TRUE(res) << path << ": " << httplib::to_string(res.error());
    if (!res) return nullptr;
    EXPECT_EQ(res->status, expected_status) << path << ": " << res->body;
    EXPECT_EQ(res->get_header_value("Content-Type"), "application/json") << path;
    json j = json::parse(res->body, nullptr, /*allow_exceptions=*/false);
    EXPECT_FALSE(j.is_discarded()) << path << ": not JSON: " << res->body;
    return j;
  }

  // Every row of a paged list, following next_url; checks the Link header.
  static std::vector<json> GetAllPages(const std::string& first, int* pages) {
    std::vector<json> rows;
    std::string path = first;
    *pages = 0;
    for (int guard = 0; guard < 10000 && !path.empty(); ++guard) {
      httplib::Client c = Client();
      httplib::Result res = c.Get(path.c_str());
      if (!res || res->status != 200) {
        ADD_FAILURE() << path << ": " << (res ? res->body : httplib::to_string(res.error()));
        break;
      }
      ++*pages;
      const json j = json::parse(res->body);
      for (const json& row : j["rows"]) rows.push_back(row);
      if (j["next"].is_null()) {
        EXPECT_FALSE(res->has_header("Link"));
        break;
      }
      const std::string next_url = j["next_url"];
      EXPECT_EQ(res->get_header_value("Link"), absl::StrCat("<", next_url, ">; rel=\"next\""));
      const std::string prefix = absl::StrCat("http://127.0.0.1:", server_->http_port());
      EXPECT_EQ(next_url.rfind(prefix, 0), 0u) << next_url;
      path = next_url.substr(prefix.size());
    }
    return rows;
  }

  static std::set<int64_t> TrackIdsOfReplay() {
    std::set<int64_t> ids;
    for (const core::MotRow& r : *rows_) ids.insert(r.id);
    return ids;
  }

  static server::MoanaServer* server_;
  static std::vector<core::MotRow>* rows_;
  static std::string* replay_mot_;
};

server::MoanaServer* HttpApiTest::server_ = nullptr;
std::vector<core::MotRow>* HttpApiTest::rows_ = nullptr;
std::string* HttpApiTest::replay_mot_ = nullptr;

TEST_F(HttpApiTest, HealthAndSiteDescribeTheServer) {
  const json health = GetJson("/api/v1/health");
  EXPECT_EQ(health["ok"], true);
  EXPECT_EQ(health["store"]["available"], true);
  EXPECT_EQ(health["live"]["available"], true);
  EXPECT_GT(health["live"]["last_seq"].get<int64_t>(), 0) << "the replay was published";
  const json site = GetJson("/api/v1/site");
  EXPECT_EQ(site["site"], "default");
  EXPECT_EQ(site["stream_count"], 1);
}

TEST_F(HttpApiTest, StreamsListTheReplayedStream) {
  const json list = GetJson("/api/v1/streams");
  ASSERT_EQ(list["rows"].size(), 1u);
  const json& s = list["rows"][0];
  EXPECT_EQ(s["id"], kStream);
  EXPECT_EQ(s["space"], "ground_m") << "the ci sequence has a calibration";
  EXPECT_FALSE(s["closed_ms"].is_null());
  const json one = GetJson(absl::StrCat("/api/v1/streams/", kStream));
  EXPECT_EQ(one["id"], kStream);
  EXPECT_EQ(one["frame_rate_hz"], 10);
}

TEST_F(HttpApiTest, TracksSummariseEveryReplayedTrack) {
  const json list = GetJson(absl::StrCat("/api/v1/tracks?stream=", kStream, "&_size=1000"));
  std::map<int64_t, int64_t> rows_per_track;
  for (const core::MotRow& r : *rows_) ++rows_per_track[r.id];
  ASSERT_EQ(list["rows"].size(), rows_per_track.size());
  EXPECT_EQ(list["total"], rows_per_track.size());
  int64_t previous = 0;
  for (const json& t : list["rows"]) {
    const int64_t id = t["track_id"];
    EXPECT_GT(id, previous) << "ordered by track id";
    previous = id;
    EXPECT_EQ(t["point_count"], rows_per_track[id]) << "track " << id;
    EXPECT_EQ(t["id"], absl::StrCat(kStream, ":", id));
    EXPECT_LE(t["start_ms"].get<int64_t>(), t["end_ms"].get<int64_t>());
    EXPECT_GE(t["path_length_m"].get<double>(), 0);
    if (t["duration_s"].get<double>() > 0) {
      EXPECT_NEAR(t["mean_speed_mps"].get<double>(),
                  t["path_length_m"].get<double>() / t["duration_s"].get<double>(), 1e-9);
    }
    EXPECT_EQ(t["first"].size(), 2u);
  }
}

TEST_F(HttpApiTest, TracksFilterByWindowDurationAndBox) {
  const json all = GetJson("/api/v1/tracks?_size=1000");
  const size_t n = all["rows"].size();
  ASSERT_GT(n, 1u);
  // Window [2 s, 3 s): exactly the tracks whose extent overlaps it.
  size_t overlapping = 0;
  for (const json& t : all["rows"]) {
    overlapping += (t["end_ms"].get<int64_t>() >= 2000 && t["start_ms"].get<int64_t>() < 3000);
  }
  EXPECT_EQ(GetJson("/api/v1/tracks?start=2&end=3&_size=1000")["rows"].size(), overlapping);
  // RFC 3339 is the same instant.
  EXPECT_EQ(GetJson("/api/v1/tracks?start=1970-01-01T00:00:02Z&end=1970-01-01T00:00:03Z&_size=1000")
                ["rows"].size(),
            overlapping);
  // Long tracks only.
  size_t long_tracks = 0;
  for (const json& t : all["rows"]) long_tracks += t["duration_s"].get<double>() >= 3.0;
  EXPECT_EQ(GetJson("/api/v1/tracks?min_duration_s=3&_size=1000")["rows"].size(), long_tracks);
  // A box around one track's first position contains at least that track.
  const json& t0 = all["rows"][0];
  const double x = t0["first"][0], y = t0["first"][1];
  const json boxed = GetJson(absl::StrFormat("/api/v1/tracks?bbox=%f,%f,%f,%f&_size=1000", x - 0.01,
                                             y - 0.01, x + 0.01, y + 0.01));
  ASSERT_GE(boxed["rows"].size(), 1u);
  EXPECT_LT(boxed["rows"].size(), n);
  bool found = false;
  for (const json& t : boxed["rows"]) found = found || t["id"] == t0["id"];
  EXPECT_TRUE(found);
}

TEST_F(HttpApiTest, PagingWithNextIsCompleteAndStable) {
  const json all = GetJson("/api/v1/tracks?_size=1000");
  int pages = 0;
  const std::vector<json> paged = GetAllPages("/api/v1/tracks?_size=3", &pages);
  ASSERT_EQ(paged.size(), all["rows"].size());
  EXPECT_EQ(pages, static_cast<int>((paged.size() + 2) / 3));
  for (size_t i = 0; i < paged.size(); ++i) EXPECT_EQ(paged[i]["id"], all["rows"][i]["id"]);
  // The same token gives the same page again.
  const json first = GetJson("/api/v1/tracks?_size=3");
  const std::string token = first["next"];
  const json a = GetJson(absl::StrCat("/api/v1/tracks?_size=3&_next=", token));
  const json b = GetJson(absl::StrCat("/api/v1/tracks?_size=3&_next=", token));
  EXPECT_EQ(a["rows"], b["rows"]);

  // A track's points in pages of 7: every stored point once, in time order.
  const std::string id = all["rows"][0]["id"];
  const std::vector<json> points =
      GetAllPages(absl::StrCat("/api/v1/tracks/", id, "/points?_size=7"), &pages);
  EXPECT_EQ(points.size(), all["rows"][0]["point_count"].get<size_t>());
  for (size_t i = 1; i < points.size(); ++i) {
    EXPECT_LT(points[i - 1]["t"].get<int64_t>(), points[i]["t"].get<int64_t>());
  }
}

TEST_F(HttpApiTest, TrackAndItsPointsMatchTheReplay) {
  const int64_t track = rows_->at(rows_->size() / 2).id;
  std::vector<core::MotRow> expected;
  for (const core::MotRow& r : *rows_) {
    if (r.id == track) expected.push_back(r);
  }
  const std::string id = absl::StrCat(kStream, ":", track);
  const json t = GetJson(absl::StrCat("/api/v1/tracks/", id));
  EXPECT_EQ(t["track_id"], track);
  EXPECT_EQ(t["state"], "deleted") << "the stream was closed";
  EXPECT_EQ(t["point_count"], expected.size());
  const json pts = GetJson(absl::StrCat("/api/v1/tracks/", id, "/points?_size=1000&fields=frame,x,y"));
  ASSERT_EQ(pts["rows"].size(), expected.size());
  for (size_t i = 0; i < expected.size(); ++i) {
    const json& p = pts["rows"][i];
    EXPECT_EQ(p.size(), 3u) << "only the fields asked for";
    EXPECT_EQ(p["frame"], expected[i].frame);
    ASSERT_TRUE(expected[i].world_x.has_value());
    EXPECT_NEAR(p["x"].get<double>(), *expected[i].world_x, 1e-3);
  }
  // Columns shape: one array per field, same values.
  const json cols = GetJson(
      absl::StrCat("/api/v1/tracks/", id, "/points?_size=1000&fields=t,x&_shape=columns"));
  ASSERT_EQ(cols["columns"]["x"].size(), expected.size());
  EXPECT_EQ(cols["columns"]["x"][0], pts["rows"][0]["x"]);
  // Decimation keeps the first and the last point.
  const json dec = GetJson(absl::StrCat("/api/v1/tracks/", id, "/points?max_points=3&fields=frame"));
  ASSERT_EQ(dec["rows"].size(), std::min<size_t>(3, expected.size()));
  EXPECT_EQ(dec["rows"][0]["frame"], expected.front().frame);
  EXPECT_EQ(dec["rows"].back()["frame"], expected.back().frame);
  // A bare track id works with stream=.
  EXPECT_EQ(GetJson(absl::StrCat("/api/v1/tracks/", track, "?stream=", kStream))["id"], id);
}

TEST_F(HttpApiTest, TrajectoriesAreDecimatedPerTrack) {
  const json all = GetJson("/api/v1/trajectories?max_points=5&_size=1000");
  EXPECT_EQ(all["rows"].size(), TrackIdsOfReplay().size());
  for (const json& row : all["rows"]) {
    EXPECT_LE(row["t"].size(), 5u);
    EXPECT_EQ(row["t"].size(), row["x"].size());
    EXPECT_EQ(row["x"].size(), row["y"].size());
  }
  // A window keeps only points inside it.
  const json w = GetJson("/api/v1/trajectories?start=1&end=2&max_points=1000&_size=1000");
  ASSERT_GT(w["rows"].size(), 0u);
  for (const json& row : w["rows"]) {
    for (const json& t : row["t"]) {
      EXPECT_GE(t.get<int64_t>(), 1000);
      EXPECT_LT(t.get<int64_t>(), 2000);
    }
  }
}

TEST_F(HttpApiTest, SnapshotInterpolatesBetweenStoredPoints) {
  // At frame 30 exactly (t = 2.9 s) every track with a point there appears
  // at that point.
  std::map<int64_t, core::MotRow> at_frame;
  for (const core::MotRow& r : *rows_) {
    if (r.frame == 30) at_frame[r.id] = r;
  }
  ASSERT_FALSE(at_frame.empty());
  const json snap = GetJson("/api/v1/snapshot?t=2.9");
  EXPECT_EQ(snap["t_ms"], 2900);
  std::map<int64_t, json> got;
  for (const json& row : snap["rows"]) got[row["track_id"]] = row;
  for (const auto& [id, row] : at_frame) {
    ASSERT_TRUE(got.count(id)) << "track " << id;
    EXPECT_NEAR(got[id]["x"].get<double>(), *row.world_x, 1e-3);
    EXPECT_NEAR(got[id]["y"].get<double>(), *row.world_y, 1e-3);
  }
  // Half-way between frames 30 and 31: between the two positions.
  const json mid = GetJson("/api/v1/snapshot?t=2.95");
  for (const json& row : mid["rows"]) {
    const int64_t id = row["track_id"];
    auto a = at_frame.find(id);
    if (a == at_frame.end()) continue;
    for (const core::MotRow& b : *rows_) {
      if (b.id == id && b.frame == 31) {
        EXPECT_NEAR(row["x"].get<double>(), (*a->second.world_x + *b.world_x) / 2, 1e-3);
      }
    }
  }
  // Before anything was tracked: nobody.
  EXPECT_EQ(GetJson("/api/v1/snapshot?t=-100")["rows"].size(), 0u);
}

TEST_F(HttpApiTest, OccupancyAndHeatmapCountThePoints) {
  const json occ = GetJson("/api/v1/stats/occupancy?bin_s=0.1&_shape=columns");
  const json& tracks = occ["columns"]["tracks"];
  std::map<int, std::set<int>> per_frame;
  for (const core::MotRow& r : *rows_) per_frame[r.frame].insert(r.id);
  // The first bin starts at the first point; bins are one frame wide.
  const int first_frame = per_frame.begin()->first;
  for (const auto& [frame, ids] : per_frame) {
    ASSERT_LT(static_cast<size_t>(frame - first_frame), tracks.size());
    EXPECT_EQ(tracks[frame - first_frame], ids.size()) << "frame " << frame;
  }
  const json heat = GetJson("/api/v1/stats/heatmap?cell_m=1");
  int64_t total = 0;
  for (const json& c : heat["counts"]) total += c.get<int64_t>();
  EXPECT_EQ(total, static_cast<int64_t>(rows_->size()));
  EXPECT_EQ(heat["counts"].size(), heat["cols"].get<size_t>() * heat["rows"].get<size_t>());
}

TEST_F(HttpApiTest, ExportsHoldEveryPoint) {
  httplib::Client c = Client();
  httplib::Result mot = c.Get(absl::StrCat("/api/v1/export/mot.txt?stream=", kStream).c_str());
  ASSERT_TRUE(mot);
  EXPECT_EQ(mot->status, 200);
  EXPECT_EQ(mot->body, *replay_mot_) << "byte for byte the replay's MOT result";

  httplib::Result nd = c.Get("/api/v1/export/tracks.ndjson");
  ASSERT_TRUE(nd);
  std::vector<std::string> lines = absl::StrSplit(nd->body, '\n', absl::SkipEmpty());
  EXPECT_EQ(lines.size(), rows_->size());
  const json first = json::parse(lines.front());
  EXPECT_EQ(first["stream"], kStream);
  EXPECT_TRUE(first.contains("t_ms"));

  httplib::Result csv = c.Get("/api/v1/export/tracks.csv?start=1&end=2");
  ASSERT_TRUE(csv);
  lines = absl::StrSplit(csv->body, '\n', absl::SkipEmpty());
  size_t in_window = 0;
  for (const core::MotRow& r : *rows_) in_window += (r.frame >= 11 && r.frame < 21);
  ASSERT_EQ(lines.size(), in_window + 1) << "a header and the window's points";
  EXPECT_THAT(lines[0], HasSubstr("stream,track_id,t_ms"));
}

TEST_F(HttpApiTest, ErrorsNameTheParameter) {
  struct Case {
    std::string path;
    int status;
    std::string names;
  };
  const std::vector<Case> cases = {
      {"/api/v1/tracks?_size=0", 400, "_size"},
      {"/api/v1/tracks?_size=1001", 400, "_size"},
      {"/api/v1/tracks?start=yesterday", 400, "start"},
      {"/api/v1/tracks?start=5&end=4", 400, "end"},
      {"/api/v1/tracks?bbox=1,2,3", 400, "bbox"},
      {"/api/v1/tracks?bbox=3,0,1,1", 400, "bbox"},
      {"/api/v1/tracks?_next=garbage", 400, "_next"},
      {"/api/v1/tracks?_shape=rows", 400, "_shape"},
      {"/api/v1/tracks?min_duration_s=-1", 400, "min_duration_s"},
      {"/api/v1/tracks/ci-web:1/points?fields=t,speed", 400, "fields"},
      {"/api/v1/tracks/ci-web:1/points?max_points=1", 400, "max_points"},
      {"/api/v1/tracks/nocolon", 400, "id"},
      {"/api/v1/snapshot", 400, "t"},
      {"/api/v1/stats/occupancy?bin_s=0", 400, "bin_s"},
      {"/api/v1/stats/heatmap?cell_m=abc", 400, "cell_m"},
      {"/api/v1/updates?after=-3&wait_s=0", 400, "after"},
      {"/api/v1/streams/nope", 404, "nope"},
      {"/api/v1/tracks?stream=nope", 404, "nope"},
      {"/api/v1/tracks/ci-web:999999", 404, "ci-web:999999"},
      {"/api/v1/tracks/nope:1", 404, "nope"},
      {"/api/v1/nothing", 404, "/api/v1/nothing"},
  };
  for (const Case& c : cases) {
    const json j = GetJson(c.path, c.status);
    EXPECT_EQ(j["ok"], false) << c.path;
    EXPECT_EQ(j["status"], c.status) << c.path;
    EXPECT_THAT(j["error"].get<std::string>(), HasSubstr(c.names)) << c.path;
  }
  // A token of another endpoint is refused.
  const std::string streams_token = absl::WebSafeBase64Escape("streams|ci-web");
  EXPECT_THAT(GetJson(absl::StrCat("/api/v1/tracks?_next=", streams_token), 400)["error"]
                  .get<std::string>(),
              HasSubstr("_next"));
}

TEST_F(HttpApiTest, ReadsPastTheTimeOrPointLimitAreRefused) {
  http::ApiOptions options;
  options.query_time_limit = absl::ZeroDuration();
  const http::Api slow(options, server_->store(), nullptr, nullptr);
  http::ApiRequest request;
  // trajectories reads points (tracks reads the store's track summaries).
  request.path = "/api/v1/trajectories";
  http::ApiResponse r = slow.Handle(request);
  EXPECT_EQ(r.status, 504);
  EXPECT_THAT(r.body, HasSubstr("start/end"));
  options = http::ApiOptions();
  options.max_scan_points = 10;
  const http::Api small(options, server_->store(), nullptr, nullptr);
  r = small.Handle(request);
  EXPECT_EQ(r.status, 400);
  EXPECT_THAT(r.body, HasSubstr("start/end"));
  // Within the limits the same request is answered.
  const http::Api fine(http::ApiOptions{}, server_->store(), nullptr, nullptr);
  EXPECT_EQ(fine.Handle(request).status, 200);
}

TEST_F(HttpApiTest, WritesAreRefused) {
  httplib::Client c = Client();
  for (const char* path : {"/api/v1/tracks", "/api/v1/streams/ci-web"}) {
    httplib::Result post = c.Post(path, "{}", "application/json");
    ASSERT_TRUE(post);
    EXPECT_EQ(post->status, 405) << path;
    httplib::Result del = c.Delete(path);
    ASSERT_TRUE(del);
    EXPECT_EQ(del->status, 405) << path;
  }
}

TEST_F(HttpApiTest, OpenApiListsEveryRoute) {
  const json doc = GetJson("/api/v1/openapi.json");
  ASSERT_TRUE(doc.contains("paths"));
  // The server's own route table, not a copy of it.
  http::Api api(http::ApiOptions{}, nullptr, nullptr, nullptr);
  const std::vector<std::string> routes = api.RoutePaths();
  EXPECT_GE(routes.size(), 18u);
  for (const std::string& route : routes) {
    EXPECT_TRUE(doc["paths"].contains(route)) << route << " is missing from openapi.json";
  }
  for (auto it = doc["paths"].begin(); it != doc["paths"].end(); ++it) {
    EXPECT_NE(std::find(routes.begin(), routes.end(), it.key()), routes.end())
        << it.key() << " is documented but not served";
  }
}

TEST_F(HttpApiTest, MetricsAndTheViewerAreServed) {
  httplib::Client c = Client();
  httplib::Result m = c.Get("/metrics");
  ASSERT_TRUE(m);
  EXPECT_EQ(m->status, 200);
  EXPECT_THAT(m->body, HasSubstr("moana_frames_total"));
  httplib::Result index = c.Get("/");
  ASSERT_TRUE(index);
  EXPECT_EQ(index->status, 200);
  EXPECT_THAT(index->get_header_value("Content-Type"), HasSubstr("text/html"));
  const std::string etag = index->get_header_value("ETag");
  ASSERT_FALSE(etag.empty());
  httplib::Result again = c.Get("/", httplib::Headers{{"If-None-Match", etag}});
  ASSERT_TRUE(again);
  EXPECT_EQ(again->status, 304);
  httplib::Result js = c.Get("/app.js");
  ASSERT_TRUE(js);
  EXPECT_EQ(js->status, 200);
  EXPECT_THAT(js->get_header_value("Content-Type"), HasSubstr("javascript"));
  httplib::Result missing = c.Get("/no-such-file.js");
  ASSERT_TRUE(missing);
  EXPECT_EQ(missing->status, 404);
}

// Tokens: the gRPC server's per-site tokens guard the API too, and a token
// sees its own site's streams only.
TEST(HttpAuthTest, BearerTokensGuardTheApiAndScopeItToTheSite) {
  server::ServerOptions options = TestOptions();
  options.http_listen_address = "127.0.0.1:0";
  options.tokens = {{"secret-a", "site-a"}, {"secret-b", "site-b"}};
  const std::string db = absl::StrCat(TestDir("http"), "/auth.db");
  for (const char* suffix : {"", "-wal", "-shm"}) std::filesystem::remove(db + suffix);
  options.db_path = db;
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s, server::MoanaServer::Start(options));
  storage::StreamInfo a;
  a.stream_id = "cam-a";
  a.site = "site-a";
  ASSERT_OK(s->store()->OpenStream(a).status());
  ASSERT_OK(s->store()->Flush(absl::Now() + absl::Seconds(10)));

  httplib::Client c("127.0.0.1", s->http_port());
  httplib::Result anon = c.Get("/api/v1/streams");
  ASSERT_TRUE(anon);
  EXPECT_EQ(anon->status, 401);
  EXPECT_THAT(anon->body, HasSubstr("Authorization"));
  httplib::Result wrong = c.Get("/api/v1/streams", {{"Authorization", "Bearer nope"}});
  ASSERT_TRUE(wrong);
  EXPECT_EQ(wrong->status, 401);
  httplib::Result own = c.Get("/api/v1/streams", {{"Authorization", "Bearer secret-a"}});
  ASSERT_TRUE(own);
  EXPECT_EQ(own->status, 200);
  EXPECT_THAT(own->body, HasSubstr("cam-a"));
  httplib::Result other = c.Get("/api/v1/streams", {{"Authorization", "Bearer secret-b"}});
  ASSERT_TRUE(other);
  EXPECT_EQ(other->status, 200);
  EXPECT_THAT(other->body, ::testing::Not(HasSubstr("cam-a")));
  httplib::Result other_one = c.Get("/api/v1/streams/cam-a?access_token=secret-b");
  ASSERT_TRUE(other_one);
  EXPECT_EQ(other_one->status, 404) << "another site's stream does not exist for this token";
  // Health and the viewer's files are public: they hold no data.
  httplib::Result health = c.Get("/api/v1/health");
  ASSERT_TRUE(health);
  EXPECT_EQ(health->status, 200);
  httplib::Result index = c.Get("/");
  ASSERT_TRUE(index);
  EXPECT_EQ(index->status, 200);
}

TEST(HttpCorsTest, OnlyAllowedOriginsGetCorsHeaders) {
  server::ServerOptions options = TestOptions();
  options.http_listen_address = "127.0.0.1:0";
  options.http_cors_origins = {"https://ops.example"};
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s,
                       server::MoanaServer::Start(options, std::make_shared<server::NullResultSink>()));
  httplib::Client c("127.0.0.1", s->http_port());
  httplib::Result allowed = c.Get("/api/v1/health", {{"Origin", "https://ops.example"}});
  ASSERT_TRUE(allowed);
  EXPECT_EQ(allowed->get_header_value("Access-Control-Allow-Origin"), "https://ops.example");
  httplib::Result other = c.Get("/api/v1/health", {{"Origin", "https://evil.example"}});
  ASSERT_TRUE(other);
  EXPECT_FALSE(other->has_header("Access-Control-Allow-Origin"));
  // Without a database the data endpoints say so.
  httplib::Result tracks = c.Get("/api/v1/tracks");
  ASSERT_TRUE(tracks);
  EXPECT_EQ(tracks->status, 503);
  EXPECT_THAT(tracks->body, HasSubstr("--db"));
}

}  // namespace
}  // namespace moana::testing

namespace moana::testing {
namespace {

// A stream's online self-calibration is in its JSON, the camera included, so
// that a viewer can put its image foot points on the ground in metres.
TEST(HttpSelfCalibrationTest, StreamJsonCarriesTheSelfCalibration) {
  const std::string db = absl::StrCat(TestDir("http"), "/selfcal.db");
  for (const char* suffix : {"", "-wal", "-shm"}) std::filesystem::remove(db + suffix);
  server::ServerOptions options = TestOptions();
  options.db_path = db;
  options.http_listen_address = "127.0.0.1:0";
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s,
                       server::MoanaServer::Start(options));
  core::SelfCalibrationStatus cal;
  cal.state = core::SelfCalibrationState::kAdopted;
  cal.frame_index = 211;
  cal.focal_px = 927;
  cal.camera_height_m = 8.06;
  cal.camera = "moana-camera v1\n...";
  storage::StreamInfo with, without;
  with.stream_id = "selfcal";
  with.self_calibration = core::SelfCalibrationText(cal);
  without.stream_id = "plain";
  ASSERT_OK(s->store()->OpenStream(with).status());
  ASSERT_OK(s->store()->OpenStream(without).status());
  ASSERT_OK(s->store()->Flush(absl::Now() + absl::Seconds(10)));
  httplib::Client c("127.0.0.1", s->http_port());
  httplib::Result one = c.Get("/api/v1/streams/selfcal");
  ASSERT_TRUE(one) << "no response";
  ASSERT_EQ(one->status, 200) << one->body;
  const nlohmann::json j = nlohmann::json::parse(one->body);
  const nlohmann::json& sc = j["self_calibration"];
  EXPECT_EQ(sc["state"], "adopted");
  EXPECT_EQ(sc["frame_index"], 211);
  EXPECT_EQ(sc["focal_px"], 927);
  EXPECT_TRUE(sc["focal_sd_px"].is_null()) << "not computed: null, not NaN";
  EXPECT_EQ(sc["camera_height_m"], 8.06);
  EXPECT_EQ(sc["camera"], "moana-camera v1\n...");
  httplib::Result other = c.Get("/api/v1/streams/plain");
  ASSERT_TRUE(other);
  EXPECT_TRUE(nlohmann::json::parse(other->body)["self_calibration"].is_null());
}

}  // namespace
}  // namespace moana::testing
