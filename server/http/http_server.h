// The web-facing side of moana-server: cpp-httplib on its own thread pool
// serving the read-only JSON API (api.h), /metrics, and the trajectory
// viewer (embedded in the binary, or from a folder with web_root).
//
//   HttpServerOptions options;
//   options.host = "127.0.0.1";  options.port = 0;   // 0: any free port
//   MOANA_ASSIGN_OR_RETURN(std::unique_ptr<HttpServer> http,
//                          HttpServer::Start(options, store, &hub, render_metrics));
//   ... http->port() ...
//   hub.Close();  http->Stop();   // ends SSE responses, then joins the pool
//
// Nothing here writes: the API reads through the TrackStore's queries,
// which run on the store's read-only connections.
//
// Thread-safety: Start and Stop from one owner; Stop is idempotent.
#ifndef MOANA_SERVER_HTTP_HTTP_SERVER_H_
#define MOANA_SERVER_HTTP_HTTP_SERVER_H_

#include <functional>
#include <map>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "server/http/api.h"
#include "server/http/update_hub.h"
#include "storage/track_store.h"

namespace moana::http {

struct HttpServerOptions {
  // Where to listen. Localhost by default: exposing trajectories is a
  // decision. Port 0 picks a free port (HttpServer::port()).
  std::string host = "127.0.0.1";
  int port = 8080;
  // Worker threads, sized explicitly: each open connection (keep-alive
  // included) and each SSE response holds one for its whole life.
  int threads = 16;
  // Serve the viewer from this folder instead of the embedded copy (for
  // working on it without rebuilding). Empty: embedded.
  std::string web_root;
  // Bearer tokens: token -> site, as the gRPC server's. Empty: no
  // authentication. Otherwise every /api (but /api/v1/health) and /metrics request needs
  // "Authorization: Bearer <token>" (or ?access_token=, for EventSource,
  // which cannot set headers) and sees only its site's streams.
  std::map<std::string, std::string> tokens;
  // Origins allowed to read the API from another page (CORS). Empty: no
  // CORS headers, so browsers allow same-origin pages only.
  std::vector<std::string> cors_origins;
  // An idle keep-alive connection is closed after this long; it holds a
  // worker meanwhile, and Stop waits for it.
  int keep_alive_timeout_s = 2;
  ApiOptions api;

  // INVALID_ARGUMENT naming the field.
  absl::Status Validate() const;
};

class HttpServer {
 public:
  // Binds and starts serving. `store` and `hub` may be null (their
  // endpoints answer 503); both must outlive Stop(). UNAVAILABLE naming
  // host:port when it cannot bind; INVALID_ARGUMENT for bad options.
  static absl::StatusOr<std::unique_ptr<HttpServer>> Start(
      const HttpServerOptions& options, storage::TrackStore* store, UpdateHub* hub,
      std::function<std::string()> render_metrics);
  ~HttpServer();  // Stop()
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  int port() const { return port_; }
  const Api& api() const { return *api_; }

  // Stops listening and joins the workers. Open SSE responses end at their
  // next wake-up: close the hub first so that they wake at once.
  void Stop();

 private:
  class Impl;
  explicit HttpServer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
  const Api* api_ = nullptr;
  int port_ = 0;
};

}  // namespace moana::http

#endif  // MOANA_SERVER_HTTP_HTTP_SERVER_H_
