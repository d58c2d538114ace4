// SqliteTrackStore when its file fails under it: a write that cannot be
// stored must not let a later snapshot claim the frames it lost, and a
// database file deleted or replaced while open is noticed, saved and
// reported instead of written to a file nobody will find again.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "storage/sqlite_track_store.h"
#include "tests/testing/status_matchers.h"

namespace moana::storage {
namespace {

using ::moana::testing::IsOk;
using ::moana::testing::StatusIs;
using ::testing::HasSubstr;

constexpr int64_t kEpochUs = 1'800'000'000'000'000;

absl::Time Soon() { return absl::Now() + absl::Seconds(30); }

class SqliteTrackStoreFaultsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = absl::StrCat(MOANA_TEST_TMPDIR, "/storage_faults_", getpid(), "_",
                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
    options_.path = dir_ + "/faults.db";
    options_.batch_max_delay = absl::Milliseconds(2);
    options_.max_batch_attempts = 1;
  }

  std::unique_ptr<SqliteTrackStore> Open() {
    absl::StatusOr<std::unique_ptr<SqliteTrackStore>> s = SqliteTrackStore::Open(options_);
    EXPECT_THAT(s, IsOk());
    return s.ok() ? *std::move(s) : nullptr;
  }

  static StreamInfo Cam(const std::string& id) {
    StreamInfo info;
    info.stream_id = id;
    info.site = "dock";
    info.opened_at_us = kEpochUs;
    return info;
  }

  // `n` points of track 1 at frames first, first + 1, ...
  static std::vector<PointRecord> Frames(int64_t first, int n) {
    std::vector<PointRecord> out;
    for (int i = 0; i < n; ++i) {
      PointRecord p;
      p.track_id = 1 + i % 4;
      p.frame_index = first + i / 4;
      p.timestamp_us = kEpochUs + p.frame_index * 40'000 + i % 4;
      p.box = {1, 2, 3, 4};
      p.confidence = 1;
      out.push_back(p);
    }
    return out;
  }

  static absl::Status Snapshot(TrackStore& store, const std::string& id, int64_t frame) {
    SnapshotRecord r;
    r.last_frame_index = frame;
    r.created_at_us = kEpochUs;
    r.blob = absl::StrCat("state at ", frame);
    absl::StatusOr<Ticket> t = store.PutSnapshot(id, r);
    if (!t.ok()) return t.status();
    return store.WaitDurable(*t, Soon());
  }

  std::string dir_;
  SqliteTrackStoreOptions options_;
};

// Points of frames 6.. fail (the database is full); a snapshot at frame 10
// would let a resume start after them, so it is refused and the one at
// frame 5 stays the newest; a snapshot before the loss is still taken, and a
// stream closed and opened again starts afresh.
TEST_F(SqliteTrackStoreFaultsTest, NoSnapshotIsStoredPastPointsThatWereLost) {
  options_.max_page_count = 40;  // 40 pages of 4 KiB
  std::unique_ptr<SqliteTrackStore> store = Open();
  ASSERT_NE(store, nullptr);
  ASSERT_OK(store->OpenStream(Cam("a")).status());
  ASSERT_OK(store->OpenStream(Cam("b")).status());
  ASSERT_OK(store->AppendPoints("a", Frames(1, 20)).status());
  ASSERT_OK(Snapshot(*store, "a", 5));

  ASSERT_OK_AND_ASSIGN(Ticket lost, store->AppendPoints("a", Frames(6, 40000)));
  EXPECT_THAT(store->WaitDurable(lost, Soon()), StatusIs(absl::StatusCode::kResourceExhausted,
                                                         HasSubstr(options_.path)));
  EXPECT_THAT(Snapshot(*store, "a", 10),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       ::testing::AllOf(HasSubstr("snapshot of stream 'a' at frame 10"),
                                        HasSubstr("points of frame 6"))));
  EXPECT_THAT(store->health().last_error, StatusIs(absl::StatusCode::kFailedPrecondition,
                                                   HasSubstr("frame 6")));
  ASSERT_OK_AND_ASSIGN(SnapshotRecord newest, store->LatestSnapshot("a"));
  EXPECT_EQ(newest.last_frame_index, 5);
  // Before the lost frames, and for another stream, snapshots are taken.
  EXPECT_OK(Snapshot(*store, "a", 4));
  EXPECT_OK(Snapshot(*store, "b", 10));

  ASSERT_OK_AND_ASSIGN(Ticket closed, store->CloseStream("a", kEpochUs + 1));
  ASSERT_OK(store->WaitDurable(closed, Soon()));
  ASSERT_OK(store->OpenStream(Cam("a")).status());
  EXPECT_OK(Snapshot(*store, "a", 10));
  (void)store->Flush(Soon());
}

// The file deleted while the store has it open: the next write notices, the
// committed content is written back at the path, every write from then on
// fails with DATA_LOSS saying so (and is refused at once), and a store opened
// on the path again finds everything that was committed.
TEST_F(SqliteTrackStoreFaultsTest, DeletedFileIsNoticedSavedBackAndReported) {
  std::unique_ptr<SqliteTrackStore> store = Open();
  ASSERT_NE(store, nullptr);
  ASSERT_OK(store->OpenStream(Cam("a")).status());
  ASSERT_OK(store->AppendPoints("a", Frames(1, 12)).status());
  ASSERT_OK(Snapshot(*store, "a", 3));
  ASSERT_OK(store->Flush(Soon()));

  ASSERT_TRUE(std::filesystem::remove(options_.path));
  ASSERT_OK_AND_ASSIGN(Ticket after, store->AppendPoints("a", Frames(4, 4)));
  EXPECT_THAT(store->WaitDurable(after, Soon()),
              StatusIs(absl::StatusCode::kDataLoss,
                       ::testing::AllOf(HasSubstr(options_.path), HasSubstr("deleted or replaced"),
                                        HasSubstr("restart"))));
  EXPECT_THAT(store->health().writer_status, StatusIs(absl::StatusCode::kDataLoss,
                                                      HasSubstr("saved in " + options_.path)));
  EXPECT_THAT(store->AppendPoints("a", Frames(5, 4)),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("deleted or replaced")));
  EXPECT_TRUE(std::filesystem::exists(options_.path));
  (void)store->Close(Soon());
  store.reset();

  store = Open();
  ASSERT_NE(store, nullptr);
  ASSERT_OK_AND_ASSIGN(std::vector<PointRecord> track1, store->GetTrackPoints("a", 1));
  EXPECT_EQ(track1.size(), 3u);  // frames 1, 2, 3 of the 12 points; not frame 4's
  ASSERT_OK_AND_ASSIGN(SnapshotRecord snapshot, store->LatestSnapshot("a"));
  EXPECT_EQ(snapshot.last_frame_index, 3);
  // It is a store's database again: it takes writes.
  ASSERT_OK_AND_ASSIGN(Ticket again, store->AppendPoints("a", Frames(4, 4)));
  EXPECT_OK(store->WaitDurable(again, Soon()));
}

// Another file moved over the path: it is left alone, the open database is
// saved beside it, and the message says where.
TEST_F(SqliteTrackStoreFaultsTest, ReplacedFileIsLeftAloneAndTheDatabaseSavedBeside) {
  std::unique_ptr<SqliteTrackStore> store = Open();
  ASSERT_NE(store, nullptr);
  ASSERT_OK(store->OpenStream(Cam("a")).status());
  ASSERT_OK(store->AppendPoints("a", Frames(1, 8)).status());
  ASSERT_OK(store->Flush(Soon()));
  const std::string stranger = dir_ + "/stranger";
  { std::ofstream(stranger) << "someone else's file"; }
  std::filesystem::rename(stranger, options_.path);

  ASSERT_OK_AND_ASSIGN(Ticket after, store->AppendPoints("a", Frames(3, 4)));
  const absl::Status s = store->WaitDurable(after, Soon());
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kDataLoss, HasSubstr(".recovered-")));
  std::string kept;
  std::getline(std::ifstream(options_.path), kept);
  EXPECT_EQ(kept, "someone else's file");
  (void)store->Close(Soon());
  store.reset();

  const size_t at = s.message().find(options_.path + ".recovered-");
  ASSERT_NE(at, absl::string_view::npos);
  const size_t end = s.message().find(' ', at);
  options_.path = std::string(s.message().substr(at, end - at));
  store = Open();
  ASSERT_NE(store, nullptr);
  ASSERT_OK_AND_ASSIGN(std::vector<PointRecord> track1, store->GetTrackPoints("a", 1));
  EXPECT_EQ(track1.size(), 2u);
}

}  // namespace
}  // namespace moana::storage
