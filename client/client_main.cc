// moana-client: the user's tool for a MOANA tracking server.
//
//   moana-client replay SEQ_DIR --server ADDR [--stream-id ID] [--realtime]
//                [--no-images | --crops] [--calib FILE|det|self|online|none] [--keep-open]
//                [--quiet]
//                [--reconnect S]
//                [connection flags] [tracker flags] -o RESULT.txt
//   moana-client streams|status|metrics --server ADDR [connection flags]
//   moana-client describe|close STREAM_ID --server ADDR [connection flags]
//   moana-client query --server ADDR [--stream ID] [--from-us N] [--to-us N]
//                [--track N] [--rect X0,Y0,X1,Y1] [--page-size N]
//                [--format table|mot|csv|json] [-o FILE] [connection flags]
//   moana-client track --server ADDR --stream ID --track N [--format ...] [-o FILE]
//   moana-client active --server ADDR --stream ID --at-us N
// Connection flags: --token T, --tls-ca FILE [--tls-cert FILE --tls-key FILE]
// [--tls-server-name NAME].
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "client/tracker_client.h"
#include "core/cli/track_command.h"
#include "core/common/args.h"
#include "core/common/status_macros.h"
#include "moana/version.h"

namespace {

using namespace moana;  // NOLINT: a small main

void Usage() {
  std::fprintf(stderr,
               "usage: moana-client replay SEQ_DIR --server ADDR -o RESULT.txt [--stream-id ID]\n"
               "                    [--realtime] [--no-images | --crops]\n"
               "                    [--calib FILE|det|self|online|none]\n"
               "                    [--keep-open] [--quiet] [--reconnect S] [tracker flags]\n"
               "         --crops: decode each frame here and send every detection's 64x64\n"
               "         template patch instead of the frame (same result as moana track --crops)\n"
               "         --reconnect S: when the server restarts (or crashes) during the\n"
               "         replay, or refuses the open for now (the stream still attached to a\n"
               "         call being torn down, the server full), retry with backoff for up\n"
               "         to S seconds and resume the stream after the frame the server kept;\n"
               "         the result is that of an unbroken run\n"
               "       moana-client streams|status|metrics --server ADDR\n"
               "       moana-client describe|close STREAM_ID --server ADDR\n"
               "       moana-client query --server ADDR [--stream ID] [--from-us N] [--to-us N]\n"
               "                    [--track N] [--rect X0,Y0,X1,Y1] [--page-size N]\n"
               "                    [--format table|mot|csv|json] [-o FILE]\n"
               "         stored points (server with --db) ordered by time, every page;\n"
               "         no --stream: all streams of the token's site; window [from, to) in us\n"
               "         --server A,B,..: every site at once (--token T or T1,T2,..); table:\n"
               "         a block per site, csv: a server column; a failed site exits 1\n"
               "       moana-client track --server ADDR --stream ID --track N [--format F] [-o FILE]\n"
               "       moana-client active --server ADDR --stream ID --at-us N\n"
               "       moana-client --version\n"
               "connection: --token T --tls-ca FILE [--tls-cert F --tls-key F] "
               "[--tls-server-name N]\n"
               "tracker flags:\n%s",
               cli::TrackerFlagsHelp().c_str());
}

// "12.3 +- 0.4", or "12.3" when the SD was not computed (NaN).
std::string WithSd(double value, double sd, int digits) {
  std::string out = absl::StrFormat("%.*f", digits, value);
  if (std::isfinite(sd)) absl::StrAppend(&out, absl::StrFormat(" +- %.*f", digits, sd));
  return out;
}

void PrintSelfCalibration(const v1::SelfCalibration& c) {
  std::printf("  self-calibration %s (attempt %d, frame %lld, %lld poles, %d with lean)\n",
              c.state().c_str(), c.attempts(), static_cast<long long>(c.frame_index()),
              static_cast<long long>(c.poles()), c.lean_poles());
  if (c.state() == "adopted") {
    std::printf("    focal %s px%s, tilt %s deg, roll %s deg, height %s m\n",
                WithSd(c.focal_px(), c.focal_sd_px(), 1).c_str(),
                c.focal_from_prior() ? " (from the prior)" : "",
                WithSd(c.tilt_deg(), c.tilt_sd_deg(), 2).c_str(),
                WithSd(c.roll_deg(), c.roll_sd_deg(), 2).c_str(),
                WithSd(c.camera_height_m(), c.camera_height_sd_m(), 3).c_str());
  }
  if (!c.reason().empty()) std::printf("    %s\n", c.reason().c_str());
}

void PrintStream(const v1::StreamInfo& s) {
  const std::string camera =
      s.camera_state().empty() ? (s.has_camera() ? "3d" : "2d")
                               : absl::StrCat("camera ", s.camera_state(),
                                              s.camera_moving() ? " (moving)" : "");
  std::printf("%-24s site=%s camera=%s %s frames=%lld errors=%lld last=%lld active=%lld "
              "lost=%lld tracks=%lld %s\n",
              s.stream_id().c_str(), s.site().c_str(), s.camera_id().c_str(),
              s.attached() ? "attached" : absl::StrCat("idle ", s.idle_seconds(), "s").c_str(),
              static_cast<long long>(s.frames()), static_cast<long long>(s.frame_errors()),
              static_cast<long long>(s.last_frame_index()),
              static_cast<long long>(s.active_targets()), static_cast<long long>(s.lost_targets()),
              static_cast<long long>(s.confirmed_total()), camera.c_str());
  if (s.camera_state() == "dropped") {
    std::printf("  camera dropped at frame %lld: %s\n",
                static_cast<long long>(s.camera_dropped_at_frame()), s.camera_note().c_str());
  }
  if (s.has_self_calibration()) PrintSelfCalibration(s.self_calibration());
  if (!s.warning().empty()) std::printf("  WARNING: %s\n", s.warning().c_str());
}

absl::Status WriteOutput(const std::string& text, const std::string& path) {
  if (path.empty() || path == "-") {
    std::fwrite(text.data(), 1, text.size(), stdout);
    return absl::OkStatus();
  }
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr) return absl::PermissionDeniedError(absl::StrCat("-o ", path, ": cannot be written"));
  const bool ok = std::fwrite(text.data(), 1, text.size(), f) == text.size();
  if (std::fclose(f) != 0 || !ok) return absl::DataLossError(absl::StrCat("-o ", path, ": write failed"));
  return absl::OkStatus();
}

// The query request of `moana-client query`'s flags.
absl::StatusOr<v1::QueryTrajectoriesRequest> MakeQuery(const std::string& stream, int64_t from_us,
                                                       int64_t to_us, bool has_track,
                                                       int64_t track, int64_t page_size,
                                                       const std::string& rect) {
  v1::QueryTrajectoriesRequest q;
  q.set_stream_id(stream);
  q.set_start_timestamp_us(from_us);
  q.set_end_timestamp_us(to_us);
  if (has_track) q.set_track_id(track);
  q.set_page_size(static_cast<int32_t>(std::clamp<int64_t>(page_size, -1, INT32_MAX)));
  if (!rect.empty()) {
    std::vector<std::string> parts = absl::StrSplit(rect, ',');
    double v[4];
    if (parts.size() != 4 || !absl::SimpleAtod(parts[0], &v[0]) ||
        !absl::SimpleAtod(parts[1], &v[1]) || !absl::SimpleAtod(parts[2], &v[2]) ||
        !absl::SimpleAtod(parts[3], &v[3])) {
      return absl::InvalidArgumentError(
          absl::StrCat("--rect '", rect, "': expected X0,Y0,X1,Y1 (metres)"));
    }
    v1::GroundRect* g = q.mutable_rect();
    g->set_min_x_m(std::min(v[0], v[2]));
    g->set_max_x_m(std::max(v[0], v[2]));
    g->set_min_y_m(std::min(v[1], v[3]));
    g->set_max_y_m(std::max(v[1], v[3]));
  }
  return q;
}

// `query --server A,B,...`: the same query to every site at once. --token
// is one token for all, or one per server (comma-separated, same order).
// Output: "table" gives a block per site under "== ADDRESS: N points";
// "csv" one table with a leading "server" column. A site that fails is
// reported (and makes the exit status 1) without hiding the others.
absl::Status FanOutQuery(const std::vector<std::string>& servers,
                         const client::ClientOptions& conn, const std::string& stream,
                         int64_t from_us, int64_t to_us, bool has_track, int64_t track,
                         int64_t page_size, const std::string& rect, const std::string& format,
                         const std::string& output) {
  if (format != "table" && format != "csv") {
    return absl::InvalidArgumentError(absl::StrCat(
        "--format ", format, " with several --server: use table or csv (one block or column "
        "per site)"));
  }
  const std::vector<std::string> tokens = absl::StrSplit(conn.token, ',');
  if (tokens.size() != 1 && tokens.size() != servers.size()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--token: ", tokens.size(), " tokens for ", servers.size(),
        " servers: give one for all or one per server"));
  }
  std::vector<client::ClientOptions> sites;
  for (size_t i = 0; i < servers.size(); ++i) {
    if (servers[i].empty()) {
      return absl::InvalidArgumentError(absl::StrCat("--server '", conn.address,
                                                     "': empty address at position ", i + 1));
    }
    client::ClientOptions o = conn;
    o.address = servers[i];
    o.token = tokens.size() == 1 ? tokens[0] : tokens[i];
    sites.push_back(std::move(o));
  }
  MOANA_ASSIGN_OR_RETURN(v1::QueryTrajectoriesRequest q,
                         MakeQuery(stream, from_us, to_us, has_track, track, page_size, rect));
  const std::vector<client::SiteAnswer> answers = client::QueryAcrossSites(sites, q);
  std::string text;
  std::vector<std::string> failed;
  size_t total = 0;
  for (const client::SiteAnswer& a : answers) {
    if (!a.status.ok()) {
      failed.push_back(absl::StrCat(a.address, ": ", a.status.ToString()));
      std::fprintf(stderr, "moana-client: %s: %s\n", a.address.c_str(),
                   a.status.ToString().c_str());
      continue;
    }
    total += a.points.size();
    MOANA_ASSIGN_OR_RETURN(std::string block, client::FormatPoints(a.points, format));
    if (format == "table") {
      absl::StrAppend(&text, "== ", a.address, ": ", a.points.size(), " points\n", block);
      continue;
    }
    std::vector<std::string> lines = absl::StrSplit(block, '\n', absl::SkipEmpty());
    for (size_t k = 0; k < lines.size(); ++k) {
      if (k == 0) {
        if (text.empty()) absl::StrAppend(&text, "server,", lines[0], "\n");
        continue;
      }
      absl::StrAppend(&text, a.address, ",", lines[k], "\n");
    }
  }
  MOANA_RETURN_IF_ERROR(WriteOutput(text, output));
  std::fprintf(stderr, "moana-client: %zu points from %zu of %zu servers\n", total,
               answers.size() - failed.size(), answers.size());
  if (!failed.empty()) {
    return absl::UnavailableError(absl::StrCat(failed.size(), " of ", answers.size(),
                                               " servers failed: ",
                                               absl::StrJoin(failed, "; ")));
  }
  return absl::OkStatus();
}

// query / track / active: the stored-trajectory commands.
absl::Status RunQuery(const std::string& command, common::Args& args,
                      const client::ClientOptions& conn) {
  const std::string stream = args.GetString("stream", "");
  const std::string format = args.GetString("format", "table");
  const std::string output = args.GetString("output", "");
  const std::string rect = args.GetString("rect", "");
  MOANA_ASSIGN_OR_RETURN(int64_t from_us, args.GetInt("from-us", 0));
  MOANA_ASSIGN_OR_RETURN(int64_t to_us, args.GetInt("to-us", 0));
  MOANA_ASSIGN_OR_RETURN(int64_t track, args.GetInt("track", 0));
  MOANA_ASSIGN_OR_RETURN(int64_t page_size, args.GetInt("page-size", 0));
  MOANA_ASSIGN_OR_RETURN(int64_t at_us, args.GetInt("at-us", 0));
  const bool has_track = args.Has("track");
  const bool has_at = args.Has("at-us");
  MOANA_RETURN_IF_ERROR(args.CheckAllUsed());
  if (args.positionals().size() != 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("unexpected argument '", args.positionals()[1], "'"));
  }
  const std::vector<std::string> servers = absl::StrSplit(conn.address, ',');
  if (servers.size() > 1 && command != "query") {
    return absl::InvalidArgumentError(
        absl::StrCat("--server '", conn.address, "': several servers only for query"));
  }
  if (servers.size() > 1) {
    return FanOutQuery(servers, conn, stream, from_us, to_us, has_track, track, page_size,
                       rect, format, output);
  }
  MOANA_ASSIGN_OR_RETURN(std::unique_ptr<client::TrackerClient> c,
                         client::TrackerClient::Connect(conn));
  if (command == "active") {
    if (stream.empty() || !has_at) {
      return absl::InvalidArgumentError("active needs --stream ID and --at-us N");
    }
    MOANA_ASSIGN_OR_RETURN(std::vector<v1::TrackSummary> tracks, c->TracksActiveAt(stream, at_us));
    std::string text = absl::StrFormat("%6s %14s %14s %8s %7s\n", "track", "first_us", "last_us",
                                       "state", "points");
    for (const v1::TrackSummary& t : tracks) {
      absl::StrAppend(&text, absl::StrFormat("%6d %14d %14d %8s %7d\n", t.track_id(),
                                             t.first_seen_us(), t.last_seen_us(),
                                             t.state() == v1::TRACK_STATE_ACTIVE ? "active"
                                             : t.state() == v1::TRACK_STATE_LOST ? "lost"
                                                                                 : "deleted",
                                             t.length()));
    }
    return WriteOutput(text, output);
  }
  std::vector<v1::TrackPoint> points;
  if (command == "track") {
    if (stream.empty() || !has_track) {
      return absl::InvalidArgumentError("track needs --stream ID and --track N");
    }
    MOANA_ASSIGN_OR_RETURN(v1::GetTrackResponse r, c->GetTrack(stream, track));
    points.assign(r.points().begin(), r.points().end());
  } else {
    MOANA_ASSIGN_OR_RETURN(v1::QueryTrajectoriesRequest q,
                           MakeQuery(stream, from_us, to_us, has_track, track, page_size, rect));
    MOANA_ASSIGN_OR_RETURN(points, c->QueryAllPoints(q));
  }
  MOANA_ASSIGN_OR_RETURN(std::string text, client::FormatPoints(points, format));
  MOANA_RETURN_IF_ERROR(WriteOutput(text, output));
  if (!output.empty() && output != "-") {
    std::fprintf(stderr, "moana-client: wrote %zu points to %s\n", points.size(), output.c_str());
  }
  return absl::OkStatus();
}

absl::Status Run(const std::string& command, common::Args& args) {
  client::ClientOptions conn;
  conn.address = args.GetString("server", conn.address);
  conn.token = args.GetString("token", "");
  conn.tls_root_ca_file = args.GetString("tls-ca", "");
  conn.tls_client_cert_file = args.GetString("tls-cert", "");
  conn.tls_client_key_file = args.GetString("tls-key", "");
  conn.tls_server_name = args.GetString("tls-server-name", "");
  const auto& pos = args.positionals();

  if (command == "replay") {
    client::ReplayOptions replay;
    MOANA_RETURN_IF_ERROR(cli::ApplyTrackerFlags(args, replay.tracker));
    replay.stream_id = args.GetString("stream-id", "");
    replay.site = args.GetString("site", "");
    replay.calib = args.GetString("calib", "");
    replay.realtime = args.GetBool("realtime");
    replay.send_images = !args.GetBool("no-images");
    replay.send_crops = args.GetBool("crops");
    if (replay.send_crops && !replay.send_images) {
      return absl::InvalidArgumentError("--crops and --no-images: give one or the other");
    }
    replay.close_at_end = !args.GetBool("keep-open");
    replay.progress = !args.GetBool("quiet");
    MOANA_ASSIGN_OR_RETURN(replay.reconnect_timeout_s, args.GetDouble("reconnect", 0));
    if (!(replay.reconnect_timeout_s >= 0)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "--reconnect ", replay.reconnect_timeout_s, ": must be >= 0 seconds (0: off)"));
    }
    const std::string output = args.GetString("output", "");
    MOANA_RETURN_IF_ERROR(args.CheckAllUsed());
    if (pos.size() != 2) return absl::InvalidArgumentError("replay needs one SEQ_DIR");
    if (output.empty()) return absl::InvalidArgumentError("missing -o RESULT.txt");
    MOANA_ASSIGN_OR_RETURN(core::Sequence seq, core::LoadSequence(pos[1]));
    MOANA_ASSIGN_OR_RETURN(std::unique_ptr<client::TrackerClient> c,
                           client::TrackerClient::Connect(conn));
    MOANA_ASSIGN_OR_RETURN(client::ReplayResult r, client::ReplaySequence(*c, seq, replay));
    MOANA_RETURN_IF_ERROR(core::WriteMotFile(output, r.rows));
    std::vector<double> lat = r.reply_latency_s;
    std::sort(lat.begin(), lat.end());
    auto pct = [&](double q) {
      return lat.empty() ? 0.0 : lat[std::min(lat.size() - 1, static_cast<size_t>(q * lat.size()))];
    };
    std::fprintf(stderr,
                 "moana-client: %s %s: %lld frames (%lld rejected) in %.2f s (%.1f fps), "
                 "reply p50 %.1f ms p99 %.1f ms, %.0f bytes per frame sent; wrote %zu rows to %s\n",
                 r.opened.resumed() ? "resumed" : "new", r.opened.stream_id().c_str(),
                 static_cast<long long>(r.frames_sent), static_cast<long long>(r.frames_rejected),
                 r.seconds, r.frames_sent / std::max(r.seconds, 1e-9), pct(0.5) * 1e3,
                 pct(0.99) * 1e3,
                 static_cast<double>(r.frame_bytes_sent) / std::max<int64_t>(r.frames_sent, 1),
                 r.rows.size(), output.c_str());
    if (r.open_retries > 0) {
      std::fprintf(stderr, "moana-client: %d opens retried after a transient refusal\n",
                   r.open_retries);
    }
    if (r.reconnects > 0) {
      std::string after;
      for (int64_t f : r.resumed_after) absl::StrAppend(&after, after.empty() ? "" : ", ", f);
      std::fprintf(stderr, "moana-client: reconnected %d times; resumed after frames %s\n",
                   r.reconnects, after.c_str());
    }
    for (size_t i = 0; i < r.errors.size() && i < 5; ++i) {
      std::fprintf(stderr, "  rejected: %s\n", r.errors[i].c_str());
    }
    return absl::OkStatus();
  }
  if (command == "query" || command == "track" || command == "active") {
    return RunQuery(command, args, conn);
  }
  MOANA_RETURN_IF_ERROR(args.CheckAllUsed());
  MOANA_ASSIGN_OR_RETURN(std::unique_ptr<client::TrackerClient> c,
                         client::TrackerClient::Connect(conn));
  if (command == "streams") {
    MOANA_ASSIGN_OR_RETURN(std::vector<v1::StreamInfo> streams, c->ListStreams());
    for (const v1::StreamInfo& s : streams) PrintStream(s);
    if (streams.empty()) std::printf("(no streams)\n");
    return absl::OkStatus();
  }
  if (command == "describe" || command == "close") {
    if (pos.size() != 2) return absl::InvalidArgumentError(absl::StrCat(command, " needs STREAM_ID"));
    MOANA_ASSIGN_OR_RETURN(v1::StreamInfo s, command == "describe" ? c->DescribeStream(pos[1])
                                                                   : c->CloseStream(pos[1]));
    PrintStream(s);
    return absl::OkStatus();
  }
  if (command == "status") {
    MOANA_ASSIGN_OR_RETURN(v1::ServerStatus s, c->GetServerStatus());
    std::printf("%s", s.DebugString().c_str());
    return absl::OkStatus();
  }
  if (command == "metrics") {
    MOANA_ASSIGN_OR_RETURN(std::string text, c->GetMetrics());
    std::printf("%s", text.c_str());
    return absl::OkStatus();
  }
  return absl::InvalidArgumentError(absl::StrCat("unknown command '", command, "'"));
}

}  // namespace

int main(int argc, char** argv) {
  moana::common::Args args;
  absl::Status st = args.Parse(argc - 1, argv + 1,
                               {"realtime", "no-images", "crops", "keep-open", "quiet", "hist", "help", "version"});
  if (args.GetBool("version")) {
    std::printf("moana-client %s\n", MOANA_VERSION);
    return 0;
  }
  if (args.GetBool("help") || (st.ok() && args.positionals().empty())) {
    Usage();
    return args.GetBool("help") ? 0 : 2;
  }
  if (st.ok()) st = Run(args.positionals()[0], args);
  if (!st.ok()) {
    std::fprintf(stderr, "moana-client: %s (%s)\n", std::string(st.message()).c_str(),
                 absl::StatusCodeToString(st.code()).c_str());
    return absl::IsInvalidArgument(st) ? 2 : 1;
  }
  return 0;
}
