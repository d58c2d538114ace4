// Server options: their validation, and the one table of their config
// file keys and moana-server flags (see server_options.h).
#include "server/server_options.h"

#include <algorithm>
#include <cstdint>
#include <thread>
#include <variant>
#include <vector>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "core/cli/track_command.h"
#include "core/common/args.h"
#include "core/common/file_io.h"
#include "core/common/status_macros.h"

namespace moana::server {
namespace {

absl::Status FieldError(const std::string& field, const std::string& why) {
  return absl::InvalidArgumentError(absl::StrCat("server option ", field, ": ", why));
}

// Where the server listens and who may call it.
absl::Status CheckAccess(const ServerOptions& o) {
  if (o.listen_address.empty() || o.listen_address.find(':') == std::string::npos) {
    return FieldError("listen_address", absl::StrCat("'", o.listen_address, "' is not host:port"));
  }
  if (o.site.empty()) return FieldError("site", "must not be empty");
  for (const auto& [token, token_site] : o.tokens) {
    if (token.empty()) return FieldError("tokens", "a token is empty");
    if (token_site.empty()) return FieldError("tokens", "a token has an empty site");
  }
  if (o.tls_cert_file.empty() != o.tls_key_file.empty()) {
    return FieldError("tls_cert_file/tls_key_file", "give both or neither");
  }
  if (!o.tls_client_ca_file.empty() && o.tls_cert_file.empty()) {
    return FieldError("tls_client_ca_file", "needs tls_cert_file and tls_key_file");
  }
  if (o.tls_require_client_cert && o.tls_client_ca_file.empty()) {
    return FieldError("tls_require_client_cert", "needs tls_client_ca_file");
  }
  return absl::OkStatus();
}

// The limits of streams, frames and threads.
absl::Status CheckLimits(const ServerOptions& o) {
  if (o.max_streams < 1)
    return FieldError("max_streams", absl::StrCat(o.max_streams, ": must be >= 1"));
  if (o.max_frame_bytes < 1 || o.max_frame_bytes > (int64_t{1} << 30)) {
    return FieldError("max_frame_bytes", absl::StrCat(o.max_frame_bytes, ": must be in [1, 2^30]"));
  }
  if (o.max_frame_pixels < 1 || o.max_frame_pixels > (int64_t{1} << 32)) {
    return FieldError("max_frame_pixels",
                      absl::StrCat(o.max_frame_pixels, ": must be in [1, 2^32]"));
  }
  if (o.reduced_decode != 1 && o.reduced_decode != 2 && o.reduced_decode != 4 &&
      o.reduced_decode != 8) {
    return FieldError("reduced_decode", absl::StrCat(o.reduced_decode, ": must be 1, 2, 4 or 8"));
  }
  if (!(o.reduced_decode_min_ratio > 0 && o.reduced_decode_min_ratio <= 16)) {
    return FieldError("reduced_decode_min_ratio",
                      absl::StrCat(o.reduced_decode_min_ratio, ": must be in (0, 16]"));
  }
  if (o.max_detections < 1) {
    return FieldError("max_detections", absl::StrCat(o.max_detections, ": must be >= 1"));
  }
  if (o.max_streams_per_site < 0) {
    return FieldError("max_streams_per_site",
                      absl::StrCat(o.max_streams_per_site, ": must be >= 0 (0: no limit)"));
  }
  if (!(o.detached_release_s >= 0)) {
    return FieldError("detached_release_s",
                      absl::StrCat(o.detached_release_s, ": must be >= 0 (0: never)"));
  }
  if (!(o.write_timeout_s >= 0)) {
    return FieldError("write_timeout_s",
                      absl::StrCat(o.write_timeout_s, ": must be >= 0 (0: never)"));
  }
  if (!(o.idle_timeout_s > 0)) {
    return FieldError("idle_timeout_s", absl::StrCat(o.idle_timeout_s, ": must be > 0"));
  }
  if (o.worker_threads < 0 || o.worker_threads > 1024) {
    return FieldError("worker_threads", absl::StrCat(o.worker_threads, ": must be in [0, 1024]"));
  }
  return absl::OkStatus();
}

// The database, shutdown, flow control, snapshots and metrics.
absl::Status CheckStoreAndStreams(const ServerOptions& o) {
  if (!(o.db_query_time_limit_s >= 0 && o.db_query_time_limit_s <= 86400)) {
    return FieldError(
        "db_query_time_limit_s",
        absl::StrCat(o.db_query_time_limit_s, ": must be in [0, 86400] (0: no limit)"));
  }
  if (o.db_max_queue_mb < 1 || o.db_max_queue_mb > (int64_t{1} << 20)) {
    return FieldError("db_max_queue_mb",
                      absl::StrCat(o.db_max_queue_mb, ": must be in [1, 1048576]"));
  }
  if (!(o.shutdown_deadline_s >= 0)) {
    return FieldError("shutdown_deadline_s", absl::StrCat(o.shutdown_deadline_s, ": must be >= 0"));
  }
  if (o.stream_window_bytes < 65535 || o.stream_window_bytes > (1 << 30)) {
    return FieldError("stream_window_bytes",
                      absl::StrCat(o.stream_window_bytes, ": must be in [65535, 2^30]"));
  }
  if (o.snapshot_interval_frames < 0) {
    return FieldError("snapshot_interval_frames",
                      absl::StrCat(o.snapshot_interval_frames, ": must be >= 0 (0: off)"));
  }
  if (o.metrics_port < -1 || o.metrics_port > 65535) {
    return FieldError("metrics_port",
                      absl::StrCat(o.metrics_port, ": must be -1 (off) or 0..65535"));
  }
  return absl::OkStatus();
}

// The web server's options, when it is enabled.
absl::Status CheckHttp(const ServerOptions& o) {
  if (!o.HttpEnabled()) return absl::OkStatus();
  const size_t colon = o.http_listen_address.rfind(':');
  int port = -1;
  if (colon == std::string::npos || colon == 0 ||
      !absl::SimpleAtoi(o.http_listen_address.substr(colon + 1), &port) || port < 0 ||
      port > 65535) {
    return FieldError("http_listen_address",
                      absl::StrCat("'", o.http_listen_address, "' is not host:port or off"));
  }
  if (o.http_threads < 2 || o.http_threads > 1024) {
    return FieldError("http_threads", absl::StrCat(o.http_threads, ": must be in [2, 1024]"));
  }
  if (o.http_max_live_clients < 0 || o.http_max_live_clients >= o.http_threads) {
    return FieldError("http_max_live_clients",
                      absl::StrCat(o.http_max_live_clients, ": must be in [0, http_threads - 1]"));
  }
  if (o.live_buffer_updates < 1) {
    return FieldError("live_buffer_updates", absl::StrCat(o.live_buffer_updates, ": must be >= 1"));
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status ServerOptions::Validate() const {
  MOANA_RETURN_IF_ERROR(CheckAccess(*this));
  MOANA_RETURN_IF_ERROR(CheckLimits(*this));
  MOANA_RETURN_IF_ERROR(CheckStoreAndStreams(*this));
  MOANA_RETURN_IF_ERROR(CheckHttp(*this));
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

namespace {

// Tokens and CORS origins: a config line gives one item; the flag gives a
// comma-separated list.
void AddToken(absl::string_view item, ServerOptions* o) {
  const std::string t(item);
  const size_t colon = t.find(':');
  if (colon == std::string::npos) {
    o->tokens[t] = o->site;
  } else {
    o->tokens[t.substr(colon + 1)] = t.substr(0, colon);
  }
}

void AddCorsOrigin(absl::string_view item, ServerOptions* o) {
  o->http_cors_origins.emplace_back(item);
}

// Where an option's value goes: a field of ServerOptions, or (tokens,
// origins) a function that adds one item.
using ItemAdder = void (*)(absl::string_view item, ServerOptions* o);
using OptionField =
    std::variant<std::string ServerOptions::*, int ServerOptions::*, int64_t ServerOptions::*,
                 double ServerOptions::*, bool ServerOptions::*, ItemAdder>;

// One server option, as a config file key and as a moana-server flag.
struct OptionKey {
  const char* key;    // config file key
  const char* alias;  // another config key for it (nullptr: none)
  const char* flag;   // command-line flag without "--" (nullptr: config file only)
  OptionField field;
  // int fields: values beyond int32 are clamped (else truncated, as they
  // always were); lists: the flag's empty items are skipped.
  bool clamp_or_skip_empty = false;
};

// The one table of server options (tracker.* keys and tracker flags are the
// options table's, cli::ApplyTrackerFlags). In the order flags are applied.
const OptionKey kOptionKeys[] = {
    {"listen_address", "listen", "listen", &ServerOptions::listen_address},
    {"site", nullptr, "site", &ServerOptions::site},
    {"token", nullptr, "token", ItemAdder{&AddToken}},
    {"tls_cert", nullptr, "tls-cert", &ServerOptions::tls_cert_file},
    {"tls_key", nullptr, "tls-key", &ServerOptions::tls_key_file},
    {"tls_client_ca", nullptr, "tls-client-ca", &ServerOptions::tls_client_ca_file},
    {"tls_require_client_cert", nullptr, "require-client-cert",
     &ServerOptions::tls_require_client_cert},
    {"max_streams", nullptr, "max-streams", &ServerOptions::max_streams},
    {"max_frame_bytes", nullptr, "max-frame-bytes", &ServerOptions::max_frame_bytes},
    {"max_frame_pixels", nullptr, "max-frame-pixels", &ServerOptions::max_frame_pixels},
    {"reduced_decode", nullptr, "reduced-decode", &ServerOptions::reduced_decode, true},
    {"reduced_decode_min_ratio", nullptr, "reduced-decode-min-ratio",
     &ServerOptions::reduced_decode_min_ratio},
    {"max_detections", nullptr, "max-detections", &ServerOptions::max_detections},
    {"idle_timeout_s", nullptr, "idle-timeout", &ServerOptions::idle_timeout_s},
    {"max_streams_per_site", nullptr, "max-streams-per-site",
     &ServerOptions::max_streams_per_site, true},
    {"detached_release_s", nullptr, "detached-release-s", &ServerOptions::detached_release_s},
    {"write_timeout_s", nullptr, "write-timeout-s", &ServerOptions::write_timeout_s},
    {"worker_threads", nullptr, "workers", &ServerOptions::worker_threads},
    {"shutdown_deadline_s", nullptr, "shutdown-deadline", &ServerOptions::shutdown_deadline_s},
    {"stream_window_bytes", nullptr, "stream-window-bytes", &ServerOptions::stream_window_bytes,
     true},
    {"metrics_port", nullptr, "metrics-port", &ServerOptions::metrics_port},
    {"metrics_address", nullptr, "metrics-address", &ServerOptions::metrics_address},
    {"db_path", nullptr, "db", &ServerOptions::db_path},
    {"db_query_time_limit_s", nullptr, "db-query-time-limit",
     &ServerOptions::db_query_time_limit_s},
    {"db_max_queue_mb", nullptr, "db-max-queue-mb", &ServerOptions::db_max_queue_mb},
    {"snapshot_interval_frames", nullptr, "snapshot-every",
     &ServerOptions::snapshot_interval_frames},
    {"close_streams_on_shutdown", nullptr, "close-streams-on-shutdown",
     &ServerOptions::close_streams_on_shutdown},
    {"http_listen", nullptr, "http-listen", &ServerOptions::http_listen_address},
    {"web_root", nullptr, "web-root", &ServerOptions::web_root},
    {"http_threads", nullptr, "http-threads", &ServerOptions::http_threads},
    {"http_cors_origin", nullptr, "cors-origin", ItemAdder{&AddCorsOrigin}, true},
    {"http_max_live_clients", nullptr, nullptr, &ServerOptions::http_max_live_clients},
    {"live_buffer_updates", nullptr, nullptr, &ServerOptions::live_buffer_updates},
};

int NarrowInt(int64_t v, bool clamp) {
  return static_cast<int>(clamp ? std::clamp<int64_t>(v, INT32_MIN, INT32_MAX) : v);
}

const OptionKey* FindConfigKey(const std::string& key) {
  for (const OptionKey& k : kOptionKeys) {
    if (key == k.key || (k.alias != nullptr && key == k.alias)) return &k;
  }
  return nullptr;
}

// Sets `k`'s field from a config line's `value`; false when the value is
// not of the field's type, with `*what` the type ("an integer").
bool SetFromConfig(const OptionKey& k, const std::string& value, ServerOptions* o,
                   const char** what) {
  int64_t i = 0;
  double d = 0;
  if (auto* f = std::get_if<std::string ServerOptions::*>(&k.field)) {
    o->**f = value;
  } else if (auto* f = std::get_if<int ServerOptions::*>(&k.field)) {
    *what = "an integer";
    if (!absl::SimpleAtoi(value, &i)) return false;
    o->**f = NarrowInt(i, k.clamp_or_skip_empty);
  } else if (auto* f = std::get_if<int64_t ServerOptions::*>(&k.field)) {
    *what = "an integer";
    if (!absl::SimpleAtoi(value, &i)) return false;
    o->**f = i;
  } else if (auto* f = std::get_if<double ServerOptions::*>(&k.field)) {
    *what = "a number";
    if (!absl::SimpleAtod(value, &d)) return false;
    o->**f = d;
  } else if (auto* f = std::get_if<bool ServerOptions::*>(&k.field)) {
    *what = "a boolean";
    if (value == "true" || value == "1" || value == "yes") o->**f = true;
    else if (value == "false" || value == "0" || value == "no") o->**f = false;
    else return false;
  } else {
    std::get<ItemAdder>(k.field)(value, o);
  }
  return true;
}

// Sets `k`'s field from its flag in `args`, when given.
absl::Status SetFromFlag(const OptionKey& k, common::Args& args, ServerOptions* o) {
  if (auto* f = std::get_if<std::string ServerOptions::*>(&k.field)) {
    o->**f = args.GetString(k.flag, o->**f);
  } else if (auto* f = std::get_if<int ServerOptions::*>(&k.field)) {
    MOANA_ASSIGN_OR_RETURN(const int64_t v, args.GetInt(k.flag, o->**f));
    o->**f = NarrowInt(v, k.clamp_or_skip_empty);
  } else if (auto* f = std::get_if<int64_t ServerOptions::*>(&k.field)) {
    MOANA_ASSIGN_OR_RETURN(o->**f, args.GetInt(k.flag, o->**f));
  } else if (auto* f = std::get_if<double ServerOptions::*>(&k.field)) {
    MOANA_ASSIGN_OR_RETURN(o->**f, args.GetDouble(k.flag, o->**f));
  } else if (auto* f = std::get_if<bool ServerOptions::*>(&k.field)) {
    if (args.GetBool(k.flag)) o->**f = true;
  } else if (args.Has(k.flag)) {
    for (absl::string_view item : absl::StrSplit(args.GetString(k.flag, ""), ',')) {
      if (!item.empty() || !k.clamp_or_skip_empty) std::get<ItemAdder>(k.field)(item, o);
    }
  }
  return absl::OkStatus();
}

// The tracker.* keys of a config file, as tracker flags.
absl::Status ApplyTrackerKeys(const std::vector<std::string>& tracker_argv,
                              const std::string& source_name, ServerOptions* o) {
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
  return absl::OkStatus();
}

}  // namespace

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
    if (absl::StartsWith(key, "tracker.")) {
      tracker_argv.push_back(absl::StrCat("--", key.substr(8)));
      if (!value.empty() && value != "true") tracker_argv.push_back(value);
      continue;
    }
    const OptionKey* k = FindConfigKey(key);
    if (k == nullptr) {
      return absl::InvalidArgumentError(absl::StrCat(where, "unknown key '", key, "'"));
    }
    const char* what = "";
    if (!SetFromConfig(*k, value, o, &what)) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, "key '", key, "': '", value, "' is not ", what));
    }
  }
  if (!tracker_argv.empty()) return ApplyTrackerKeys(tracker_argv, source_name, o);
  return absl::OkStatus();
}

absl::Status ApplyServerFlags(common::Args& args, ServerOptions* o) {
  for (const OptionKey& k : kOptionKeys) {
    if (k.flag != nullptr) MOANA_RETURN_IF_ERROR(SetFromFlag(k, args, o));
  }
  return absl::OkStatus();
}

absl::Status ApplyConfigFile(const std::string& path, ServerOptions* options) {
  absl::StatusOr<std::string> text = common::ReadFile(path);
  if (!text.ok()) return text.status();
  return ApplyConfigText(*text, path, options);
}

}  // namespace moana::server
