#include "storage/sqlite_track_store.h"

#include <sqlite3.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <set>
#include <thread>
#include <tuple>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "storage/sqlite_schema.h"
#include "tests/testing/status_matchers.h"

namespace moana::storage {
namespace {

using ::moana::testing::IsOk;
using ::moana::testing::StatusIs;
using ::testing::AllOf;
using ::testing::ElementsAre;
using ::testing::Ge;
using ::testing::Le;
using ::testing::HasSubstr;
using ::testing::SizeIs;

constexpr int64_t kT0 = 1'700'000'000'000'000;  // an epoch time in microseconds
absl::Time Deadline() { return absl::Now() + absl::Seconds(30); }

std::string TempDir() {
  std::filesystem::path dir = std::filesystem::path(MOANA_TEST_TMPDIR) /
                              absl::StrCat("storage_", getpid(), "_",
                                           ::testing::UnitTest::GetInstance()
                                               ->current_test_info()
                                               ->name());
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir.string();
}

StreamInfo Stream(const std::string& id, const std::string& site = "site-a") {
  StreamInfo s;
  s.stream_id = id;
  s.site = site;
  s.camera_id = id + "-cam";
  s.calibration = "tsai 1 2 3";
  s.options = std::string("\x01\x00\x02", 3);
  s.frame_rate_hz = 10;
  s.image_width = 768;
  s.image_height = 576;
  s.opened_at_us = kT0;
  return s;
}

PointRecord Point(int64_t track, int64_t ts_us, double x = 0, double y = 0,
                  bool interpolated = false) {
  PointRecord p;
  p.track_id = track;
  p.timestamp_us = ts_us;
  p.frame_index = (ts_us - kT0) / 100'000;
  p.box = {10.0 + track, 20, 30, 60};
  p.ground_x_m = x;
  p.ground_y_m = y;
  p.confidence = 0.5;
  p.interpolated = interpolated;
  return p;
}

std::unique_ptr<SqliteTrackStore> OpenOrDie(SqliteTrackStoreOptions options) {
  auto store = SqliteTrackStore::Open(options);
  EXPECT_THAT(store, IsOk());
  return store.ok() ? std::move(*store) : nullptr;
}

std::vector<StoredPoint> QueryAll(TrackStore& store, PointQuery q, int* pages = nullptr) {
  std::vector<StoredPoint> all;
  int n = 0;
  do {
    absl::StatusOr<PointPage> page = store.QueryPoints(q);
    EXPECT_THAT(page, IsOk());
    if (!page.ok()) break;
    EXPECT_LE(static_cast<int>(page->points.size()), q.page_size);
    all.insert(all.end(), page->points.begin(), page->points.end());
    q.page_token = page->next_page_token;
    ++n;
  } while (!q.page_token.empty());
  if (pages != nullptr) *pages = n;
  return all;
}

using Key = std::tuple<int64_t, std::string, int64_t>;

class SqliteTrackStoreTest : public ::testing::TestWithParam<bool> {
 protected:
  // Param: true = temp file, false = ":memory:".
  SqliteTrackStoreOptions Options() {
    SqliteTrackStoreOptions o;
    o.path = GetParam() ? TempDir() + "/tracks.db" : ":memory:";
    o.batch_max_delay = absl::Milliseconds(5);
    return o;
  }
};

TEST_P(SqliteTrackStoreTest, RoundTripsStreamsPointsAndMarksInterpolated) {
  auto store = OpenOrDie(Options());
  ASSERT_NE(store, nullptr);
  ASSERT_OK(store->OpenStream(Stream("cam-1")).status());
  std::vector<PointRecord> points = {Point(1, kT0, 1.5, 2.5), Point(2, kT0, 3, 4),
                                     Point(1, kT0 + 100'000, 1.6, 2.6, /*interpolated=*/true)};
  ASSERT_OK_AND_ASSIGN(Ticket t, store->AppendPoints("cam-1", points));
  ASSERT_OK(store->WaitDurable(t, Deadline()));
  EXPECT_GE(store->durable_through(), t);
  ASSERT_OK_AND_ASSIGN(int64_t frame, store->DurableFrameIndex("cam-1"));
  EXPECT_EQ(frame, 1);

  ASSERT_OK_AND_ASSIGN(StreamInfo info, store->GetStream("cam-1"));
  EXPECT_EQ(info.site, "site-a");
  EXPECT_EQ(info.calibration, "tsai 1 2 3");
  EXPECT_EQ(info.options, std::string("\x01\x00\x02", 3));
  EXPECT_EQ(info.image_width, 768);
  EXPECT_FALSE(info.closed_at_us.has_value());

  PointQuery q;
  q.stream_ids = {"cam-1"};
  std::vector<StoredPoint> got = QueryAll(*store, q);
  ASSERT_THAT(got, SizeIs(3));
  EXPECT_EQ(got[0].point.track_id, 1);
  EXPECT_EQ(got[1].point.track_id, 2);
  EXPECT_EQ(got[2].point.timestamp_us, kT0 + 100'000);
  EXPECT_TRUE(got[2].point.interpolated);
  EXPECT_FALSE(got[0].point.interpolated);
  EXPECT_EQ(got[0].stream_id, "cam-1");
  EXPECT_EQ(got[0].point.box, points[0].box);
  EXPECT_DOUBLE_EQ(got[0].point.ground_x_m, 1.5);
  EXPECT_DOUBLE_EQ(got[0].point.ground_y_m, 2.5);

  ASSERT_OK_AND_ASSIGN(TrackInfo track, store->GetTrack("cam-1", 1));
  EXPECT_EQ(track.first_seen_us, kT0);
  EXPECT_EQ(track.last_seen_us, kT0 + 100'000);
  EXPECT_EQ(track.length, 2);
  EXPECT_EQ(track.state, TrackState::kActive);

  ASSERT_OK(store->CloseStream("cam-1", kT0 + 5).status());
  ASSERT_OK(store->Flush(Deadline()));
  ASSERT_OK_AND_ASSIGN(info, store->GetStream("cam-1"));
  EXPECT_EQ(info.closed_at_us, kT0 + 5);
  EXPECT_OK(store->Close(Deadline()));
}

TEST_P(SqliteTrackStoreTest, PagesInOrderWithoutDuplicatesOrGapsAcrossStreams) {
  auto store = OpenOrDie(Options());
  ASSERT_NE(store, nullptr);
  ASSERT_OK(store->OpenStream(Stream("a")).status());
  ASSERT_OK(store->OpenStream(Stream("b")).status());
  ASSERT_OK(store->OpenStream(Stream("other", "site-b")).status());
  std::set<Key> expected;
  for (int f = 0; f < 50; ++f) {
    std::vector<PointRecord> pa, pb;
    for (int tr = 1; tr <= 7; ++tr) {
      pa.push_back(Point(tr, kT0 + f * 1000));
      expected.insert({kT0 + f * 1000, "a", tr});
      if (tr % 2 == 0) {
        pb.push_back(Point(tr, kT0 + f * 1000));
        expected.insert({kT0 + f * 1000, "b", tr});
      }
    }
    ASSERT_OK(store->AppendPoints("a", pa).status());
    ASSERT_OK(store->AppendPoints("b", pb).status());
    ASSERT_OK(store->AppendPoints("other", pb).status());
  }
  ASSERT_OK(store->Flush(Deadline()));

  for (int page_size : {1, 7, 13, 1000}) {
    PointQuery q;
    q.site = "site-a";
    q.page_size = page_size;
    int pages = 0;
    std::vector<StoredPoint> got = QueryAll(*store, q, &pages);
    std::vector<Key> keys;
    for (const StoredPoint& p : got) keys.emplace_back(p.point.timestamp_us, p.stream_id,
                                                       p.point.track_id);
    // Ordered by (time, stream in creation order, track): "a" before "b".
    EXPECT_TRUE(std::is_sorted(keys.begin(), keys.end())) << "page_size " << page_size;
    std::set<Key> unique(keys.begin(), keys.end());
    EXPECT_EQ(unique.size(), keys.size()) << "duplicates at page_size " << page_size;
    EXPECT_EQ(unique, expected) << "page_size " << page_size;
    EXPECT_EQ(pages, (static_cast<int>(expected.size()) + page_size - 1) / page_size);
  }
  // Explicit stream list gives the same as the site.
  PointQuery q;
  q.stream_ids = {"b", "a"};
  q.page_size = 10;
  EXPECT_THAT(QueryAll(*store, q), SizeIs(expected.size()));
}

TEST_P(SqliteTrackStoreTest, FiltersByTimeWindowTrackAndRegion) {
  auto store = OpenOrDie(Options());
  ASSERT_NE(store, nullptr);
  ASSERT_OK(store->OpenStream(Stream("s")).status());
  // A 10 x 10 grid of tracks at integer positions, 20 time steps.
  for (int f = 0; f < 20; ++f) {
    std::vector<PointRecord> pts;
    for (int i = 0; i < 100; ++i) pts.push_back(Point(i + 1, kT0 + f * 1000, i % 10, i / 10));
    ASSERT_OK(store->AppendPoints("s", pts).status());
  }
  ASSERT_OK(store->Flush(Deadline()));
  PointQuery q;
  q.stream_ids = {"s"};
  q.start_us = kT0 + 5000;
  q.end_us = kT0 + 8000;  // steps 5, 6, 7
  q.page_size = 33;
  std::vector<StoredPoint> window = QueryAll(*store, q);
  ASSERT_THAT(window, SizeIs(300));
  for (const StoredPoint& p : window) {
    EXPECT_GE(p.point.timestamp_us, kT0 + 5000);
    EXPECT_LT(p.point.timestamp_us, kT0 + 8000);
  }

  PointQuery rect = q;
  rect.rect = GroundRect{1.5, 2.5, 3.5, 4.5};  // x in {2, 3}, y in {3, 4}
  std::vector<StoredPoint> in_rect = QueryAll(*store, rect);
  ASSERT_THAT(in_rect, SizeIs(3 * 4));
  for (const StoredPoint& p : in_rect) {
    EXPECT_TRUE(p.point.ground_x_m == 2 || p.point.ground_x_m == 3);
    EXPECT_TRUE(p.point.ground_y_m == 3 || p.point.ground_y_m == 4);
  }

  // A triangle (0,0)-(9.5,0)-(0,9.5): cells with x + y < 9.5, 55 of them.
  PointQuery tri = q;
  tri.polygon = {{-0.5, -0.5}, {9.7, -0.5}, {-0.5, 9.7}};
  std::vector<StoredPoint> in_tri = QueryAll(*store, tri);
  EXPECT_THAT(in_tri, SizeIs(3 * 55));
  for (const StoredPoint& p : in_tri) EXPECT_LE(p.point.ground_x_m + p.point.ground_y_m, 9);

  PointQuery one = q;
  one.track_id = 42;
  std::vector<StoredPoint> track = QueryAll(*store, one);
  ASSERT_THAT(track, SizeIs(3));
  for (const StoredPoint& p : track) EXPECT_EQ(p.point.track_id, 42);

  ASSERT_OK_AND_ASSIGN(std::vector<PointRecord> whole, store->GetTrackPoints("s", 42));
  ASSERT_THAT(whole, SizeIs(20));
  for (size_t i = 1; i < whole.size(); ++i) {
    EXPECT_LT(whole[i - 1].timestamp_us, whole[i].timestamp_us);
  }
  EXPECT_THAT(store->GetTrackPoints("s", 4242), StatusIs(absl::StatusCode::kNotFound, HasSubstr("4242")));
}

TEST_P(SqliteTrackStoreTest, RejectsBadQueriesAndTokens) {
  auto store = OpenOrDie(Options());
  ASSERT_NE(store, nullptr);
  ASSERT_OK(store->OpenStream(Stream("s")).status());
  ASSERT_OK(store->AppendPoints("s", {Point(1, kT0), Point(2, kT0)}).status());
  ASSERT_OK(store->Flush(Deadline()));
  PointQuery q;
  q.stream_ids = {"s"};
  q.page_size = 1;
  ASSERT_OK_AND_ASSIGN(PointPage first, store->QueryPoints(q));
  ASSERT_FALSE(first.next_page_token.empty());

  PointQuery other = q;
  other.track_id = 1;
  other.page_token = first.next_page_token;
  EXPECT_THAT(store->QueryPoints(other),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("page_token")));
  PointQuery junk = q;
  junk.page_token = "garbage!";
  EXPECT_THAT(store->QueryPoints(junk),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("page_token")));
  PointQuery bad = q;
  bad.page_size = 0;
  EXPECT_THAT(store->QueryPoints(bad),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("page_size")));
  bad = q;
  bad.polygon = {{0, 0}, {1, 1}};
  EXPECT_THAT(store->QueryPoints(bad),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("polygon")));
  bad = q;
  bad.stream_ids = {"nope"};
  EXPECT_THAT(store->QueryPoints(bad), StatusIs(absl::StatusCode::kNotFound, HasSubstr("nope")));

  // Bad writes.
  EXPECT_THAT(store->AppendPoints("nope", {Point(1, kT0)}),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("nope")));
  PointRecord nan = Point(1, kT0);
  nan.ground_x_m = std::nan("");
  EXPECT_THAT(store->AppendPoints("s", {Point(1, kT0), nan}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("points[1].ground_x_m")));
  EXPECT_THAT(store->AppendPoints("s", {Point(0, kT0)}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("track_id")));
  EXPECT_THAT(store->WaitDurable(99999, Deadline()),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("99999")));
}

TEST_P(SqliteTrackStoreTest, TracksStatesGalleriesAndSnapshots) {
  auto store = OpenOrDie(Options());
  ASSERT_NE(store, nullptr);
  ASSERT_OK(store->OpenStream(Stream("s")).status());
  ASSERT_OK(store->AppendPoints("s", {Point(1, kT0), Point(2, kT0 + 10)}).status());
  ASSERT_OK(store->AppendPoints("s", {Point(1, kT0 + 20), Point(3, kT0 + 30)}).status());
  ASSERT_OK(store->UpdateTrackState("s", 2, TrackState::kLost, kT0 + 15).status());
  ASSERT_OK(store->UpdateTrackState("s", 9, TrackState::kDeleted, kT0 + 40).status());
  ASSERT_OK(store->PutGallery("s", {1, kT0 + 5, 3, "model-a"}).status());
  ASSERT_OK(store->PutGallery("s", {1, kT0 + 2, 3, "model-b"}).status());
  ASSERT_OK(store->PutSnapshot("s", {100, kT0, "snap-100"}).status());
  ASSERT_OK(store->PutSnapshot("s", {250, kT0 + 1, "snap-250"}).status());
  ASSERT_OK(store->PutSnapshot("s", {200, kT0 + 2, "snap-200-late"}).status());
  ASSERT_OK(store->Flush(Deadline()));

  ASSERT_OK_AND_ASSIGN(std::vector<TrackInfo> at, store->TracksActiveAt("s", kT0 + 10));
  std::vector<int64_t> ids;
  for (const TrackInfo& t : at) ids.push_back(t.track_id);
  EXPECT_THAT(ids, ElementsAre(1, 2));
  ASSERT_OK_AND_ASSIGN(TrackInfo t2, store->GetTrack("s", 2));
  EXPECT_EQ(t2.state, TrackState::kLost);
  EXPECT_EQ(t2.last_seen_us, kT0 + 10);
  ASSERT_OK_AND_ASSIGN(TrackInfo t9, store->GetTrack("s", 9));
  EXPECT_EQ(t9.state, TrackState::kDeleted);
  EXPECT_EQ(t9.length, 0);

  ASSERT_OK_AND_ASSIGN(std::vector<GalleryEntry> gallery, store->GetGallery("s", 1));
  ASSERT_THAT(gallery, SizeIs(2));
  EXPECT_EQ(gallery[0].model, "model-b");  // oldest first
  EXPECT_EQ(gallery[1].model, "model-a");
  EXPECT_EQ(gallery[1].format_version, 3);
  ASSERT_OK_AND_ASSIGN(std::vector<GalleryEntry> none, store->GetGallery("s", 2));
  EXPECT_THAT(none, SizeIs(0));

  ASSERT_OK_AND_ASSIGN(SnapshotRecord snap, store->LatestSnapshot("s"));
  EXPECT_EQ(snap.last_frame_index, 250);
  EXPECT_EQ(snap.blob, "snap-250");

  ASSERT_OK(store->OpenStream(Stream("t", "site-b")).status());
  ASSERT_OK(store->Flush(Deadline()));
  EXPECT_THAT(store->LatestSnapshot("t"), StatusIs(absl::StatusCode::kNotFound, HasSubstr("t")));
  ASSERT_OK_AND_ASSIGN(std::vector<StreamInfo> all, store->ListStreams(""));
  EXPECT_THAT(all, SizeIs(2));
  ASSERT_OK_AND_ASSIGN(std::vector<StreamInfo> b, store->ListStreams("site-b"));
  ASSERT_THAT(b, SizeIs(1));
  EXPECT_EQ(b[0].stream_id, "t");
}

TEST_P(SqliteTrackStoreTest, PointsWrittenAgainReplaceAndTheLengthCountsStoredPoints) {
  // After a crash the frames past the last snapshot are processed and their
  // points written again, in other batches: the length must stay the count
  // of stored points, however often that happens.
  auto store = OpenOrDie(Options());
  ASSERT_NE(store, nullptr);
  ASSERT_OK(store->OpenStream(Stream("s")).status());
  ASSERT_OK(store->AppendPoints("s", {Point(1, kT0), Point(1, kT0 + 10), Point(1, kT0 + 20)})
                .status());
  ASSERT_OK(store->Flush(Deadline()));
  for (int again = 0; again < 3; ++again) {
    PointRecord moved = Point(1, kT0 + 20, /*x=*/7.5);
    ASSERT_OK(store->AppendPoints("s", {Point(1, kT0 + 10), moved}).status());
    ASSERT_OK(store->Flush(Deadline()));
  }
  ASSERT_OK(store->AppendPoints("s", {Point(1, kT0 + 30)}).status());
  ASSERT_OK(store->Flush(Deadline()));
  ASSERT_OK_AND_ASSIGN(TrackInfo t, store->GetTrack("s", 1));
  EXPECT_EQ(t.length, 4);
  EXPECT_EQ(t.first_seen_us, kT0);
  EXPECT_EQ(t.last_seen_us, kT0 + 30);
  PointQuery q;
  q.stream_ids = {"s"};
  q.page_size = 100;
  const std::vector<StoredPoint> all = QueryAll(*store, q);
  ASSERT_THAT(all, SizeIs(4));
  EXPECT_EQ(all[2].point.ground_x_m, 7.5) << "the later write replaced the point";
}

TEST_P(SqliteTrackStoreTest, RetentionDeletesOldRowsOnly) {
  SqliteTrackStoreOptions o = Options();
  o.retention = absl::Hours(1);
  o.retention_batch_rows = 7;  // many small transactions
  const absl::Time now = absl::FromUnixMicros(kT0) + absl::Hours(10);
  o.clock = [now] { return now; };
  auto store = OpenOrDie(o);
  ASSERT_NE(store, nullptr);
  ASSERT_OK(store->OpenStream(Stream("s")).status());
  const int64_t old_us = absl::ToUnixMicros(now - absl::Hours(2));
  const int64_t new_us = absl::ToUnixMicros(now - absl::Minutes(10));
  std::vector<PointRecord> old_pts, new_pts;
  for (int i = 1; i <= 50; ++i) {
    old_pts.push_back(Point(i, old_us + i));
    new_pts.push_back(Point(100 + i, new_us + i));
  }
  ASSERT_OK(store->AppendPoints("s", old_pts).status());
  ASSERT_OK(store->AppendPoints("s", new_pts).status());
  ASSERT_OK(store->PutGallery("s", {1, old_us, 1, "old"}).status());
  ASSERT_OK(store->PutGallery("s", {101, new_us, 1, "new"}).status());
  ASSERT_OK(store->Flush(Deadline()));

  ASSERT_OK_AND_ASSIGN(int64_t deleted, store->RunRetention(Deadline()));
  // Points, gallery entry, track summaries, their extents (two planes each)
  // and their region index rows (one bucket each).
  EXPECT_EQ(deleted, 50 + 1 + 50 + 2 * 50 + 50);
  PointQuery q;
  q.stream_ids = {"s"};
  std::vector<StoredPoint> left = QueryAll(*store, q);
  ASSERT_THAT(left, SizeIs(50));
  for (const StoredPoint& p : left) EXPECT_GT(p.point.track_id, 100);
  ASSERT_OK_AND_ASSIGN(std::vector<GalleryEntry> g1, store->GetGallery("s", 1));
  EXPECT_THAT(g1, SizeIs(0));
  ASSERT_OK_AND_ASSIGN(std::vector<GalleryEntry> g101, store->GetGallery("s", 101));
  EXPECT_THAT(g101, SizeIs(1));
  EXPECT_THAT(store->GetTrack("s", 1), StatusIs(absl::StatusCode::kNotFound, HasSubstr("1")));
  EXPECT_OK(store->GetTrack("s", 101).status());
  EXPECT_EQ(store->health().retention_deleted_rows, 251);
  ASSERT_OK_AND_ASSIGN(std::vector<TrackSummaryRecord> summaries, store->TrackSummaries("s"));
  ASSERT_THAT(summaries, SizeIs(50));
  EXPECT_EQ(summaries.front().track_id, 101);
  // Inserts still work after a pass.
  ASSERT_OK(store->AppendPoints("s", {Point(7, new_us + 1000)}).status());
  EXPECT_OK(store->Flush(Deadline()));
}

TEST_P(SqliteTrackStoreTest, FullDatabaseIsReportedNotSilentlyLost) {
  SqliteTrackStoreOptions o = Options();
  o.max_page_count = 40;  // 40 x 4 KiB
  o.max_batch_attempts = 2;
  o.retry_backoff = absl::Milliseconds(1);
  auto store = OpenOrDie(o);
  ASSERT_NE(store, nullptr);
  ASSERT_OK(store->OpenStream(Stream("s")).status());
  ASSERT_OK(store->Flush(Deadline()));
  std::vector<PointRecord> pts;
  for (int i = 1; i <= 20000; ++i) pts.push_back(Point(i, kT0 + i));
  ASSERT_OK_AND_ASSIGN(Ticket t, store->AppendPoints("s", pts));
  absl::Status s = store->WaitDurable(t, Deadline());
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kResourceExhausted, HasSubstr(o.path)));
  EXPECT_THAT(store->Flush(Deadline()),
              StatusIs(absl::StatusCode::kResourceExhausted, HasSubstr("full")));
  StoreHealth h = store->health();
  EXPECT_THAT(h.last_error, StatusIs(absl::StatusCode::kResourceExhausted, HasSubstr(o.path)));
  EXPECT_EQ(h.failed_items, 1);
  EXPECT_EQ(h.failed_points, 20000);
  // The store keeps working for writes that fit.
  ASSERT_OK_AND_ASSIGN(Ticket small, store->AppendPoints("s", {Point(1, kT0)}));
  EXPECT_OK(store->WaitDurable(small, Deadline()));
  PointQuery q;
  q.stream_ids = {"s"};
  EXPECT_THAT(QueryAll(*store, q), SizeIs(1));
}

TEST_P(SqliteTrackStoreTest, GalleryKeepsTheNewestEntriesPerTrack) {
  SqliteTrackStoreOptions o = Options();
  ASSERT_EQ(o.max_gallery_entries_per_track, 3);  // the documented default
  auto store = OpenOrDie(o);
  ASSERT_NE(store, nullptr);
  ASSERT_OK(store->OpenStream(Stream("s")).status());
  // Track 1 lost 10 times, each loss storing its whole model (10 KB) again;
  // track 2 lost twice.
  const std::string big(10'000, 'x');
  for (int i = 0; i < 10; ++i) {
    ASSERT_OK(store->PutGallery("s", {1, kT0 + 100 * i, 1, absl::StrCat("m", i, big)}).status());
  }
  ASSERT_OK(store->PutGallery("s", {2, kT0 + 1, 1, "t2-a"}).status());
  ASSERT_OK(store->PutGallery("s", {2, kT0 + 2, 1, "t2-b"}).status());
  // A late entry older than the kept ones is not kept.
  ASSERT_OK(store->PutGallery("s", {1, kT0 + 50, 1, "late"}).status());
  ASSERT_OK(store->Flush(Deadline()));

  ASSERT_OK_AND_ASSIGN(std::vector<GalleryEntry> g1, store->GetGallery("s", 1));
  ASSERT_THAT(g1, SizeIs(3));
  size_t bytes = 0;
  for (const GalleryEntry& e : g1) bytes += e.model.size();
  EXPECT_LE(bytes, 3 * (big.size() + 2));
  EXPECT_EQ(g1[0].updated_at_us, kT0 + 700);  // oldest first
  EXPECT_EQ(g1[1].updated_at_us, kT0 + 800);
  EXPECT_EQ(g1[2].updated_at_us, kT0 + 900);
  EXPECT_EQ(g1[2].model, absl::StrCat("m9", big));  // the latest model is last
  ASSERT_OK_AND_ASSIGN(std::vector<GalleryEntry> g2, store->GetGallery("s", 2));
  ASSERT_THAT(g2, SizeIs(2));
  EXPECT_EQ(g2[1].model, "t2-b");

  SqliteTrackStoreOptions one = o;
  one.max_gallery_entries_per_track = 0;
  EXPECT_THAT(one.Validate(), StatusIs(absl::StatusCode::kInvalidArgument,
                                       HasSubstr("max_gallery_entries_per_track")));
}

TEST_P(SqliteTrackStoreTest, FullQueueReturnsResourceExhausted) {
  SqliteTrackStoreOptions o = Options();
  o.max_queue_items = 2;
  o.batch_max_delay = absl::Seconds(30);  // the writer holds its batch open
  o.batch_max_items = 1000;
  auto store = OpenOrDie(o);
  ASSERT_NE(store, nullptr);
  ASSERT_OK(store->OpenStream(Stream("s")).status());
  // The writer may have taken the first write already; fill until refused.
  absl::Status refused;
  for (int i = 0; i < 5 && refused.ok(); ++i) {
    refused = store->AppendPoints("s", {Point(1, kT0 + i)}).status();
  }
  EXPECT_THAT(refused, StatusIs(absl::StatusCode::kResourceExhausted, HasSubstr("queue is full")));
  EXPECT_GE(store->health().rejected_full, 1);
  EXPECT_OK(store->Flush(Deadline()));  // Flush does not wait for the batch timer
  EXPECT_OK(store->AppendPoints("s", {Point(1, kT0 + 99)}).status());
  EXPECT_OK(store->Close(Deadline()));
  EXPECT_THAT(store->AppendPoints("s", {Point(1, kT0 + 100)}),
              StatusIs(absl::StatusCode::kUnavailable, HasSubstr("closed")));
}

TEST_P(SqliteTrackStoreTest, QueueBytesBoundRefusesLargeWrites) {
  SqliteTrackStoreOptions o = Options();
  o.max_queue_bytes = 50'000;
  o.batch_max_delay = absl::Seconds(30);  // the writer holds its batch open
  o.batch_max_items = 1000;
  auto store = OpenOrDie(o);
  ASSERT_NE(store, nullptr);
  ASSERT_OK(store->OpenStream(Stream("s")).status());
  // 20 KB models, one per track: far below the item and point bounds, so
  // only the byte bound can refuse one.
  const std::string model(20'000, 'm');
  std::vector<int64_t> accepted;
  absl::Status refused;
  for (int64_t track = 1; track <= 10 && refused.ok(); ++track) {
    refused = store->PutGallery("s", {track, kT0 + track, 1, model}).status();
    if (refused.ok()) accepted.push_back(track);
  }
  EXPECT_THAT(refused, StatusIs(absl::StatusCode::kResourceExhausted,
                                AllOf(HasSubstr("queue is full"), HasSubstr("max_queue_bytes"))));
  EXPECT_THAT(accepted, SizeIs(AllOf(Ge(1), Le(3))));
  StoreHealth h = store->health();
  EXPECT_GE(h.rejected_full, 1);
  EXPECT_GT(h.queued_bytes, 0);
  EXPECT_LE(h.queued_bytes, o.max_queue_bytes);
  // Everything acknowledged is committed; the queue's bytes return to 0.
  ASSERT_OK(store->Flush(Deadline()));
  EXPECT_EQ(store->health().queued_bytes, 0);
  for (int64_t track : accepted) {
    ASSERT_OK_AND_ASSIGN(std::vector<GalleryEntry> g, store->GetGallery("s", track));
    ASSERT_THAT(g, SizeIs(1)) << track;
    EXPECT_EQ(g[0].model, model);
  }
  // There is room again.
  EXPECT_OK(store->PutGallery("s", {99, kT0, 1, model}).status());
  SqliteTrackStoreOptions bad = o;
  bad.max_queue_bytes = 0;
  EXPECT_THAT(bad.Validate(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("max_queue_bytes")));
}

TEST_P(SqliteTrackStoreTest, ConcurrentQueriesDuringInserts) {
  auto store = OpenOrDie(Options());
  ASSERT_NE(store, nullptr);
  ASSERT_OK(store->OpenStream(Stream("s")).status());
  ASSERT_OK(store->Flush(Deadline()));
  constexpr int kFrames = 400;
  std::atomic<bool> done{false};
  std::atomic<int> failures{0};
  std::vector<std::thread> readers;
  for (int r = 0; r < 3; ++r) {
    readers.emplace_back([&] {
      while (!done.load()) {
        PointQuery q;
        q.stream_ids = {"s"};
        q.page_size = 50;
        std::vector<Key> keys;
        do {
          absl::StatusOr<PointPage> page = store->QueryPoints(q);
          if (!page.ok()) {
            ++failures;
            return;
          }
          for (const StoredPoint& p : page->points) {
            keys.emplace_back(p.point.timestamp_us, p.stream_id, p.point.track_id);
          }
          q.page_token = page->next_page_token;
        } while (!q.page_token.empty());
        if (!std::is_sorted(keys.begin(), keys.end()) ||
            std::set<Key>(keys.begin(), keys.end()).size() != keys.size()) {
          ++failures;
        }
      }
    });
  }
  for (int f = 0; f < kFrames; ++f) {
    std::vector<PointRecord> pts;
    for (int tr = 1; tr <= 5; ++tr) pts.push_back(Point(tr, kT0 + f * 1000));
    ASSERT_OK(store->AppendPoints("s", pts).status());
  }
  ASSERT_OK(store->Flush(Deadline()));
  done = true;
  for (std::thread& t : readers) t.join();
  EXPECT_EQ(failures.load(), 0);
  PointQuery q;
  q.stream_ids = {"s"};
  EXPECT_THAT(QueryAll(*store, q), SizeIs(kFrames * 5));
}

// A track's extents as the test computes them from its points (in time
// order): what TrackSummaries must report.
TrackSummaryRecord ExpectedSummary(int64_t track, const std::vector<PointRecord>& points) {
  TrackSummaryRecord r;
  r.track_id = track;
  for (const PointRecord& p : points) {
    r.ground.Extend(p.timestamp_us, p.ground_x_m, p.ground_y_m);
    r.image.Extend(p.timestamp_us, p.box.foot_x(), p.box.foot_y());
    if (p.metric) {
      if (!r.metric.has_value()) r.metric.emplace();
      r.metric->Extend(p.timestamp_us, p.ground_x_m, p.ground_y_m);
    }
  }
  return r;
}

void ExpectSameExtent(const TrackExtent& a, const TrackExtent& b, const std::string& what) {
  EXPECT_EQ(a.point_count, b.point_count) << what;
  EXPECT_EQ(a.first_us, b.first_us) << what;
  EXPECT_EQ(a.last_us, b.last_us) << what;
  EXPECT_EQ(a.path_length, b.path_length) << what;
  EXPECT_EQ(a.first_x, b.first_x) << what;
  EXPECT_EQ(a.first_y, b.first_y) << what;
  EXPECT_EQ(a.last_x, b.last_x) << what;
  EXPECT_EQ(a.last_y, b.last_y) << what;
  EXPECT_EQ(a.min_x, b.min_x) << what;
  EXPECT_EQ(a.min_y, b.min_y) << what;
  EXPECT_EQ(a.max_x, b.max_x) << what;
  EXPECT_EQ(a.max_y, b.max_y) << what;
  EXPECT_EQ(a.max_speed, b.max_speed) << what;
}

void ExpectSameSummary(const TrackSummaryRecord& a, const TrackSummaryRecord& b) {
  const std::string what = absl::StrCat("track ", a.track_id);
  EXPECT_EQ(a.track_id, b.track_id);
  ExpectSameExtent(a.ground, b.ground, what + " ground");
  ExpectSameExtent(a.image, b.image, what + " image");
  ASSERT_EQ(a.metric.has_value(), b.metric.has_value()) << what;
  if (a.metric.has_value()) ExpectSameExtent(*a.metric, *b.metric, what + " metric");
}

// Tracks written as a crash-resumed stream writes them: in several
// batches, with points written again (moved), one out of time order, and a
// self-calibration's metric points from some point on.
void WriteAwkwardTracks(TrackStore& store) {
  ASSERT_OK(store.OpenStream(Stream("s")).status());
  for (int frame = 0; frame < 40; ++frame) {
    std::vector<PointRecord> pts;
    for (int64_t track = 1; track <= 3; ++track) {
      if (track == 3 && frame % 3 == 1) continue;  // a gap
      PointRecord p = Point(track, kT0 + frame * 100'000, frame * 0.3 * track, 5 - frame * 0.1);
      p.box = {100.0 + frame * track, 50.0 + frame, 20.0 + track, 40};
      p.metric = track == 2 && frame >= 25;
      pts.push_back(p);
    }
    ASSERT_OK(store.AppendPoints("s", pts).status());
    if (frame % 10 == 9) {
      ASSERT_OK(store.Flush(Deadline()));
    }
  }
  ASSERT_OK(store.Flush(Deadline()));
  // Resumed from frame 30: frames 30..34 written again, track 1 elsewhere.
  for (int frame = 30; frame < 35; ++frame) {
    PointRecord p = Point(1, kT0 + frame * 100'000, 100 + frame, 7);
    ASSERT_OK(store.AppendPoints("s", {p}).status());
  }
  // A late point of track 3 before its stored ones, and a track of one point.
  ASSERT_OK(store.AppendPoints("s", {Point(3, kT0 + 150'000, -4, -4), Point(4, kT0, 9, 9)})
                .status());
  ASSERT_OK(store.Flush(Deadline()));
}

TEST_P(SqliteTrackStoreTest, TrackSummariesMatchTheStoredPoints) {
  auto store = OpenOrDie(Options());
  ASSERT_NE(store, nullptr);
  WriteAwkwardTracks(*store);
  ASSERT_OK_AND_ASSIGN(std::vector<TrackSummaryRecord> got, store->TrackSummaries("s"));
  ASSERT_THAT(got, SizeIs(4));
  for (int64_t track = 1; track <= 4; ++track) {
    ASSERT_OK_AND_ASSIGN(std::vector<PointRecord> points, store->GetTrackPoints("s", track));
    ASSERT_OK_AND_ASSIGN(TrackInfo info, store->GetTrack("s", track));
    EXPECT_EQ(info.length, static_cast<int64_t>(points.size())) << "track " << track;
    ExpectSameSummary(got[track - 1], ExpectedSummary(track, points));
  }
  EXPECT_EQ(got[0].ground.point_count, 40);
  EXPECT_EQ(got[0].ground.last_x, 39 * 0.3);
  EXPECT_EQ(got[0].ground.max_x, 134);  // written again at frame 34
  EXPECT_FALSE(got[0].metric.has_value());
  ASSERT_TRUE(got[1].metric.has_value());
  EXPECT_EQ(got[1].metric->point_count, 15);
  EXPECT_EQ(got[1].metric->first_us, kT0 + 25 * 100'000);
  EXPECT_EQ(got[2].ground.min_x, -4);
  EXPECT_EQ(got[3].ground.point_count, 1);
  EXPECT_EQ(got[3].ground.path_length, 0);
  EXPECT_THAT(store->TrackSummaries("nope"), StatusIs(absl::StatusCode::kNotFound, HasSubstr("nope")));
}

// Retention deleting the older points of a track makes its summary again
// from the points left.
TEST_P(SqliteTrackStoreTest, RetentionSummarizesCutTracksAgain) {
  SqliteTrackStoreOptions o = Options();
  o.retention = absl::Hours(1);
  o.retention_batch_rows = 3;
  const absl::Time now = absl::FromUnixMicros(kT0) + absl::Hours(10);
  o.clock = [now] { return now; };
  auto store = OpenOrDie(o);
  ASSERT_NE(store, nullptr);
  ASSERT_OK(store->OpenStream(Stream("s")).status());
  const int64_t cutoff_us = absl::ToUnixMicros(now - absl::Hours(1));
  std::vector<PointRecord> pts;
  for (int64_t track = 1; track <= 5; ++track) {
    for (int i = -10; i < 10; ++i) {
      pts.push_back(Point(track, cutoff_us + i * 60'000'000, i * 1.5, track));
    }
  }
  ASSERT_OK(store->AppendPoints("s", pts).status());
  ASSERT_OK(store->Flush(Deadline()));
  ASSERT_OK(store->RunRetention(Deadline()).status());
  ASSERT_OK_AND_ASSIGN(std::vector<TrackSummaryRecord> got, store->TrackSummaries("s"));
  ASSERT_THAT(got, SizeIs(5));
  for (const TrackSummaryRecord& r : got) {
    ASSERT_OK_AND_ASSIGN(std::vector<PointRecord> left, store->GetTrackPoints("s", r.track_id));
    ASSERT_THAT(left, SizeIs(10));
    ExpectSameSummary(r, ExpectedSummary(r.track_id, left));
    EXPECT_EQ(r.ground.first_us, cutoff_us);
  }
}

// A batch that fails after the writer summarized some tracks (before a
// state change in the same batch) leaves no trace of them: the writer's
// cache of summaries is dropped with the transaction.
TEST_P(SqliteTrackStoreTest, ARolledBackBatchLeavesNoSummaryBehind) {
  SqliteTrackStoreOptions o = Options();
  o.max_page_count = 40;  // 40 x 4 KiB: the 20,000 points below do not fit
  o.max_batch_attempts = 1;  // (a retry would read the summary again)
  o.batch_max_points = 100'000;           // one batch for the three writes ...
  o.batch_max_delay = absl::Seconds(30);  // ... committed by the Flush
  auto store = OpenOrDie(o);
  ASSERT_NE(store, nullptr);
  ASSERT_OK(store->OpenStream(Stream("s")).status());
  ASSERT_OK(store->Flush(Deadline()));
  ASSERT_OK(store->AppendPoints("s", {Point(1, kT0, 0, 0), Point(1, kT0 + 10, 3, 4)}).status());
  ASSERT_OK(store->UpdateTrackState("s", 1, TrackState::kLost, kT0 + 10).status());
  std::vector<PointRecord> big;
  for (int i = 1; i <= 20000; ++i) big.push_back(Point(2, kT0 + 100 + i));
  ASSERT_OK(store->AppendPoints("s", big).status());
  EXPECT_THAT(store->Flush(Deadline()), StatusIs(absl::StatusCode::kResourceExhausted, ::testing::_));

  ASSERT_OK(store->AppendPoints("s", {Point(1, kT0 + 20, 6, 8)}).status());
  ASSERT_OK(store->Flush(Deadline()));
  ASSERT_OK_AND_ASSIGN(std::vector<TrackSummaryRecord> got, store->TrackSummaries("s"));
  ASSERT_THAT(got, SizeIs(1));
  ASSERT_OK_AND_ASSIGN(std::vector<PointRecord> points, store->GetTrackPoints("s", 1));
  ASSERT_THAT(points, SizeIs(1));
  ExpectSameSummary(got[0], ExpectedSummary(1, points));
}

// A query running past query_time_limit is interrupted with
// DEADLINE_EXCEEDED naming the limit, and the next one runs normally. The
// limit's clock is the test's: each reading advances it by `step_us`, so the
// first progress-handler call after the limit stops the query whatever
// the machine's speed.
TEST_P(SqliteTrackStoreTest, QueryPastTheTimeLimitIsStoppedAndTheNextOneRuns) {
  std::atomic<int64_t> now_us{0};
  std::atomic<int64_t> step_us{0};
  SqliteTrackStoreOptions o = Options();
  o.query_time_limit = absl::Seconds(2);
  o.query_time_limit_name = "--test-limit";
  o.query_clock = [&] { return absl::FromUnixMicros(now_us.fetch_add(step_us.load())); };
  auto store = OpenOrDie(o);
  ASSERT_NE(store, nullptr);
  ASSERT_OK(store->OpenStream(Stream("s")).status());
  std::vector<PointRecord> points;
  for (int i = 0; i < 5000; ++i) points.push_back(Point(1 + i % 7, kT0 + i * 1000, i, -i));
  ASSERT_OK(store->AppendPoints("s", points).status());
  ASSERT_OK(store->Flush(Deadline()));
  PointQuery q;
  q.stream_ids = {"s"};
  q.page_size = 10000;
  ASSERT_OK_AND_ASSIGN(PointPage page, store->QueryPoints(q));
  EXPECT_EQ(page.points.size(), 5000u);

  step_us = 10'000'000;  // every look at the clock: 10 s later
  EXPECT_THAT(store->QueryPoints(q),
              StatusIs(absl::StatusCode::kDeadlineExceeded,
                       ::testing::AllOf(HasSubstr("time limit of 2s"), HasSubstr("--test-limit"))));
  EXPECT_THAT(store->GetTrackPoints("s", 3), StatusIs(absl::StatusCode::kDeadlineExceeded, ::testing::_));
  // The writer is not limited: it still commits.
  ASSERT_OK(store->AppendPoints("s", {Point(9, kT0 + 10'000'000)}).status());
  ASSERT_OK(store->Flush(Deadline()));

  step_us = 0;
  ASSERT_OK_AND_ASSIGN(page, store->QueryPoints(q));
  EXPECT_EQ(page.points.size(), 5001u);
  ASSERT_OK_AND_ASSIGN(std::vector<PointRecord> track, store->GetTrackPoints("s", 3));
  EXPECT_THAT(track, SizeIs(714));
  EXPECT_OK(store->GetTrack("s", 9).status());
}

// Random walks of six tracks on two streams over 20 minutes, one point per
// 2 s, written 30 frames per call; then track 3 of "a" has frames 100..119
// written again 100 m away (a resume that tracked differently), so that the
// region index's boxes of those buckets must grow.
void WriteWalks(TrackStore& store) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> step(-1.5, 1.5);
  for (const char* id : {"a", "b"}) {
    ASSERT_OK(store.OpenStream(Stream(id)).status());
    double x[6], y[6];
    for (int t = 0; t < 6; ++t) x[t] = y[t] = 5 * t;
    std::vector<PointRecord> pts;
    for (int f = 0; f < 600; ++f) {
      for (int t = 0; t < 6; ++t) {
        x[t] = std::clamp(x[t] + step(rng), -5.0, 45.0);
        y[t] = std::clamp(y[t] + step(rng), -5.0, 45.0);
        pts.push_back(Point(t + 1, kT0 + f * 2'000'000, x[t], y[t]));
      }
      if (pts.size() == 6 * 30) {
        ASSERT_OK(store.AppendPoints(id, pts).status());
        pts.clear();
      }
    }
  }
  // In a batch of their own, so that the writer extends the stored rows.
  ASSERT_OK(store.Flush(Deadline()));
  std::vector<PointRecord> again;
  for (int f = 100; f < 120; ++f) again.push_back(Point(3, kT0 + f * 2'000'000, 120 + f, 130));
  ASSERT_OK(store.AppendPoints("a", again).status());
  ASSERT_OK(store.Flush(Deadline()));
}

// The points of `all` (in store order) inside q's rect and triangle.
std::vector<StoredPoint> Inside(const std::vector<StoredPoint>& all, const PointQuery& q,
                                double tri_x, double tri_y, double tri_size) {
  std::vector<StoredPoint> out;
  for (const StoredPoint& p : all) {
    const double x = p.point.ground_x_m, y = p.point.ground_y_m;
    if (q.rect && (x < q.rect->min_x_m || x > q.rect->max_x_m || y < q.rect->min_y_m ||
                   y > q.rect->max_y_m)) {
      continue;
    }
    if (!q.polygon.empty() && !(x > tri_x && y > tri_y && (x - tri_x) + (y - tri_y) < tri_size)) {
      continue;
    }
    out.push_back(p);
  }
  return out;
}

std::vector<std::tuple<std::string, int64_t, int64_t, double, double>> Keys(
    const std::vector<StoredPoint>& points) {
  std::vector<std::tuple<std::string, int64_t, int64_t, double, double>> keys;
  for (const StoredPoint& p : points) {
    keys.emplace_back(p.stream_id, p.point.timestamp_us, p.point.track_id, p.point.ground_x_m,
                      p.point.ground_y_m);
  }
  return keys;
}

// Region queries read only the time spans the R*Tree index gives: their
// answers equal a brute-force filter of the whole window, in the same order,
// for random regions, windows, tracks, page sizes and stream sets.
void ExpectRegionQueriesMatchBruteForce(TrackStore& store, uint32_t seed, int queries) {
  std::mt19937 rng(seed);
  auto uniform = [&](double lo, double hi) {
    return std::uniform_real_distribution<double>(lo, hi)(rng);
  };
  int nonempty = 0;
  for (int i = 0; i < queries; ++i) {
    PointQuery q;
    if (i % 3 == 0) {
      q.stream_ids = {"a"};
    } else if (i % 3 == 1) {
      q.stream_ids = {"b", "a"};
    } else {
      q.site = "site-a";
    }
    q.start_us = kT0 + static_cast<int64_t>(uniform(-60, 1100)) * 1'000'000;
    q.end_us = q.start_us + static_cast<int64_t>(uniform(1, 700) * 1e6);
    if (i % 4 == 1) q.track_id = 1 + static_cast<int64_t>(rng() % 6);
    q.page_size = std::vector<int32_t>{7, 100, 1000}[rng() % 3];
    const double x0 = uniform(-8, 45), y0 = uniform(-8, 45), size = uniform(0.5, 20);
    if (i % 5 == 2) {
      q.polygon = {{x0, y0}, {x0 + size, y0}, {x0, y0 + size}};
    } else {
      q.rect = GroundRect{x0, y0, x0 + size, y0 + uniform(0.5, 20)};
    }
    if (i == 0) {  // the points written again
      q.rect = GroundRect{200, 120, 260, 140};
      q.start_us = kT0;
      q.end_us = kT0 + 1'300'000'000;
    }
    PointQuery whole = q;
    whole.rect.reset();
    whole.polygon.clear();
    whole.page_size = 100000;
    const std::vector<StoredPoint> expected = Inside(QueryAll(store, whole), q, x0, y0, size);
    const std::vector<StoredPoint> got = QueryAll(store, q);
    EXPECT_EQ(Keys(got), Keys(expected)) << "query " << i;
    if (!expected.empty()) ++nonempty;
    if (i == 0) {
      EXPECT_THAT(got, SizeIs(20));
    }
  }
  EXPECT_GT(nonempty, queries / 3);  // the queries do find points
}

TEST_P(SqliteTrackStoreTest, RegionQueriesThroughTheIndexMatchABruteForceFilter) {
  auto store = OpenOrDie(Options());
  ASSERT_NE(store, nullptr);
  WriteWalks(*store);
  ExpectRegionQueriesMatchBruteForce(*store, 5, 60);
}

INSTANTIATE_TEST_SUITE_P(FileAndMemory, SqliteTrackStoreTest, ::testing::Bool(),
                         [](const ::testing::TestParamInfo<bool>& info) {
                           return info.param ? "File" : "Memory";
                         });

// ---------------------------------------------------------------------------
// File-only behaviour: persistence, schema checks, bad files.

class SqliteTrackStoreFileTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = TempDir(); }
  std::string dir_;
};

TEST_F(SqliteTrackStoreFileTest, DataSurvivesReopen) {
  SqliteTrackStoreOptions o;
  o.path = dir_ + "/tracks.db";
  {
    auto store = OpenOrDie(o);
    ASSERT_NE(store, nullptr);
    ASSERT_OK(store->OpenStream(Stream("s")).status());
    ASSERT_OK(store->AppendPoints("s", {Point(1, kT0), Point(2, kT0)}).status());
    ASSERT_OK(store->Close(Deadline()));  // Close commits what is queued
  }
  auto store = OpenOrDie(o);
  ASSERT_NE(store, nullptr);
  PointQuery q;
  q.stream_ids = {"s"};
  EXPECT_THAT(QueryAll(*store, q), SizeIs(2));
  // The reopened store knows the stream without OpenStream.
  EXPECT_OK(store->AppendPoints("s", {Point(3, kT0)}).status());
}

TEST_F(SqliteTrackStoreFileTest, CommittedDataSurvivesAProcessCrash) {
  SqliteTrackStoreOptions o;
  o.path = dir_ + "/crash.db";
  // The child commits two points and dies without closing anything.
  EXPECT_EXIT(
      {
        auto store = SqliteTrackStore::Open(o);
        if (!store.ok()) _exit(2);
        if (!(*store)->OpenStream(Stream("s")).ok()) _exit(3);
        auto t = (*store)->AppendPoints("s", {Point(1, kT0), Point(2, kT0)});
        if (!t.ok() || !(*store)->WaitDurable(*t, Deadline()).ok()) _exit(4);
        _exit(0);
      },
      ::testing::ExitedWithCode(0), "");
  EXPECT_TRUE(std::filesystem::exists(o.path + "-wal"));
  auto store = OpenOrDie(o);
  ASSERT_NE(store, nullptr);
  PointQuery q;
  q.stream_ids = {"s"};
  EXPECT_THAT(QueryAll(*store, q), SizeIs(2));
  ASSERT_OK_AND_ASSIGN(TrackInfo t1, store->GetTrack("s", 1));
  EXPECT_EQ(t1.length, 1);
}

void RawExec(const std::string& path, const std::string& sql) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  char* err = nullptr;
  EXPECT_EQ(sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &err), SQLITE_OK) << err;
  sqlite3_free(err);
  sqlite3_close(db);
}

TEST_F(SqliteTrackStoreFileTest, RefusesNewerSchemaVersion) {
  SqliteTrackStoreOptions o;
  o.path = dir_ + "/tracks.db";
  {
    auto store = OpenOrDie(o);
    ASSERT_NE(store, nullptr);
    ASSERT_OK(store->Close(Deadline()));
  }
  RawExec(o.path, absl::StrCat("PRAGMA user_version = ", kSchemaVersion + 1));
  EXPECT_THAT(SqliteTrackStore::Open(o),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       ::testing::AllOf(HasSubstr(o.path), HasSubstr("newer"),
                                        HasSubstr(absl::StrCat("version ", kSchemaVersion + 1)))));
}

TEST_F(SqliteTrackStoreFileTest, MigratesAVersionOneDatabaseAndStoresTheSelfCalibration) {
  SqliteTrackStoreOptions o;
  o.path = dir_ + "/v1.db";
  // A database as the version-1 build left it, with one stream.
  RawExec(o.path, absl::StrCat(
                      internal::Migrations()[0], "PRAGMA application_id = ", kApplicationId,
                      "; PRAGMA user_version = 1; INSERT INTO streams(stream_id, site, "
                      "camera_id, calibration, options, frame_rate_hz, image_width, "
                      "image_height, opened_at_us) VALUES('old', 's', 'c', '', '', 7, 768, "
                      "576, 1000);"));
  auto store = OpenOrDie(o);
  ASSERT_NE(store, nullptr);
  ASSERT_OK_AND_ASSIGN(StreamInfo old, store->GetStream("old"));
  EXPECT_EQ(old.image_width, 768);
  EXPECT_EQ(old.self_calibration, "");
  ASSERT_OK(store->PutSelfCalibration("old", "moana-self-calibration v1\nstate adopted\n").status());
  StreamInfo fresh = Stream("fresh");
  fresh.self_calibration = "collecting";
  ASSERT_OK(store->OpenStream(fresh).status());
  ASSERT_OK(store->Flush(Deadline()));
  ASSERT_OK_AND_ASSIGN(old, store->GetStream("old"));
  EXPECT_EQ(old.self_calibration, "moana-self-calibration v1\nstate adopted\n");
  ASSERT_OK_AND_ASSIGN(StreamInfo stored, store->GetStream("fresh"));
  EXPECT_EQ(stored.self_calibration, "collecting");
  // A later write replaces it; a re-open writes what the open carries.
  ASSERT_OK(store->PutSelfCalibration("fresh", "refused").status());
  ASSERT_OK(store->Flush(Deadline()));
  ASSERT_OK_AND_ASSIGN(stored, store->GetStream("fresh"));
  EXPECT_EQ(stored.self_calibration, "refused");
  EXPECT_THAT(store->PutSelfCalibration("nope", "x"),
              StatusIs(absl::StatusCode::kNotFound, ::testing::_));
  EXPECT_THAT(store->PutSelfCalibration("fresh", std::string((1 << 20) + 1, 'x')),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("self_calibration")));
  ASSERT_OK(store->Close(Deadline()));
}

// A version-2 database (points but no track_extents) is migrated: the
// summaries are filled from its points and equal what the writer keeps.
TEST_F(SqliteTrackStoreFileTest, MigratesAVersionTwoDatabaseAndFillsTheTrackSummaries) {
  SqliteTrackStoreOptions o;
  o.path = dir_ + "/v2.db";
  std::vector<TrackSummaryRecord> written;
  {
    auto store = OpenOrDie(o);
    ASSERT_NE(store, nullptr);
    WriteAwkwardTracks(*store);
    ASSERT_OK_AND_ASSIGN(written, store->TrackSummaries("s"));
    ASSERT_OK(store->Close(Deadline()));
  }
  // What the version-2 build left: the same tables without track_extents.
  RawExec(o.path, "DROP TABLE track_extents; DROP TABLE point_regions; PRAGMA user_version = 2;");
  auto store = OpenOrDie(o);
  ASSERT_NE(store, nullptr);
  ASSERT_OK_AND_ASSIGN(std::vector<TrackSummaryRecord> migrated, store->TrackSummaries("s"));
  ASSERT_EQ(migrated.size(), written.size());
  for (size_t i = 0; i < migrated.size(); ++i) ExpectSameSummary(migrated[i], written[i]);
  // And the writer goes on from the filled rows.
  ASSERT_OK(store->AppendPoints("s", {Point(4, kT0 + 1'000'000, 12, 13)}).status());
  ASSERT_OK(store->Flush(Deadline()));
  ASSERT_OK_AND_ASSIGN(std::vector<PointRecord> points, store->GetTrackPoints("s", 4));
  ASSERT_OK_AND_ASSIGN(migrated, store->TrackSummaries("s"));
  ExpectSameSummary(migrated[3], ExpectedSummary(4, points));
  EXPECT_EQ(migrated[3].ground.path_length, 5);  // (9, 9) to (12, 13)
}

int64_t RawCount(const std::string& path, const std::string& sql) {
  sqlite3* db = nullptr;
  int64_t n = -1;
  sqlite3_stmt* s = nullptr;
  if (sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr) == SQLITE_OK &&
      sqlite3_prepare_v2(db, sql.c_str(), -1, &s, nullptr) == SQLITE_OK &&
      sqlite3_step(s) == SQLITE_ROW) {
    n = sqlite3_column_int64(s, 0);
  }
  EXPECT_GE(n, 0) << sql << ": " << sqlite3_errmsg(db);
  sqlite3_finalize(s);
  sqlite3_close(db);
  return n;
}

// A version-3 database (no region index) is migrated: point_regions is
// filled with a row per (stream, track, 10 s bucket) of its points, region
// queries answer as a brute-force filter, the writer goes on adding to the
// index, and retention deletes from it.
TEST_F(SqliteTrackStoreFileTest, MigratesAVersionThreeDatabaseAndFillsTheRegionIndex) {
  SqliteTrackStoreOptions o;
  o.path = dir_ + "/v3.db";
  o.batch_max_delay = absl::Milliseconds(5);
  {
    auto store = OpenOrDie(o);
    ASSERT_NE(store, nullptr);
    WriteWalks(*store);
    ASSERT_OK(store->Close(Deadline()));
  }
  // What the version-3 build left: the same tables without point_regions.
  RawExec(o.path, "DROP TABLE point_regions; PRAGMA user_version = 3;");
  ASSERT_EQ(RawCount(o.path, "SELECT count(*) FROM sqlite_master WHERE name = 'point_regions'"), 0);
  o.retention = absl::Hours(1);
  const absl::Time now = absl::FromUnixMicros(kT0) + absl::Hours(1) + absl::Minutes(10);
  o.clock = [now] { return now; };
  auto store = OpenOrDie(o);
  ASSERT_NE(store, nullptr);
  EXPECT_EQ(RawCount(o.path, "PRAGMA user_version"), kSchemaVersion);
  const int64_t buckets = RawCount(
      o.path, "SELECT count(*) FROM (SELECT DISTINCT stream, track_id, ts_us / 10000000 FROM points)");
  EXPECT_GT(buckets, 2 * 6 * 100);  // 2 streams x 6 tracks x 120 buckets
  EXPECT_EQ(RawCount(o.path, "SELECT count(*) FROM point_regions"), buckets);
  ExpectRegionQueriesMatchBruteForce(*store, 6, 40);

  // New points far from the others are found through the index.
  std::vector<PointRecord> far;
  for (int f = 0; f < 20; ++f) far.push_back(Point(9, kT0 + 3'600'000'000 + f * 1'000'000, 500, 500));
  ASSERT_OK(store->AppendPoints("b", far).status());
  ASSERT_OK(store->Flush(Deadline()));
  PointQuery q;
  q.stream_ids = {"a", "b"};
  q.rect = GroundRect{499, 499, 501, 501};
  EXPECT_THAT(QueryAll(*store, q), SizeIs(20));

  // Retention (cutoff 10 min after kT0) deletes the rows whose last point
  // is older, and only those.
  const int64_t cutoff_us = kT0 + 10 * 60'000'000;
  const int64_t older = RawCount(
      o.path, absl::StrCat("SELECT count(*) FROM point_regions WHERE last_us < ", cutoff_us));
  EXPECT_GT(older, 0);
  const int64_t before = RawCount(o.path, "SELECT count(*) FROM point_regions");
  ASSERT_OK(store->RunRetention(Deadline()).status());
  EXPECT_EQ(RawCount(o.path, absl::StrCat("SELECT count(*) FROM point_regions WHERE last_us < ",
                                          cutoff_us)),
            0);
  EXPECT_EQ(RawCount(o.path, "SELECT count(*) FROM point_regions"), before - older);
  EXPECT_THAT(QueryAll(*store, q), SizeIs(20));
  ASSERT_OK(store->Close(Deadline()));
}

TEST_F(SqliteTrackStoreFileTest, RefusesForeignDatabases) {
  SqliteTrackStoreOptions o;
  o.path = dir_ + "/foreign.db";
  RawExec(o.path, "CREATE TABLE customers(id INTEGER, name TEXT); PRAGMA user_version = 7;");
  EXPECT_THAT(SqliteTrackStore::Open(o),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       ::testing::AllOf(HasSubstr(o.path), HasSubstr("not a moana"))));
  o.path = dir_ + "/foreign0.db";
  RawExec(o.path, "CREATE TABLE customers(id INTEGER);");
  EXPECT_THAT(SqliteTrackStore::Open(o),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("customers")));
}

TEST_F(SqliteTrackStoreFileTest, CorruptFileIsDataLossNamingThePath) {
  SqliteTrackStoreOptions o;
  o.path = dir_ + "/notes.db";
  {
    std::ofstream f(o.path);
    for (int i = 0; i < 200; ++i) f << "this is a text file, not a database\n";
  }
  EXPECT_THAT(SqliteTrackStore::Open(o),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr(o.path)));
}

TEST_F(SqliteTrackStoreFileTest, UnwritablePathIsAClearError) {
  SqliteTrackStoreOptions o;
  // /proc refuses new files even to root.
  o.path = "/proc/self/moana-tracks.db";
  absl::StatusOr<std::unique_ptr<SqliteTrackStore>> store = SqliteTrackStore::Open(o);
  EXPECT_FALSE(store.ok());
  EXPECT_THAT(store.status().message(), HasSubstr(o.path));
  o.path = dir_ + "/no/such/folder/tracks.db";
  EXPECT_THAT(SqliteTrackStore::Open(o),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr(o.path)));
}

TEST_F(SqliteTrackStoreFileTest, ReadOnlyFileIsPermissionDenied) {
  if (geteuid() == 0) {
    GTEST_SKIP() << "running as root: file permissions do not apply (the /proc case in "
                    "UnwritablePathIsAClearError covers an unwritable path)";
  }
  SqliteTrackStoreOptions o;
  o.path = dir_ + "/ro.db";
  {
    auto store = OpenOrDie(o);
    ASSERT_NE(store, nullptr);
    ASSERT_OK(store->Close(Deadline()));
  }
  std::filesystem::permissions(o.path, std::filesystem::perms::owner_read);
  EXPECT_THAT(SqliteTrackStore::Open(o),
              StatusIs(absl::StatusCode::kPermissionDenied, HasSubstr(o.path)));
  std::filesystem::permissions(o.path, std::filesystem::perms::owner_all);
}

TEST(SqliteTrackStoreOptionsTest, ValidateNamesTheField) {
  SqliteTrackStoreOptions o;
  EXPECT_THAT(o.Validate(), StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("path")));
  o.path = ":memory:";
  EXPECT_OK(o.Validate());
  o.batch_max_points = 0;
  EXPECT_THAT(o.Validate(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("batch_max_points")));
  o.batch_max_points = 10;
  o.read_connections = 0;
  EXPECT_THAT(SqliteTrackStore::Open(o),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("read_connections")));
}

}  // namespace
}  // namespace moana::storage
