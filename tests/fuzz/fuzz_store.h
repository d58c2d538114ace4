// An in-memory SQLite store of the fuzz targets that query one: stream
// "cam-1" of site "lab" with 120 points of three tracks on a ground-plane
// grid, committed. Built once per process.
#ifndef MOANA_TESTS_FUZZ_FUZZ_STORE_H_
#define MOANA_TESTS_FUZZ_FUZZ_STORE_H_

#include <memory>
#include <vector>

#include "storage/sqlite_track_store.h"
#include "tests/fuzz/fuzz_support.h"

namespace moana::fuzz {

inline constexpr int64_t kStoreT0Us = 1'700'000'000'000'000;

inline storage::TrackStore& FuzzStore() {
  static storage::TrackStore* const store = [] {
    storage::SqliteTrackStoreOptions options;
    options.path = ":memory:";
    absl::StatusOr<std::unique_ptr<storage::SqliteTrackStore>> s =
        storage::SqliteTrackStore::Open(options);
    Check(s.ok(), "cannot open the in-memory store: " + s.status().ToString());
    storage::StreamInfo info;
    info.stream_id = "cam-1";
    info.site = "lab";
    info.frame_rate_hz = 10;
    info.image_width = 320;
    info.image_height = 240;
    info.opened_at_us = kStoreT0Us;
    Check((*s)->OpenStream(info).ok(), "OpenStream");
    std::vector<storage::PointRecord> points;
    for (int i = 0; i < 120; ++i) {
      storage::PointRecord p;
      p.track_id = 1 + i % 3;
      p.frame_index = 1 + i / 3;
      p.timestamp_us = kStoreT0Us + (i / 3) * 100'000;
      p.box = {10.0 * (i % 7), 5.0 * (i % 5), 20, 50};
      p.ground_x_m = (i % 11) - 5.0;
      p.ground_y_m = (i % 13) - 6.0;
      p.confidence = 1;
      points.push_back(p);
    }
    Check((*s)->AppendPoints("cam-1", points).ok(), "AppendPoints");
    Check((*s)->Flush(absl::Now() + absl::Seconds(30)).ok(), "Flush");
    return s->release();
  }();
  return *store;
}

}  // namespace moana::fuzz

#endif  // MOANA_TESTS_FUZZ_FUZZ_STORE_H_
