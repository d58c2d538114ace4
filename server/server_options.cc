#include "server/server_options.h"

#include <algorithm>
#include <thread>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "core/cli/track_command.h"
#include "core/common/args.h"
#include "core/common/file_io.h"

namespace moana::server {
namespace {

absl::Status FieldError(const std::string& field, const std::string& why) {
  return absl::InvalidArgumentError(absl::StrCat("server option ", field, ": ", why));
}

}  // namespace

absl::Status ServerOptions::Validate() const {
  if (listen_address.empty() || listen_address.find(':') == std::string::npos) {
    return FieldError("listen_address", absl::StrCat("'", listen_address, "' is not host:port"));
  }
  if (site.empty()) return FieldError("site", "must not be empty");
  for (const auto& [token, token_site] : tokens) {
    if (token.empty()) return FieldError("tokens", "a token is empty");
    if (token_site.empty()) return FieldError("tokens", "a token has an empty site");
  }
  if (tls_cert_file.empty() != tls_key_file.empty()) {
    return FieldError("tls_cert_file/tls_key_file", "give both or neither");
  }
  if (!tls_client_ca_file.empty() && tls_cert_file.empty()) {
    return FieldError("tls_client_ca_file", "needs tls_cert_file and tls_key_file");
  }
  if (tls_require_client_cert && tls_client_ca_file.empty()) {
    return FieldError("tls_require_client_cert", "needs tls_client_ca_file");
  }
  if (max_streams < 1) return FieldError("max_streams", absl::StrCat(max_streams, ": must be >= 1"));
  if (max_frame_bytes < 1 || max_frame_bytes > (int64_t{1} << 30)) {
    return FieldError("max_frame_bytes", absl::StrCat(max_frame_bytes, ": must be in [1, 2^30]"));
  }
  if (max_frame_pixels < 1 || max_frame_pixels > (int64_t{1} << 32)) {
    return FieldError("max_frame_pixels",
                      absl::StrCat(max_frame_pixels, ": must be in [1, 2^32]"));
  }
  if (reduced_decode != 1 && reduced_decode != 2 && reduced_decode != 4 && reduced_decode != 8) {
    return FieldError("reduced_decode", absl::StrCat(reduced_decode, ": must be 1, 2, 4 or 8"));
  }
  if (!(reduced_decode_min_ratio > 0 && reduced_decode_min_ratio <= 16)) {
    return FieldError("reduced_decode_min_ratio",
                      absl::StrCat(reduced_decode_min_ratio, ": must be in (0, 16]"));
  }
  if (max_detections < 1) {
    return FieldError("max_detections", absl::StrCat(max_detections, ": must be >= 1"));
  }
  if (max_streams_per_site < 0) {
    return FieldError("max_streams_per_site",
                      absl::StrCat(max_streams_per_site, ": must be >= 0 (0: no limit)"));
  }
  if (!(detached_release_s >= 0)) {
    return FieldError("detached_release_s",
                      absl::StrCat(detached_release_s, ": must be >= 0 (0: never)"));
  }
  if (!(write_timeout_s >= 0)) {
    return FieldError("write_timeout_s", absl::StrCat(write_timeout_s, ": must be >= 0 (0: never)"));
  }
  if (!(idle_timeout_s > 0)) {
    return FieldError("idle_timeout_s", absl::StrCat(idle_timeout_s, ": must be > 0"));
  }
  if (worker_threads < 0 || worker_threads > 1024) {
    return FieldError("worker_threads", absl::StrCat(worker_threads, ": must be in [0, 1024]"));
  }
  if (!(db_query_time_limit_s >= 0 && db_query_time_limit_s <= 86400)) {
    return FieldError("db_query_time_limit_s",
                      absl::StrCat(db_query_time_limit_s, ": must be in [0, 86400] (0: no limit)"));
  }
  if (db_max_queue_mb < 1 || db_max_queue_mb > (int64_t{1} << 20)) {
    return FieldError("db_max_queue_mb",
                      absl::StrCat(db_max_queue_mb, ": must be in [1, 1048576]"));
  }
  if (!(shutdown_deadline_s >= 0)) {
    return FieldError("shutdown_deadline_s", absl::StrCat(shutdown_deadline_s, ": must be >= 0"));
  }
  if (stream_window_bytes < 65535 || stream_window_bytes > (1 << 30)) {
    return FieldError("stream_window_bytes",
                      absl::StrCat(stream_window_bytes, ": must be in [65535, 2^30]"));
  }
  if (snapshot_interval_frames < 0) {
    return FieldError("snapshot_interval_frames",
                      absl::StrCat(snapshot_interval_frames, ": must be >= 0 (0: off)"));
  }
  if (metrics_port < -1 || metrics_port > 65535) {
    return FieldError("metrics_port", absl::StrCat(metrics_port, ": must be -1 (off) or 0..65535"));
  }
  if (HttpEnabled()) {
    const size_t colon = http_listen_address.rfind(':');
    int port = -1;
    if (colon == std::string::npos || colon == 0 ||
        !absl::SimpleAtoi(http_listen_address.substr(colon + 1), &port) || port < 0 ||
        port > 65535) {
      return FieldError("http_listen_address",
                        absl::StrCat("'", http_listen_address, "' is not host:port or off"));
    }
    if (http_threads < 2 || http_threads > 1024) {
      return FieldError("http_threads", absl::StrCat(http_threads, ": must be in [2, 1024]"));
    }
    if (http_max_live_clients < 0 || http_max_live_clients >= http_threads) {
      return FieldError("http_max_live_clients",
                        absl::StrCat(http_max_live_clients, ": must be in [0, http_threads - 1]"));
    }
    if (live_buffer_updates < 1) {
      return FieldError("live_buffer_updates", absl::StrCat(live_buffer_updates, ": must be >= 1"));
    }
  }
  core::TrackerOptions t = tracker_defaults;
  if (t.frame_rate_hz <= 0) t.frame_rate_hz = 25;  // the stream gives its own rate
  absl::Status st = t.Validate();
  if (!st.ok()) return FieldError("tracker_defaults", std::string(st.message()));
  return absl::OkStatus();
}

int ServerOptions::ResolvedWorkerThreads() const {
  if (worker_threads > 0) return worker_threads;
  return std::max(1u, std::thread::hardware_concurrency());
}

absl::Status ApplyConfigText(const std::string& text, const std::string& source_name,
                             ServerOptions* o) {
  int line_no = 0;
  std::vector<std::string> tracker_argv;
  for (absl::string_view raw : absl::StrSplit(text, '\n')) {
    ++line_no;
    absl::string_view line = raw;
    const size_t hash = line.find('#');
    if (hash != absl::string_view::npos) line = line.substr(0, hash);
    line = absl::StripAsciiWhitespace(line);
    if (line.empty()) continue;
    const size_t eq = line.find('=');
    const std::string where = absl::StrCat(source_name, ":", line_no, ": ");
    if (eq == absl::string_view::npos) {
      return absl::InvalidArgumentError(absl::StrCat(where, "expected 'key = value'"));
    }
    const std::string key(absl::StripAsciiWhitespace(line.substr(0, eq)));
    const std::string value(absl::StripAsciiWhitespace(line.substr(eq + 1)));
    auto bad = [&](const char* what) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, "key '", key, "': '", value, "' is not ", what));
    };
    auto get_int = [&](int64_t* out) { return absl::SimpleAtoi(value, out); };
    auto get_bool = [&](bool* out) {
      if (value == "true" || value == "1" || value == "yes") *out = true;
      else if (value == "false" || value == "0" || value == "no") *out = false;
      else return false;
      return true;
    };
    int64_t i = 0;
    double d = 0;
    if (key == "site") {
      o->site = value;
    } else if (key == "listen" || key == "listen_address") {
      o->listen_address = value;
    } else if (key == "token") {
      const size_t colon = value.find(':');
      if (colon == std::string::npos) {
        o->tokens[value] = o->site;
      } else {
        o->tokens[value.substr(colon + 1)] = value.substr(0, colon);
      }
    } else if (key == "tls_cert") {
      o->tls_cert_file = value;
    } else if (key == "tls_key") {
      o->tls_key_file = value;
    } else if (key == "tls_client_ca") {
      o->tls_client_ca_file = value;
    } else if (key == "tls_require_client_cert") {
      if (!get_bool(&o->tls_require_client_cert)) return bad("a boolean");
    } else if (key == "max_streams") {
      if (!get_int(&i)) return bad("an integer");
      o->max_streams = static_cast<int>(i);
    } else if (key == "max_streams_per_site") {
      if (!get_int(&i)) return bad("an integer");
      o->max_streams_per_site = static_cast<int>(std::clamp<int64_t>(i, INT32_MIN, INT32_MAX));
    } else if (key == "detached_release_s") {
      if (!absl::SimpleAtod(value, &d)) return bad("a number");
      o->detached_release_s = d;
    } else if (key == "write_timeout_s") {
      if (!absl::SimpleAtod(value, &d)) return bad("a number");
      o->write_timeout_s = d;
    } else if (key == "max_frame_bytes") {
      if (!get_int(&i)) return bad("an integer");
      o->max_frame_bytes = i;
    } else if (key == "max_frame_pixels") {
      if (!get_int(&i)) return bad("an integer");
      o->max_frame_pixels = i;
    } else if (key == "reduced_decode") {
      if (!get_int(&i)) return bad("an integer");
      o->reduced_decode = static_cast<int>(std::clamp<int64_t>(i, INT32_MIN, INT32_MAX));
    } else if (key == "reduced_decode_min_ratio") {
      if (!absl::SimpleAtod(value, &d)) return bad("a number");
      o->reduced_decode_min_ratio = d;
    } else if (key == "max_detections") {
      if (!get_int(&i)) return bad("an integer");
      o->max_detections = static_cast<int>(i);
    } else if (key == "idle_timeout_s") {
      if (!absl::SimpleAtod(value, &d)) return bad("a number");
      o->idle_timeout_s = d;
    } else if (key == "worker_threads") {
      if (!get_int(&i)) return bad("an integer");
      o->worker_threads = static_cast<int>(i);
    } else if (key == "shutdown_deadline_s") {
      if (!absl::SimpleAtod(value, &d)) return bad("a number");
      o->shutdown_deadline_s = d;
    } else if (key == "stream_window_bytes") {
      if (!get_int(&i)) return bad("an integer");
      o->stream_window_bytes = static_cast<int>(std::clamp<int64_t>(i, INT32_MIN, INT32_MAX));
    } else if (key == "metrics_address") {
      o->metrics_address = value;
    } else if (key == "metrics_port") {
      if (!get_int(&i)) return bad("an integer");
      o->metrics_port = static_cast<int>(i);
    } else if (key == "db_path") {
      o->db_path = value;
    } else if (key == "db_query_time_limit_s") {
      if (!absl::SimpleAtod(value, &d)) return bad("a number");
      o->db_query_time_limit_s = d;
    } else if (key == "db_max_queue_mb") {
      if (!get_int(&i)) return bad("an integer");
      o->db_max_queue_mb = i;
    } else if (key == "snapshot_interval_frames") {
      if (!get_int(&i)) return bad("an integer");
      o->snapshot_interval_frames = static_cast<int>(i);
    } else if (key == "close_streams_on_shutdown") {
      if (!get_bool(&o->close_streams_on_shutdown)) return bad("a boolean");
    } else if (key == "http_listen") {
      o->http_listen_address = value;
    } else if (key == "http_threads") {
      if (!get_int(&i)) return bad("an integer");
      o->http_threads = static_cast<int>(i);
    } else if (key == "http_max_live_clients") {
      if (!get_int(&i)) return bad("an integer");
      o->http_max_live_clients = static_cast<int>(i);
    } else if (key == "live_buffer_updates") {
      if (!get_int(&i)) return bad("an integer");
      o->live_buffer_updates = static_cast<int>(i);
    } else if (key == "web_root") {
      o->web_root = value;
    } else if (key == "http_cors_origin") {
      o->http_cors_origins.push_back(value);
    } else if (absl::StartsWith(key, "tracker.")) {
      tracker_argv.push_back(absl::StrCat("--", key.substr(8)));
      if (!value.empty() && value != "true") tracker_argv.push_back(value);
    } else {
      return absl::InvalidArgumentError(absl::StrCat(where, "unknown key '", key, "'"));
    }
  }
  if (!tracker_argv.empty()) {
    std::vector<const char*> argv;
    for (const std::string& s : tracker_argv) argv.push_back(s.c_str());
    common::Args args;
    absl::Status st = args.Parse(static_cast<int>(argv.size()), argv.data(), {"hist"});
    if (st.ok()) st = cli::ApplyTrackerFlags(args, o->tracker_defaults);
    if (st.ok()) st = args.CheckAllUsed();
    if (!st.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat(source_name, ": tracker.* keys: ", st.message()));
    }
  }
  return absl::OkStatus();
}

absl::Status ApplyConfigFile(const std::string& path, ServerOptions* options) {
  absl::StatusOr<std::string> text = common::ReadFile(path);
  if (!text.ok()) return text.status();
  return ApplyConfigText(*text, path, options);
}

}  // namespace moana::server
