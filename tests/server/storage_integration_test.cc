// The server with its trajectory database, in process on 127.0.0.1:0 with a
// temp-file SQLite store: a replay of the synthetic "ci" sequence is stored
// point for point, the query RPCs filter by window, region and track and
// page through, bad fields are named, other sites are refused, a server
// without a database refuses queries, and the data survives a restart.
#include <filesystem>
#include <set>
#include <thread>
#include <utility>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "core/common/args.h"
#include "server/server_options.h"
#include "server/sqlite_result_sink.h"
#include "storage/sqlite_track_store.h"
#include "tests/server/server_test_util.h"
#include "tests/testing/status_matchers.h"

namespace moana::testing {
namespace {

using ::testing::HasSubstr;
using ::testing::SizeIs;

class StorageIntegrationTest : public CiDbTest {
 protected:
  StorageIntegrationTest() : CiDbTest("storage") {}

  static v1::QueryTrajectoriesRequest Query(const std::string& stream_id) {
    v1::QueryTrajectoriesRequest q;
    q.set_stream_id(stream_id);
    return q;
  }

  std::string MotBytes(const std::vector<core::MotRow>& rows, const std::string& name) {
    const std::string path = absl::StrCat(TestDir("storage"), "/", name);
    EXPECT_OK(core::WriteMotFile(path, rows));
    return ReadAll(path);
  }

};

// (frame, track id) of every point, each counted.
std::multiset<std::pair<int64_t, int64_t>> FrameTrackPairs(const std::vector<v1::TrackPoint>& ps) {
  std::multiset<std::pair<int64_t, int64_t>> out;
  for (const v1::TrackPoint& p : ps) out.insert({p.frame_index(), p.track_id()});
  return out;
}

TEST_F(StorageIntegrationTest, ReplayIsStoredAndQueryable) {
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s, StartWithDb());
  ASSERT_NE(s->store(), nullptr);
  ASSERT_OK_AND_ASSIGN(auto c, Connect(*s));
  client::ReplayOptions replay;
  replay.stream_id = "ci-db";
  ASSERT_OK_AND_ASSIGN(client::ReplayResult r, client::ReplaySequence(*c, seq_, replay));
  ASSERT_EQ(r.frames_rejected, 0);
  ASSERT_TRUE(r.has_camera);
  ASSERT_GT(r.rows.size(), 2 * 61u);  // enough for three pages below
  ASSERT_OK(WaitClosedInStore(*s, "ci-db"));

  // The whole window, in pages of 61: every row of the replay's result, once.
  v1::QueryTrajectoriesRequest all = Query("ci-db");
  all.set_page_size(61);
  ASSERT_OK_AND_ASSIGN(v1::QueryTrajectoriesResponse first, c->QueryTrajectories(all));
  EXPECT_THAT(first.points(), SizeIs(61));
  EXPECT_FALSE(first.next_page_token().empty());
  ASSERT_OK_AND_ASSIGN(std::vector<v1::TrackPoint> points, c->QueryAllPoints(all));
  ASSERT_EQ(points.size(), r.rows.size());
  const auto pairs = FrameTrackPairs(points);
  for (const core::MotRow& row : r.rows) {
    EXPECT_EQ(pairs.count({row.frame, row.id}), 1u) << "frame " << row.frame << " id " << row.id;
  }
  for (size_t i = 1; i < points.size(); ++i) {
    ASSERT_LE(points[i - 1].timestamp_us(), points[i].timestamp_us()) << "point " << i;
  }
  for (const v1::TrackPoint& p : points) {
    EXPECT_EQ(p.stream_id(), "ci-db");
    EXPECT_TRUE(p.has_ground());
    EXPECT_EQ(p.timestamp_us(), (p.frame_index() - 1) * 100000) << "10 fps, from 0";
  }
  // Stored exactly: as MOT rows the points are the replay's result file.
  ASSERT_OK_AND_ASSIGN(std::string mot, client::FormatPoints(points, "mot"));
  const std::string replay_file = MotBytes(r.rows, "replay.txt");
  EXPECT_EQ(mot, replay_file);

  // A time window [frame 20, frame 40): only points inside, all of them.
  const int64_t start = 19 * 100000, end = 39 * 100000;
  v1::QueryTrajectoriesRequest window = Query("ci-db");
  window.set_start_timestamp_us(start);
  window.set_end_timestamp_us(end);
  ASSERT_OK_AND_ASSIGN(std::vector<v1::TrackPoint> in_window, c->QueryAllPoints(window));
  size_t expected = 0;
  for (const core::MotRow& row : r.rows) expected += (row.frame >= 20 && row.frame < 40) ? 1 : 0;
  EXPECT_EQ(in_window.size(), expected);
  EXPECT_GT(expected, 0u);
  for (const v1::TrackPoint& p : in_window) {
    EXPECT_GE(p.timestamp_us(), start);
    EXPECT_LT(p.timestamp_us(), end);
  }

  // A ground rectangle: the lower-left quarter around the median position.
  std::vector<double> xs, ys;
  for (const v1::TrackPoint& p : points) {
    xs.push_back(p.ground_x_m());
    ys.push_back(p.ground_y_m());
  }
  std::sort(xs.begin(), xs.end());
  std::sort(ys.begin(), ys.end());
  v1::GroundRect rect;
  rect.set_min_x_m(xs.front() - 1);
  rect.set_min_y_m(ys.front() - 1);
  rect.set_max_x_m(xs[xs.size() / 2]);
  rect.set_max_y_m(ys[ys.size() / 2]);
  auto inside = [&rect](const v1::TrackPoint& p) {
    return p.ground_x_m() >= rect.min_x_m() && p.ground_x_m() <= rect.max_x_m() &&
           p.ground_y_m() >= rect.min_y_m() && p.ground_y_m() <= rect.max_y_m();
  };
  v1::QueryTrajectoriesRequest region = Query("ci-db");
  *region.mutable_rect() = rect;
  ASSERT_OK_AND_ASSIGN(std::vector<v1::TrackPoint> in_rect, c->QueryAllPoints(region));
  expected = static_cast<size_t>(std::count_if(points.begin(), points.end(), inside));
  EXPECT_GT(expected, 0u);
  EXPECT_LT(expected, points.size());
  EXPECT_EQ(in_rect.size(), expected);
  for (const v1::TrackPoint& p : in_rect) EXPECT_TRUE(inside(p));

  // One track: by query and by GetTrack.
  const int64_t track = points[points.size() / 2].track_id();
  size_t track_rows = 0;
  for (const core::MotRow& row : r.rows) track_rows += row.id == track ? 1 : 0;
  v1::QueryTrajectoriesRequest one = Query("ci-db");
  one.set_track_id(track);
  ASSERT_OK_AND_ASSIGN(std::vector<v1::TrackPoint> of_track, c->QueryAllPoints(one));
  EXPECT_EQ(of_track.size(), track_rows);
  for (const v1::TrackPoint& p : of_track) EXPECT_EQ(p.track_id(), track);
  ASSERT_OK_AND_ASSIGN(v1::GetTrackResponse got, c->GetTrack("ci-db", track));
  EXPECT_EQ(got.track().track_id(), track);
  EXPECT_EQ(got.track().stream_id(), "ci-db");
  EXPECT_EQ(got.track().state(), v1::TRACK_STATE_DELETED);  // the stream was closed
  ASSERT_EQ(static_cast<size_t>(got.points_size()), track_rows);
  for (int i = 0; i < got.points_size(); ++i) {
    EXPECT_EQ(got.points(i).track_id(), track);
    if (i > 0) {
      EXPECT_LT(got.points(i - 1).timestamp_us(), got.points(i).timestamp_us());
    }
  }

  // Tracks present at frame 30: every track with a point there, and each
  // returned one spans the instant.
  const int64_t at = 29 * 100000;
  ASSERT_OK_AND_ASSIGN(std::vector<v1::TrackSummary> active, c->TracksActiveAt("ci-db", at));
  std::set<int64_t> active_ids;
  for (const v1::TrackSummary& t : active) {
    EXPECT_LE(t.first_seen_us(), at);
    EXPECT_GE(t.last_seen_us(), at);
    active_ids.insert(t.track_id());
  }
  for (const v1::TrackPoint& p : points) {
    if (p.timestamp_us() == at) {
      EXPECT_EQ(active_ids.count(p.track_id()), 1u) << p.track_id();
    }
  }
  EXPECT_FALSE(active_ids.empty());
  // Every confirmed track was deleted when the stream closed: its appearance
  // model is in the gallery, and it deserialises.
  ASSERT_OK_AND_ASSIGN(std::vector<v1::GalleryEntry> gallery, c->GetGallery("ci-db", track));
  ASSERT_FALSE(gallery.empty());
  EXPECT_EQ(gallery.back().format_version(), 1);
  EXPECT_EQ(gallery.back().model().substr(0, 4), "MOAM");

  // The status and the metrics show the store.
  ASSERT_OK_AND_ASSIGN(v1::ServerStatus status, c->GetServerStatus());
  ASSERT_TRUE(status.has_store());
  EXPECT_EQ(status.store().path(), db_path_);
  EXPECT_GE(status.store().committed_points(), static_cast<int64_t>(points.size()));
  EXPECT_EQ(status.store().sink_write_errors(), 0);
  EXPECT_EQ(status.store().writer_status(), "");
  ASSERT_OK_AND_ASSIGN(std::string metrics, c->GetMetrics());
  EXPECT_THAT(metrics, HasSubstr("moana_store_committed_points_total "));
  EXPECT_THAT(metrics, HasSubstr("moana_store_writer_up 1"));

  // Restart on the same file: everything is still there.
  s->Shutdown();
  s.reset();
  ASSERT_OK_AND_ASSIGN(s, StartWithDb());
  ASSERT_OK_AND_ASSIGN(c, Connect(*s));
  ASSERT_OK_AND_ASSIGN(std::vector<v1::TrackPoint> again, c->QueryAllPoints(all));
  ASSERT_EQ(again.size(), r.rows.size());
  ASSERT_OK_AND_ASSIGN(std::string mot_again, client::FormatPoints(again, "mot"));
  EXPECT_EQ(mot_again, replay_file);
  // All streams of the site (no stream id) are the same single stream here.
  ASSERT_OK_AND_ASSIGN(std::vector<v1::TrackPoint> everything,
                       c->QueryAllPoints(v1::QueryTrajectoriesRequest()));
  EXPECT_EQ(everything.size(), r.rows.size());
}

TEST_F(StorageIntegrationTest, BadQueriesNameTheField) {
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s, StartWithDb());
  ASSERT_OK_AND_ASSIGN(auto c, Connect(*s));
  client::ReplayOptions replay;
  replay.stream_id = "ci-bad";
  replay.send_images = false;
  ASSERT_OK(client::ReplaySequence(*c, seq_, replay).status());
  ASSERT_OK(WaitClosedInStore(*s, "ci-bad"));

  auto expect_invalid = [&](v1::QueryTrajectoriesRequest q, const std::string& field) {
    EXPECT_THAT(c->QueryTrajectories(q),
                StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr(field)))
        << q.ShortDebugString();
  };
  v1::QueryTrajectoriesRequest q = Query("bad id!");
  expect_invalid(q, "stream_id");
  q = Query("ci-bad");
  q.set_start_timestamp_us(500);
  q.set_end_timestamp_us(100);
  expect_invalid(q, "end_timestamp_us");
  q = Query("ci-bad");
  q.mutable_rect()->set_min_x_m(2);
  q.mutable_rect()->set_max_x_m(1);
  expect_invalid(q, "rect");
  q = Query("ci-bad");
  q.mutable_rect()->set_max_x_m(std::nan(""));
  expect_invalid(q, "rect");
  q = Query("ci-bad");
  q.add_polygon()->set_x_m(1);
  q.add_polygon()->set_x_m(2);
  expect_invalid(q, "polygon");
  q = Query("ci-bad");
  q.set_track_id(0);
  expect_invalid(q, "track_id");
  q = Query("ci-bad");
  q.set_page_size(-1);
  expect_invalid(q, "page_size");
  q = Query("ci-bad");
  q.set_page_size(1000000);
  expect_invalid(q, "page_size");
  q = Query("ci-bad");
  q.set_page_token("not-a-token");
  expect_invalid(q, "page_token");
  EXPECT_THAT(c->GetTrack("ci-bad", 0),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("track_id")));
  EXPECT_THAT(c->GetTrack("", 1),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("stream_id")));
  EXPECT_THAT(c->TracksActiveAt("x y", 0),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("stream_id")));

  // Unknown stream or track.
  EXPECT_THAT(c->QueryTrajectories(Query("nope")),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("nope")));
  EXPECT_THAT(c->GetTrack("nope", 1), StatusIs(absl::StatusCode::kNotFound, HasSubstr("nope")));
  EXPECT_THAT(c->TracksActiveAt("nope", 0), StatusIs(absl::StatusCode::kNotFound, HasSubstr("nope")));
  EXPECT_THAT(c->GetTrack("ci-bad", 999999),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("999999")));
  // A valid query still works after all that.
  ASSERT_OK_AND_ASSIGN(std::vector<v1::TrackPoint> points, c->QueryAllPoints(Query("ci-bad")));
  EXPECT_FALSE(points.empty());
}

TEST_F(StorageIntegrationTest, OtherSitesStreamsAreRefused) {
  server::ServerOptions options = TestOptions();
  options.tokens = {{"token-a", "site-a"}, {"token-b", "site-b"}};
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s, StartWithDb(options));
  ASSERT_OK_AND_ASSIGN(auto a, Connect(*s, "token-a"));
  ASSERT_OK_AND_ASSIGN(auto b, Connect(*s, "token-b"));
  ASSERT_OK_AND_ASSIGN(auto anonymous, Connect(*s));
  client::ReplayOptions replay;
  replay.stream_id = "cam-a";
  replay.send_images = false;
  ASSERT_OK_AND_ASSIGN(client::ReplayResult r, client::ReplaySequence(*a, seq_, replay));
  ASSERT_OK(WaitClosedInStore(*s, "cam-a"));

  ASSERT_OK_AND_ASSIGN(std::vector<v1::TrackPoint> mine, a->QueryAllPoints(Query("cam-a")));
  EXPECT_EQ(mine.size(), r.rows.size());
  EXPECT_THAT(b->QueryTrajectories(Query("cam-a")),
              StatusIs(absl::StatusCode::kPermissionDenied, HasSubstr("cam-a")));
  EXPECT_THAT(b->GetTrack("cam-a", mine[0].track_id()),
              StatusIs(absl::StatusCode::kPermissionDenied, HasSubstr("cam-a")));
  EXPECT_THAT(b->TracksActiveAt("cam-a", 0),
              StatusIs(absl::StatusCode::kPermissionDenied, HasSubstr("cam-a")));
  EXPECT_THAT(anonymous->QueryTrajectories(Query("cam-a")),
              StatusIs(absl::StatusCode::kUnauthenticated, ::testing::_));
  // "All streams" is per site.
  ASSERT_OK_AND_ASSIGN(std::vector<v1::TrackPoint> all_b,
                       b->QueryAllPoints(v1::QueryTrajectoriesRequest()));
  EXPECT_TRUE(all_b.empty());
  ASSERT_OK_AND_ASSIGN(std::vector<v1::TrackPoint> all_a,
                       a->QueryAllPoints(v1::QueryTrajectoriesRequest()));
  EXPECT_EQ(all_a.size(), r.rows.size());
}

TEST_F(StorageIntegrationTest, WithoutDatabaseQueriesAreRefused) {
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<server::MoanaServer> s,
                       server::MoanaServer::Start(TestOptions()));
  EXPECT_EQ(s->store(), nullptr);
  ASSERT_OK_AND_ASSIGN(auto c, Connect(*s));
  client::ReplayOptions replay;
  replay.stream_id = "ci-nodb";
  replay.send_images = false;
  ASSERT_OK(client::ReplaySequence(*c, seq_, replay).status());  // tracking still works
  EXPECT_THAT(c->QueryTrajectories(Query("ci-nodb")),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("--db")));
  EXPECT_THAT(c->GetTrack("ci-nodb", 1),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("database")));
  EXPECT_THAT(c->TracksActiveAt("ci-nodb", 0),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("database")));
  EXPECT_THAT(c->GetGallery("ci-nodb", 1),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("database")));
  ASSERT_OK_AND_ASSIGN(v1::ServerStatus status, c->GetServerStatus());
  EXPECT_FALSE(status.has_store());
  EXPECT_FALSE(std::filesystem::exists(db_path_));
}

TEST_F(StorageIntegrationTest, BadDatabasePathFailsTheStart) {
  server::ServerOptions options = TestOptions();
  options.db_path = absl::StrCat(TestDir("storage"), "/no/such/folder/x.db");
  absl::StatusOr<std::unique_ptr<server::MoanaServer>> s = server::MoanaServer::Start(options);
  ASSERT_FALSE(s.ok());
  EXPECT_THAT(std::string(s.status().message()), HasSubstr("no/such/folder"));
}

// --db-max-queue-mb, as the server's own flags parse it, is the store's
// write-queue limit (status and metrics show it).
TEST_F(StorageIntegrationTest, TheQueueLimitFlagReachesTheStore) {
  const char* argv[] = {"--db-max-queue-mb", "3"};
  common::Args args;
  ASSERT_OK(args.Parse(static_cast<int>(std::size(argv)), argv, {}));
  server::ServerOptions options = TestOptions();
  ASSERT_OK(server::ApplyServerFlags(args, &options));
  ASSERT_OK_AND_ASSIGN(auto s, StartWithDb(options));
  ASSERT_OK_AND_ASSIGN(auto c, Connect(*s));
  ASSERT_OK_AND_ASSIGN(v1::ServerStatus status, c->GetServerStatus());
  ASSERT_TRUE(status.has_store());
  EXPECT_EQ(status.store().max_queued_bytes(), int64_t{3} << 20);
  ASSERT_OK_AND_ASSIGN(std::string metrics, c->GetMetrics());
  EXPECT_THAT(metrics, HasSubstr("moana_store_queued_bytes_limit 3145728\n"));
  s->Shutdown();
  // And the default when the flag is not given.
  ASSERT_OK_AND_ASSIGN(s, StartWithDb());
  ASSERT_OK_AND_ASSIGN(c, Connect(*s));
  ASSERT_OK_AND_ASSIGN(status, c->GetServerStatus());
  EXPECT_EQ(status.store().max_queued_bytes(), int64_t{256} << 20);
}

TEST_F(StorageIntegrationTest, ConfigFileSetsTheDatabase) {
  server::ServerOptions options;
  ASSERT_OK(server::ApplyConfigText("db_path = /var/lib/moana/lobby.db\n", "site.conf", &options));
  EXPECT_EQ(options.db_path, "/var/lib/moana/lobby.db");
}

// The sink never drops a refused write silently: it counts it, and the
// server's errors counter sees its code.
TEST(SqliteResultSinkTest, RefusedWritesAreCounted) {
  storage::SqliteTrackStoreOptions so;
  so.path = ":memory:";
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<storage::SqliteTrackStore> db,
                       storage::SqliteTrackStore::Open(so));
  std::shared_ptr<storage::TrackStore> store = std::move(db);
  server::Metrics metrics;
  server::SqliteResultSink sink(store, &metrics);

  server::StreamRecord stream;
  stream.stream_id = "cam";
  stream.site = "lobby";
  stream.frame_rate_hz = 10;
  stream.options = core::TrackerOptions::Tuned();
  stream.options.frame_rate_hz = 10;
  stream.opened_unix_us = 1;
  sink.OnStreamOpened(stream);
  server::StepRecord step;
  step.stream_id = "cam";
  step.frame_index = 1;
  core::TrackPoint p;
  p.track_id = 7;
  p.frame_index = 1;
  p.timestamp_s = 0.1;
  p.box = {1, 2, 3, 4};
  step.result.points = {p};
  step.result.events = {{core::TrackEventType::kConfirmed, 7, 1, 0.1, {}}};
  sink.OnStep(step);
  ASSERT_OK(sink.Flush());
  EXPECT_EQ(sink.write_errors(), 0);
  ASSERT_OK_AND_ASSIGN(storage::TrackInfo track, store->GetTrack("cam", 7));
  EXPECT_EQ(track.state, storage::TrackState::kActive);
  ASSERT_OK_AND_ASSIGN(storage::StreamInfo info, store->GetStream("cam"));
  EXPECT_THAT(info.options, HasSubstr("frame_rate_hz=10"));
  EXPECT_THAT(info.options, HasSubstr("occlusion_policy="));

  ASSERT_OK(store->Close(absl::Now() + absl::Seconds(5)));
  step.frame_index = 2;
  step.result.events.clear();
  sink.OnStep(step);  // refused: the store is closed
  EXPECT_EQ(sink.write_errors(), 1);
  EXPECT_EQ(sink.dropped_points(), 1);
  EXPECT_EQ(metrics.errors_total(absl::StatusCode::kUnavailable), 1);

  // A stream whose open was refused is opened again before its next write
  // (refused again here: both counted, the step's point dropped).
  server::SqliteResultSink late(store, &metrics);
  stream.stream_id = "cam-2";
  late.OnStreamOpened(stream);
  EXPECT_EQ(late.write_errors(), 1);
  step.stream_id = "cam-2";
  late.OnStep(step);
  EXPECT_EQ(late.write_errors(), 2);
  EXPECT_EQ(late.dropped_points(), 1);
  EXPECT_EQ(metrics.errors_total(absl::StatusCode::kUnavailable), 3);
}

}  // namespace
}  // namespace moana::testing
