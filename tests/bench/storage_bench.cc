// storage_bench: sustained insert rate and query latency of SqliteTrackStore.
//
// Builds a database of --points trajectory points (default 10 million) over
// --streams streams (default 16) in a temporary folder under --dir, deletes
// it afterwards, and prints:
//   - inserts/s through the writer (batched), while --query_threads threads
//     run one-hour window queries (back to back, or --query_interval_ms
//     apart), and those queries' first-page latency;
//   - after the load: first-page latency (p50/p99) of a one-hour window
//     query on one stream (page 1000), the throughput of streaming that whole
//     window page by page, the latency of region (rectangle) queries
//     through the region index and by reading the whole window, and
//     database bytes per point;
//   - with --web=1 (default), the web API's `tracks` (every track summary of
//     the site, and of one stream) answered from the store's per-track
//     summaries and, as before schema version 3, from every point (medians
//     of --web_reps requests, 3 for the points), and whether both answers
//     are the same bytes;
//   - with --migrate=1 (default), the time to open the database as a
//     version-2 file (track_extents and point_regions dropped, user_version
//     2): the migrations fill the summaries and the region index from every
//     point; and whether the summaries equal the writer's.
//
// Synthetic data: each stream has --tracks people (default 10) seen at 10 Hz,
// walking in a 50 m x 50 m area; timestamps start 2023-11-14.
//
//   storage_bench --points=10000000
//   storage_bench --points=1000000 --dir=/tmp
//
// A plain main (not Google Benchmark): the figures are of one long run.
#include <sqlite3.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "server/http/api.h"
#include "storage/sqlite_track_store.h"

namespace moana::storage {
namespace {

constexpr int64_t kT0 = 1'700'000'000'000'000;
constexpr int64_t kFrameUs = 100'000;  // 10 Hz
constexpr int64_t kHourUs = 3'600'000'000;

struct Flags {
  int64_t points = 10'000'000;
  int streams = 16;
  int tracks = 10;
  int query_threads = 1;
  int queries = 200;
  int query_interval_ms = 0;  // pause between queries of a query thread (0: back to back)
  std::string dir = "/tmp";
  bool web = true;
  int web_reps = 20;
  bool migrate = true;
};

bool ParseFlag(const char* arg, const char* name, std::string* value) {
  const size_t n = std::strlen(name);
  if (std::strncmp(arg, name, n) == 0 && arg[n] == '=') {
    *value = arg + n + 1;
    return true;
  }
  return false;
}

double Seconds(std::chrono::steady_clock::duration d) {
  return std::chrono::duration<double>(d).count();
}

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t i = std::min(v.size() - 1, static_cast<size_t>(std::ceil(p * v.size())) - 1);
  return v[i];
}

std::string StreamName(int s) { return absl::StrCat("cam-", s); }

PointRecord MakePoint(int64_t frame, int track, int stream) {
  PointRecord p;
  p.track_id = track + 1;
  p.frame_index = frame;
  p.timestamp_us = kT0 + frame * kFrameUs;
  // Each person walks a slow Lissajous path in a 50 x 50 m square.
  const double t = frame * 0.1;
  const double phase = track * 0.7 + stream * 0.3;
  p.ground_x_m = 25 + 24 * std::sin(0.01 * t + phase);
  p.ground_y_m = 25 + 24 * std::cos(0.013 * t + 2 * phase);
  p.box = {p.ground_x_m * 15, 100 + p.ground_y_m * 5, 40, 100};
  p.confidence = 0.8;
  p.interpolated = (frame % 50) == 7;
  return p;
}

bool SameExtent(const TrackExtent& a, const TrackExtent& b) {
  return a.point_count == b.point_count && a.first_us == b.first_us && a.last_us == b.last_us &&
         a.path_length == b.path_length && a.first_x == b.first_x && a.first_y == b.first_y &&
         a.last_x == b.last_x && a.last_y == b.last_y && a.min_x == b.min_x &&
         a.min_y == b.min_y && a.max_x == b.max_x && a.max_y == b.max_y &&
         a.max_speed == b.max_speed;
}

// Every stream's track summaries, flat.
std::vector<TrackSummaryRecord> AllSummaries(TrackStore& store, int streams) {
  std::vector<TrackSummaryRecord> all;
  for (int s = 0; s < streams; ++s) {
    absl::StatusOr<std::vector<TrackSummaryRecord>> r = store.TrackSummaries(StreamName(s));
    if (!r.ok()) {
      std::fprintf(stderr, "summaries: %s\n", r.status().ToString().c_str());
      continue;
    }
    all.insert(all.end(), r->begin(), r->end());
  }
  return all;
}

int Run(const Flags& f) {
  const std::string dir =
      absl::StrCat(f.dir, "/moana_storage_bench_", getpid());
  std::filesystem::create_directories(dir);
  const std::string path = dir + "/bench.db";
  std::printf("storage_bench --points=%" PRId64
              " --streams=%d --tracks=%d --query_threads=%d --query_interval_ms=%d\n",
              f.points, f.streams, f.tracks, f.query_threads, f.query_interval_ms);
  std::printf("database: %s (deleted at the end)\n", path.c_str());
  char host[256] = {0};
  gethostname(host, sizeof(host) - 1);
  std::printf("machine: %s, %u hardware threads\n", host, std::thread::hardware_concurrency());

  SqliteTrackStoreOptions options;
  options.path = path;
  options.enqueue_wait = absl::Seconds(10);  // the producers block when the queue is full
  auto opened = SqliteTrackStore::Open(options);
  if (!opened.ok()) {
    std::fprintf(stderr, "open: %s\n", opened.status().ToString().c_str());
    return 1;
  }
  std::unique_ptr<SqliteTrackStore> store = std::move(*opened);
  for (int s = 0; s < f.streams; ++s) {
    StreamInfo info;
    info.stream_id = StreamName(s);
    info.site = "site-a";
    info.camera_id = info.stream_id;
    info.frame_rate_hz = 10;
    info.image_width = 768;
    info.image_height = 576;
    info.opened_at_us = kT0;
    info.calibration = "bench";  // a camera: the web API reports metres
    if (!store->OpenStream(info).ok()) return 1;
  }
  if (!store->Flush(absl::Now() + absl::Seconds(30)).ok()) return 1;

  const int64_t per_stream = f.points / f.streams;
  const int64_t frames = per_stream / f.tracks;
  const int64_t total = frames * f.tracks * f.streams;
  const int64_t span_us = frames * kFrameUs;
  std::printf("data: %" PRId64 " points, %" PRId64 " frames per stream (%.2f h at 10 Hz)\n",
              total, frames, span_us / 3.6e9);

  // Queries while inserting: one-hour windows over what is committed so far.
  std::atomic<bool> loading{true};
  std::mutex lat_mu;
  std::vector<double> during_ms;
  std::atomic<int64_t> query_errors{0};
  std::vector<std::thread> queriers;
  for (int qt = 0; qt < f.query_threads; ++qt) {
    queriers.emplace_back([&, qt] {
      std::mt19937_64 rng(100 + qt);
      while (loading.load()) {
        PointQuery q;
        q.stream_ids = {StreamName(static_cast<int>(rng() % f.streams))};
        const int64_t durable_frame = std::max<int64_t>(
            0, store->DurableFrameIndex(q.stream_ids[0]).value_or(0));
        q.start_us = kT0 + static_cast<int64_t>(rng() % (durable_frame + 1)) * kFrameUs;
        q.end_us = q.start_us + kHourUs;
        const auto t0 = std::chrono::steady_clock::now();
        absl::StatusOr<PointPage> page = store->QueryPoints(q);
        const double ms = Seconds(std::chrono::steady_clock::now() - t0) * 1e3;
        if (!page.ok()) {
          if (query_errors++ == 0) {
            std::fprintf(stderr, "query during load: %s\n", page.status().ToString().c_str());
          }
          continue;
        }
        {
          std::lock_guard<std::mutex> l(lat_mu);
          during_ms.push_back(ms);
        }
        if (f.query_interval_ms > 0) {
          std::this_thread::sleep_for(std::chrono::milliseconds(f.query_interval_ms));
        }
      }
    });
  }

  // Producers: one thread per 4 streams, one AppendPoints call per frame.
  const int producers = std::max(1, f.streams / 4);
  std::atomic<int64_t> insert_errors{0};
  const auto load_start = std::chrono::steady_clock::now();
  std::vector<std::thread> threads;
  for (int pt = 0; pt < producers; ++pt) {
    threads.emplace_back([&, pt] {
      std::vector<PointRecord> pts(f.tracks);
      for (int64_t fr = 0; fr < frames; ++fr) {
        for (int s = pt; s < f.streams; s += producers) {
          for (int tr = 0; tr < f.tracks; ++tr) pts[tr] = MakePoint(fr, tr, s);
          absl::StatusOr<Ticket> t = store->AppendPoints(StreamName(s), pts);
          if (!t.ok()) {
            if (insert_errors++ == 0) std::fprintf(stderr, "%s\n", t.status().ToString().c_str());
          }
        }
      }
    });
  }
  for (std::thread& t : threads) t.join();
  absl::Status flushed = store->Flush(absl::Now() + absl::Minutes(10));
  const double load_s = Seconds(std::chrono::steady_clock::now() - load_start);
  loading = false;
  for (std::thread& t : queriers) t.join();
  if (!flushed.ok()) std::fprintf(stderr, "flush: %s\n", flushed.ToString().c_str());
  StoreHealth h = store->health();
  std::printf("\ninsert: %" PRId64 " points in %.1f s = %.0f points/s (batches %" PRId64
              ", failed %" PRId64 ", enqueue errors %" PRId64 ")\n",
              h.committed_points, load_s, h.committed_points / load_s, h.committed_batches,
              h.failed_points, insert_errors.load());
  std::printf("  queries during the load: %zu, first page p50 %.2f ms, p99 %.2f ms, errors %" PRId64
              "\n",
              during_ms.size(), Percentile(during_ms, 0.5), Percentile(during_ms, 0.99),
              query_errors.load());

  // First page of a one-hour window on one stream.
  std::mt19937_64 rng(7);
  const int64_t max_start = std::max<int64_t>(1, span_us - kHourUs);
  std::vector<double> first_ms;
  for (int i = 0; i < f.queries; ++i) {
    PointQuery q;
    q.stream_ids = {StreamName(static_cast<int>(rng() % f.streams))};
    q.start_us = kT0 + static_cast<int64_t>(rng() % max_start);
    q.end_us = q.start_us + kHourUs;
    const auto t0 = std::chrono::steady_clock::now();
    absl::StatusOr<PointPage> page = store->QueryPoints(q);
    first_ms.push_back(Seconds(std::chrono::steady_clock::now() - t0) * 1e3);
    if (!page.ok() || page->points.size() != 1000) {
      std::fprintf(stderr, "first page: %s, %zu points\n", page.status().ToString().c_str(),
                   page.ok() ? page->points.size() : 0);
    }
  }
  std::printf("\none-hour window, first page of 1000 (%d queries): p50 %.2f ms, p99 %.2f ms, "
              "max %.2f ms\n",
              f.queries, Percentile(first_ms, 0.5), Percentile(first_ms, 0.99),
              Percentile(first_ms, 1.0));

  // Stream whole one-hour windows.
  int64_t streamed = 0;
  int pages = 0;
  const auto s0 = std::chrono::steady_clock::now();
  for (int i = 0; i < 3; ++i) {
    PointQuery q;
    q.stream_ids = {StreamName(i % f.streams)};
    q.start_us = kT0 + static_cast<int64_t>(rng() % max_start);
    q.end_us = q.start_us + kHourUs;
    do {
      absl::StatusOr<PointPage> page = store->QueryPoints(q);
      if (!page.ok()) {
        std::fprintf(stderr, "stream: %s\n", page.status().ToString().c_str());
        break;
      }
      streamed += static_cast<int64_t>(page->points.size());
      ++pages;
      q.page_token = page->next_page_token;
    } while (!q.page_token.empty());
  }
  const double stream_s = Seconds(std::chrono::steady_clock::now() - s0);
  std::printf("one-hour window streamed whole: %" PRId64 " points in %d pages, %.2f s = %.0f "
              "points/s\n",
              streamed, pages, stream_s, streamed / stream_s);

  // Regions: a 10 m x 10 m and a 2 m x 2 m square, one-hour window, one
  // stream; whole answer. Through the region index (point_regions) and, on a
  // second store of the same file with use_region_index = false, by reading
  // the whole window; the same queries both ways, answers compared.
  SqliteTrackStoreOptions scan_options = options;
  scan_options.use_region_index = false;
  auto scan_store = SqliteTrackStore::Open(scan_options);
  if (!scan_store.ok()) {
    std::fprintf(stderr, "open without the region index: %s\n",
                 scan_store.status().ToString().c_str());
    return 1;
  }
  for (const double side_m : {10.0, 2.0}) {
    const uint64_t seed = rng();
    int64_t answers[2] = {0, 0};
    uint64_t digests[2] = {0, 0};
    for (int way = 0; way < 2; ++way) {
      SqliteTrackStore& s = way == 0 ? *store : **scan_store;
      std::mt19937_64 region_rng(seed);
      std::vector<double> region_first_ms, region_all_ms;
      for (int i = 0; i < 20; ++i) {
        PointQuery q;
        q.stream_ids = {StreamName(static_cast<int>(region_rng() % f.streams))};
        q.start_us = kT0 + static_cast<int64_t>(region_rng() % max_start);
        q.end_us = q.start_us + kHourUs;
        q.rect = GroundRect{20, 20, 20 + side_m, 20 + side_m};
        const auto t0 = std::chrono::steady_clock::now();
        bool first = true;
        do {
          absl::StatusOr<PointPage> page = s.QueryPoints(q);
          if (!page.ok()) {
            std::fprintf(stderr, "region: %s\n", page.status().ToString().c_str());
            break;
          }
          if (first) {
            region_first_ms.push_back(Seconds(std::chrono::steady_clock::now() - t0) * 1e3);
            first = false;
          }
          answers[way] += static_cast<int64_t>(page->points.size());
          for (const StoredPoint& p : page->points) {
            digests[way] = digests[way] * 1000003 + static_cast<uint64_t>(p.point.timestamp_us) +
                           static_cast<uint64_t>(p.point.track_id);
          }
          q.page_token = page->next_page_token;
        } while (!q.page_token.empty());
        region_all_ms.push_back(Seconds(std::chrono::steady_clock::now() - t0) * 1e3);
      }
      std::printf("region %.0f m x %.0f m, one-hour window, %s: first page p50 %.2f ms p99 "
                  "%.2f ms; whole answer p50 %.1f ms p99 %.1f ms (%.0f points per query)\n",
                  side_m, side_m, way == 0 ? "region index" : "whole window read",
                  Percentile(region_first_ms, 0.5), Percentile(region_first_ms, 0.99),
                  Percentile(region_all_ms, 0.5), Percentile(region_all_ms, 0.99),
                  answers[way] / 20.0);
    }
    std::printf("  the same answers both ways: %s\n",
                answers[0] == answers[1] && digests[0] == digests[1] ? "yes" : "NO");
  }
  (void)(*scan_store)->Close(absl::Now() + absl::Minutes(1));
  scan_store->reset();

  if (f.web) {
    http::ApiOptions from_summaries;
    http::ApiOptions from_points;
    from_points.use_track_summaries = false;
    from_points.max_scan_points = INT64_MAX;
    from_points.query_time_limit = absl::Hours(1);
    const http::Api summaries_api(from_summaries, store.get(), nullptr, nullptr);
    const http::Api points_api(from_points, store.get(), nullptr, nullptr);
    for (const bool one_stream : {false, true}) {
      http::ApiRequest r;
      r.path = "/api/v1/tracks";
      r.params.emplace("_size", "1000");
      if (one_stream) r.params.emplace("stream", StreamName(0));
      std::string bodies[2];
      double medians[2];
      for (int k = 0; k < 2; ++k) {
        const http::Api& api = k == 0 ? summaries_api : points_api;
        std::vector<double> ms;
        const int reps = k == 0 ? f.web_reps : 3;
        for (int i = 0; i < reps; ++i) {
          const auto t0 = std::chrono::steady_clock::now();
          http::ApiResponse resp = api.Handle(r);
          ms.push_back(Seconds(std::chrono::steady_clock::now() - t0) * 1e3);
          if (resp.status != 200) std::fprintf(stderr, "tracks: %d %s\n", resp.status, resp.body.c_str());
          bodies[k] = std::move(resp.body);
        }
        medians[k] = Percentile(ms, 0.5);
      }
      std::printf("%stracks?%s_size=1000: from the track summaries %.2f ms, from the points "
                  "%.1f ms (%.0fx); %zu bytes; same answer: %s\n",
                  one_stream ? "" : "\n", one_stream ? "stream=cam-0&" : "", medians[0],
                  medians[1], medians[1] / std::max(1e-9, medians[0]), bodies[0].size(),
                  bodies[0] == bodies[1] ? "yes" : "NO");
    }
  }

  if (f.migrate) {
    const std::vector<TrackSummaryRecord> written = AllSummaries(*store, f.streams);
    absl::Status st = store->Close(absl::Now() + absl::Minutes(5));
    if (!st.ok()) std::fprintf(stderr, "close: %s\n", st.ToString().c_str());
    store.reset();
    sqlite3* raw = nullptr;
    char* err = nullptr;
    if (sqlite3_open(path.c_str(), &raw) != SQLITE_OK ||
        sqlite3_exec(raw,
                     "DROP TABLE track_extents; DROP TABLE point_regions; "
                     "PRAGMA user_version = 2;",
                     nullptr, nullptr, &err) != SQLITE_OK) {
      std::fprintf(stderr, "making a version-2 file: %s\n", err != nullptr ? err : "open failed");
    }
    sqlite3_free(err);
    sqlite3_close(raw);
    const auto t0 = std::chrono::steady_clock::now();
    auto reopened = SqliteTrackStore::Open(options);
    const double open_s = Seconds(std::chrono::steady_clock::now() - t0);
    if (!reopened.ok()) {
      std::fprintf(stderr, "reopen: %s\n", reopened.status().ToString().c_str());
      return 1;
    }
    store = std::move(*reopened);
    const std::vector<TrackSummaryRecord> migrated = AllSummaries(*store, f.streams);
    bool same = written.size() == migrated.size();
    for (size_t i = 0; same && i < written.size(); ++i) {
      const TrackSummaryRecord& a = written[i];
      const TrackSummaryRecord& b = migrated[i];
      same = a.track_id == b.track_id && SameExtent(a.ground, b.ground) &&
             SameExtent(a.image, b.image) && a.metric.has_value() == b.metric.has_value() &&
             (!a.metric.has_value() || SameExtent(*a.metric, *b.metric));
    }
    std::printf("\nopened as a version-2 file (migrations filling %zu track summaries and the "
                "region index from %" PRId64 " points): %.1f s; the same summaries as the "
                "writer's: %s\n",
                migrated.size(), total, open_s, same ? "yes" : "NO");
  }

  absl::Status closed = store->Close(absl::Now() + absl::Minutes(5));
  if (!closed.ok()) std::fprintf(stderr, "close: %s\n", closed.ToString().c_str());
  int64_t bytes = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    bytes += static_cast<int64_t>(entry.file_size());
  }
  std::printf("\ndatabase: %.1f MiB on disk after close = %.1f bytes per point\n",
              bytes / 1048576.0, static_cast<double>(bytes) / std::max<int64_t>(1, total));
  store.reset();
  std::filesystem::remove_all(dir);
  return (flushed.ok() && closed.ok() && insert_errors == 0) ? 0 : 1;
}

}  // namespace
}  // namespace moana::storage

int main(int argc, char** argv) {
  moana::storage::Flags f;
  for (int i = 1; i < argc; ++i) {
    std::string v;
    if (moana::storage::ParseFlag(argv[i], "--points", &v)) {
      f.points = std::atoll(v.c_str());
    } else if (moana::storage::ParseFlag(argv[i], "--streams", &v)) {
      f.streams = std::atoi(v.c_str());
    } else if (moana::storage::ParseFlag(argv[i], "--tracks", &v)) {
      f.tracks = std::atoi(v.c_str());
    } else if (moana::storage::ParseFlag(argv[i], "--query_threads", &v)) {
      f.query_threads = std::atoi(v.c_str());
    } else if (moana::storage::ParseFlag(argv[i], "--queries", &v)) {
      f.queries = std::atoi(v.c_str());
    } else if (moana::storage::ParseFlag(argv[i], "--query_interval_ms", &v)) {
      f.query_interval_ms = std::atoi(v.c_str());
    } else if (moana::storage::ParseFlag(argv[i], "--dir", &v)) {
      f.dir = v;
    } else if (moana::storage::ParseFlag(argv[i], "--web", &v)) {
      f.web = v != "0" && v != "false";
    } else if (moana::storage::ParseFlag(argv[i], "--migrate", &v)) {
      f.migrate = v != "0" && v != "false";
    } else if (moana::storage::ParseFlag(argv[i], "--web_reps", &v)) {
      f.web_reps = std::max(1, std::atoi(v.c_str()));
    } else {
      std::fprintf(stderr,
                   "usage: storage_bench [--points=N] [--streams=N] [--tracks=N] "
                   "[--query_threads=N] [--query_interval_ms=N] [--queries=N] [--dir=PATH] "
                   "[--web=0|1] [--web_reps=N] [--migrate=0|1]\n");
      return 2;
    }
  }
  if (f.points < 1 || f.streams < 1 || f.tracks < 1 || f.query_threads < 0 || f.queries < 1) {
    std::fprintf(stderr, "flags must be positive\n");
    return 2;
  }
  return moana::storage::Run(f);
}
