// The read-only HTTP/JSON API over the trajectory store (/api/v1/...), as
// handlers on a plain request/response pair, independent of the HTTP
// library (http_server.cc adapts cpp-httplib to it), so that the routing
// table, the parameter rules and the JSON shapes live in one place.
//
// Conventions (after Datasette):
//  - lists page by opaque keyset tokens: `_next` in, `next` / `next_url` out
//    and a `Link: <url>; rel="next"` header; `_size` rows per page
//    (default 100, at most 1000);
//  - `_shape=objects` (default: one JSON object per row) or `columns` (one
//    array per field, for charts);
//  - one error shape: {"ok": false, "error": "<names the parameter>",
//    "status": 400}; 404 for an unknown stream or track;
//  - times in as unix seconds (fractions allowed) or RFC 3339, out as unix
//    milliseconds (integers); space in ground-plane metres,
//    `bbox=xmin,ymin,xmax,ymax`.
//
// Thread-safety: Handle may be called from many threads at once; the store
// and the hub are thread-safe.
#ifndef MOANA_SERVER_HTTP_API_H_
#define MOANA_SERVER_HTTP_API_H_

#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <regex>
#include <string>
#include <utility>
#include <vector>

#include "absl/time/time.h"
#include "server/http/update_hub.h"
#include "storage/track_store.h"

namespace moana::http {

struct ApiRequest {
  std::string method = "GET";
  std::string path;                             // without the query string
  std::multimap<std::string, std::string> params;  // decoded query parameters
  std::map<std::string, std::string> headers;   // names lower-case
  std::vector<std::string> matches;             // route captures (set by Handle)
  // Only streams of this site are visible (the bearer token's site); empty:
  // every stream.
  std::string site_scope;
};

struct ApiResponse {
  int status = 200;
  std::string content_type = "application/json";
  std::string body;
  std::vector<std::pair<std::string, std::string>> headers;
  // A streamed body (exports, SSE) instead of `body`: called until it returns
  // false; each call appends the next piece to *chunk (maybe nothing).
  std::function<bool(std::string* chunk)> stream;
  // Called once when the response is done with (sent or abandoned).
  std::function<void()> on_done;
};

struct ApiOptions {
  std::string site;  // what /site reports
  // SSE and long-poll clients at once; each holds an HTTP worker thread, so
  // this must stay below the pool size. 503 + Retry-After beyond.
  int max_streaming_clients = 8;
  // SSE comment line this often, so that a vanished client is noticed.
  absl::Duration sse_heartbeat = absl::Seconds(15);
  // Longest long-poll wait (wait_s is clamped to it).
  double max_wait_s = 30;
  // Points one request may read from the store before it is refused (400
  // naming start/end): bounds the memory and time of an unbounded window.
  int64_t max_scan_points = 5'000'000;
  // A request's reads from the store stop after this long (504 naming
  // start/end), checked between pages of at most 50,000 points: the store's
  // query API takes no deadline, so one page may run past it. Exports are
  // streamed at the client's pace and not limited.
  absl::Duration query_time_limit = absl::Seconds(10);
  // `tracks` from the store's per-track summaries (TrackStore::TrackSummaries)
  // where they answer the request; false: always from the points (as before
  // schema version 3), for comparisons.
  bool use_track_summaries = true;
  // Interpolation of snapshot?t= does not bridge gaps longer than this.
  double snapshot_max_gap_s = 2;
};

class Api {
 public:
  // `store` and `hub` may be null: their endpoints then answer 503.
  Api(ApiOptions options, storage::TrackStore* store, UpdateHub* hub,
      std::function<std::string()> render_metrics);

  // Routes the request and answers it. Never throws.
  ApiResponse Handle(ApiRequest request) const;

  // The OpenAPI-style path of every route ("/api/v1/tracks/{id}"), for the
  // test that keeps openapi.json honest.
  std::vector<std::string> RoutePaths() const;

  int streaming_clients() const { return streaming_clients_->load(); }

 private:
  using Handler = ApiResponse (Api::*)(const ApiRequest&) const;
  struct Route {
    std::regex pattern;
    std::string openapi_path;
    Handler handler;
  };

  ApiResponse Health(const ApiRequest& r) const;
  ApiResponse Site(const ApiRequest& r) const;
  ApiResponse Streams(const ApiRequest& r) const;
  ApiResponse Stream(const ApiRequest& r) const;
  ApiResponse Tracks(const ApiRequest& r) const;
  ApiResponse Track(const ApiRequest& r) const;
  ApiResponse TrackPoints(const ApiRequest& r) const;
  ApiResponse Trajectories(const ApiRequest& r) const;
  ApiResponse Snapshot(const ApiRequest& r) const;
  ApiResponse Occupancy(const ApiRequest& r) const;
  ApiResponse HeatmapStats(const ApiRequest& r) const;
  ApiResponse Quality(const ApiRequest& r) const;
  ApiResponse ExportNdjson(const ApiRequest& r) const;
  ApiResponse ExportCsv(const ApiRequest& r) const;
  ApiResponse ExportMot(const ApiRequest& r) const;
  ApiResponse Events(const ApiRequest& r) const;
  ApiResponse Updates(const ApiRequest& r) const;
  ApiResponse Metrics(const ApiRequest& r) const;
  ApiResponse OpenApi(const ApiRequest& r) const;

  ApiResponse Export(const ApiRequest& r, const std::string& format) const;

  ApiOptions options_;
  storage::TrackStore* store_;
  UpdateHub* hub_;
  std::function<std::string()> render_metrics_;
  std::vector<Route> routes_;
  // Shared with the responses' on_done, which may outlive a Handle call.
  std::shared_ptr<std::atomic<int>> streaming_clients_;
};

}  // namespace moana::http

#endif  // MOANA_SERVER_HTTP_API_H_
