#include "server/http/http_server.h"

#include <httplib.h>

#include <algorithm>
#include <chrono>
#include <cctype>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <sstream>
#include <utility>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "server/http/embedded_files.h"
#include "storage/quoted_input.h"

namespace moana::http {
namespace {

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

ApiRequest ToApiRequest(const httplib::Request& req) {
  ApiRequest a;
  a.method = req.method;
  a.path = req.path;
  for (const auto& [k, v] : req.params) a.params.emplace(k, v);
  for (const auto& [k, v] : req.headers) a.headers[Lower(k)] = v;
  return a;
}

void SendJsonError(httplib::Response& res, int status, const std::string& message) {
  std::string escaped;
  for (char c : message) {
    if (c == '"' || c == '\\') escaped.push_back('\\');
    if (static_cast<unsigned char>(c) >= 0x20) escaped.push_back(c);
  }
  res.status = status;
  res.set_content(absl::StrCat("{\"ok\": false, \"error\": \"", escaped, "\", \"status\": ", status, "}"),
                  "application/json");
}

// Moves an ApiResponse into httplib's. A streamed body becomes a chunked
// content provider; on_done runs when httplib releases it (sent, failed or
// abandoned), so that counters of open streams never leak.
void SendApiResponse(ApiResponse resp, httplib::Response& res) {
  res.status = resp.status;
  for (const auto& [k, v] : resp.headers) res.set_header(k, v);
  if (!resp.stream) {
    res.set_content(std::move(resp.body), resp.content_type);
    if (resp.on_done) resp.on_done();
    return;
  }
  auto next = std::make_shared<std::function<bool(std::string*)>>(std::move(resp.stream));
  std::function<void()> done = std::move(resp.on_done);
  res.set_chunked_content_provider(
      resp.content_type,
      [next](size_t /*offset*/, httplib::DataSink& sink) {
        std::string chunk;
        const bool more = (*next)(&chunk);
        if (!chunk.empty() && !sink.write(chunk.data(), chunk.size())) return false;
        if (!more) sink.done();
        return true;
      },
      [done](bool /*success*/) {
        if (done) done();
      });
}

// "/", "/index.html" and unknown non-API paths without a dot get the viewer
// (one page); everything else is looked up as a file.
std::string StaticPath(const std::string& path) {
  if (path == "/" || path.empty()) return "/index.html";
  return path;
}

std::string ContentTypeOf(const std::string& path) {
  if (absl::EndsWith(path, ".html")) return "text/html; charset=utf-8";
  if (absl::EndsWith(path, ".js") || absl::EndsWith(path, ".mjs")) return "text/javascript; charset=utf-8";
  if (absl::EndsWith(path, ".css")) return "text/css; charset=utf-8";
  if (absl::EndsWith(path, ".json")) return "application/json";
  if (absl::EndsWith(path, ".svg")) return "image/svg+xml";
  return "text/plain; charset=utf-8";
}

}  // namespace

absl::Status HttpServerOptions::Validate() const {
  auto bad = [](const std::string& field, const std::string& why) {
    return absl::InvalidArgumentError(absl::StrCat("http option ", field, ": ", why));
  };
  if (host.empty()) return bad("host", "must not be empty");
  if (port < 0 || port > 65535) return bad("port", absl::StrCat(port, ": must be in [0, 65535]"));
  if (threads < 2 || threads > 1024) return bad("threads", absl::StrCat(threads, ": must be in [2, 1024]"));
  if (api.max_streaming_clients < 0 || api.max_streaming_clients >= threads) {
    return bad("max_streaming_clients",
               absl::StrCat(api.max_streaming_clients, ": must be in [0, threads - 1 = ",
                            threads - 1, "] so that some workers are left for other requests"));
  }
  if (!web_root.empty() && !std::filesystem::is_directory(web_root)) {
    return bad("web_root", absl::StrCat("'", web_root, "' is not a folder"));
  }
  if (keep_alive_timeout_s < 1) return bad("keep_alive_timeout_s", "must be >= 1");
  return absl::OkStatus();
}

class HttpServer::Impl {
 public:
  Impl(const HttpServerOptions& options, storage::TrackStore* store, UpdateHub* hub,
       std::function<std::string()> render_metrics)
      : options_(options), api_(options.api, store, hub, std::move(render_metrics)) {}

  const Api& api() const { return api_; }

  absl::StatusOr<int> Bind() {
    const int threads = options_.threads;
    server_.new_task_queue = [threads] { return new httplib::ThreadPool(threads); };
    server_.set_keep_alive_timeout(options_.keep_alive_timeout_s);
    server_.set_read_timeout(10, 0);
    server_.set_write_timeout(10, 0);
    server_.set_payload_max_length(64 << 10);  // GET only: nothing big ever comes in
    server_.set_pre_routing_handler(
        [this](const httplib::Request& req, httplib::Response& res) { return PreRoute(req, res); });
    auto api = [this](const httplib::Request& req, httplib::Response& res) { ServeApi(req, res); };
    for (const char* pattern : {"/api/.*", "/metrics"}) {
      server_.Get(pattern, api);
      server_.Post(pattern, api);
      server_.Put(pattern, api);
      server_.Patch(pattern, api);
      server_.Delete(pattern, api);
      server_.Options(pattern, [this](const httplib::Request& req, httplib::Response& res) {
        res.status = 204;  // CORS headers were added by PreRoute
      });
    }
    server_.Get(".*", [this](const httplib::Request& req, httplib::Response& res) {
      ServeStatic(req, res);
    });
    int port = options_.port;
    if (port == 0) {
      port = server_.bind_to_any_port(options_.host);
    } else if (!server_.bind_to_port(options_.host, port)) {
      port = -1;
    }
    if (port <= 0) {
      return absl::UnavailableError(
          absl::StrCat("http listen ", options_.host, ":", options_.port, ": cannot bind"));
    }
    thread_ = std::thread([this] { server_.listen_after_bind(); });
    // stop() before the loop runs would be lost (httplib only stops a
    // running server) and Stop would then join forever.
    for (int i = 0; i < 5000 && !server_.is_running(); ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    return port;
  }

  void Stop() {
    std::lock_guard<std::mutex> lock(mu_);
    if (stopped_) return;
    stopped_ = true;
    server_.stop();
    if (thread_.joinable()) thread_.join();
  }

 private:
  // Authentication and CORS for every request before routing. Returns
  // Handled when it has answered (401) itself.
  httplib::Server::HandlerResponse PreRoute(const httplib::Request& req, httplib::Response& res) {
    const std::string origin = req.get_header_value("Origin");
    if (!origin.empty() &&
        std::find(options_.cors_origins.begin(), options_.cors_origins.end(), origin) !=
            options_.cors_origins.end()) {
      res.set_header("Access-Control-Allow-Origin", origin);
      res.set_header("Vary", "Origin");
      res.set_header("Access-Control-Allow-Headers", "Authorization, Last-Event-ID");
      res.set_header("Access-Control-Allow-Methods", "GET, HEAD, OPTIONS");
      res.set_header("Access-Control-Expose-Headers", "Link");
    }
    if (req.method == "OPTIONS") return httplib::Server::HandlerResponse::Unhandled;
    // Health stays open for load balancers and probes: it tells no data.
    const bool protected_path =
        (absl::StartsWith(req.path, "/api/") && req.path != "/api/v1/health") ||
        req.path == "/metrics";
    if (options_.tokens.empty() || !protected_path) return httplib::Server::HandlerResponse::Unhandled;
    std::string token;
    const std::string auth = req.get_header_value("Authorization");
    if (absl::StartsWith(auth, "Bearer ")) token = auth.substr(7);
    else if (req.has_param("access_token")) token = req.get_param_value("access_token");
    auto it = options_.tokens.find(token);
    if (it == options_.tokens.end()) {
      res.set_header("WWW-Authenticate", "Bearer realm=\"moana\"");
      SendJsonError(res, 401,
                    token.empty() ? "Authorization: a Bearer token is required"
                                  : "Authorization: unknown token");
      return httplib::Server::HandlerResponse::Handled;
    }
    return httplib::Server::HandlerResponse::Unhandled;
  }

  void ServeApi(const httplib::Request& req, httplib::Response& res) {
    ApiRequest a = ToApiRequest(req);
    a.params.erase("access_token");  // a credential, never echoed into next_url
    if (!options_.tokens.empty()) {
      std::string token;
      const std::string auth = req.get_header_value("Authorization");
      if (absl::StartsWith(auth, "Bearer ")) token = auth.substr(7);
      else token = req.get_param_value("access_token");
      auto it = options_.tokens.find(token);
      if (it != options_.tokens.end()) a.site_scope = it->second;
    }
    SendApiResponse(api_.Handle(std::move(a)), res);
  }

  void ServeStatic(const httplib::Request& req, httplib::Response& res) {
    const std::string path = StaticPath(req.path);
    if (path.find("..") != std::string::npos) {
      SendJsonError(res, 400, absl::StrCat("path ", storage::QuoteInput(req.path), ": may not contain '..'"));
      return;
    }
    std::string body, etag, type;
    if (!options_.web_root.empty()) {
      std::ifstream in(options_.web_root + path, std::ios::binary);
      if (!in) {
        SendJsonError(res, 404, absl::StrCat("path ", storage::QuoteInput(req.path), ": no such file"));
        return;
      }
      std::ostringstream ss;
      ss << in.rdbuf();
      body = ss.str();
      etag = absl::StrFormat("\"%016x\"", std::hash<std::string>()(body));
      type = ContentTypeOf(path);
    } else {
      const EmbeddedFile* file = nullptr;
      for (const EmbeddedFile& f : EmbeddedFiles()) {
        if (path == f.path) file = &f;
      }
      if (file == nullptr) {
        SendJsonError(res, 404, absl::StrCat("path ", storage::QuoteInput(req.path), ": no such file"));
        return;
      }
      etag = file->etag;
      type = file->content_type;
      if (req.get_header_value("If-None-Match") == etag) {
        res.status = 304;
        res.set_header("ETag", etag);
        return;
      }
      body.assign(reinterpret_cast<const char*>(file->data), file->size);
    }
    if (req.get_header_value("If-None-Match") == etag) {
      res.status = 304;
      res.set_header("ETag", etag);
      return;
    }
    res.set_header("ETag", etag);
    // Revalidate each time: the ETag makes that a 304 without a body.
    res.set_header("Cache-Control", "no-cache");
    res.set_content(std::move(body), type);
  }

  const HttpServerOptions options_;
  Api api_;
  httplib::Server server_;
  std::thread thread_;
  std::mutex mu_;
  bool stopped_ = false;
};

absl::StatusOr<std::unique_ptr<HttpServer>> HttpServer::Start(
    const HttpServerOptions& options, storage::TrackStore* store, UpdateHub* hub,
    std::function<std::string()> render_metrics) {
  absl::Status st = options.Validate();
  if (!st.ok()) return st;
  auto impl = std::make_unique<Impl>(options, store, hub, std::move(render_metrics));
  absl::StatusOr<int> port = impl->Bind();
  if (!port.ok()) return port.status();
  std::unique_ptr<HttpServer> server(new HttpServer(std::move(impl)));
  server->port_ = *port;
  return server;
}

HttpServer::HttpServer(std::unique_ptr<Impl> impl)
    : impl_(std::move(impl)), api_(&impl_->api()) {}

HttpServer::~HttpServer() { Stop(); }

void HttpServer::Stop() {
  if (impl_) impl_->Stop();
}

}  // namespace moana::http
