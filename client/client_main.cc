// moana-client: the user's tool for a MOANA tracking server.
//
//   moana-client replay SEQ_DIR --server ADDR [--stream-id ID] [--realtime]
//                [--no-images] [--calib FILE|det|none] [--keep-open] [--quiet]
//                [connection flags] [tracker flags] -o RESULT.txt
//   moana-client streams|status|metrics --server ADDR [connection flags]
//   moana-client describe|close STREAM_ID --server ADDR [connection flags]
// Connection flags: --token T, --tls-ca FILE [--tls-cert FILE --tls-key FILE]
// [--tls-server-name NAME].
#include <algorithm>
#include <cstdio>
#include <string>

#include "absl/strings/str_cat.h"
#include "client/tracker_client.h"
#include "core/cli/track_command.h"
#include "core/common/args.h"
#include "core/common/status_macros.h"

namespace {

using namespace moana;  // NOLINT: a small main

void Usage() {
  std::fprintf(stderr,
               "usage: moana-client replay SEQ_DIR --server ADDR -o RESULT.txt [--stream-id ID]\n"
               "                    [--realtime] [--no-images] [--calib FILE|det|none]\n"
               "                    [--keep-open] [--quiet] [tracker flags]\n"
               "       moana-client streams|status|metrics --server ADDR\n"
               "       moana-client describe|close STREAM_ID --server ADDR\n"
               "connection: --token T --tls-ca FILE [--tls-cert F --tls-key F] "
               "[--tls-server-name N]\n"
               "tracker flags:\n%s",
               cli::TrackerFlagsHelp().c_str());
}

void PrintStream(const v1::StreamInfo& s) {
  std::printf("%-24s site=%s camera=%s %s frames=%lld errors=%lld last=%lld active=%lld "
              "lost=%lld tracks=%lld%s\n",
              s.stream_id().c_str(), s.site().c_str(), s.camera_id().c_str(),
              s.attached() ? "attached" : absl::StrCat("idle ", s.idle_seconds(), "s").c_str(),
              static_cast<long long>(s.frames()), static_cast<long long>(s.frame_errors()),
              static_cast<long long>(s.last_frame_index()),
              static_cast<long long>(s.active_targets()), static_cast<long long>(s.lost_targets()),
              static_cast<long long>(s.confirmed_total()), s.has_camera() ? " 3d" : " 2d");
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
    replay.close_at_end = !args.GetBool("keep-open");
    replay.progress = !args.GetBool("quiet");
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
                 "reply p50 %.1f ms p99 %.1f ms; wrote %zu rows to %s\n",
                 r.opened.resumed() ? "resumed" : "new", r.opened.stream_id().c_str(),
                 static_cast<long long>(r.frames_sent), static_cast<long long>(r.frames_rejected),
                 r.seconds, r.frames_sent / std::max(r.seconds, 1e-9), pct(0.5) * 1e3,
                 pct(0.99) * 1e3, r.rows.size(), output.c_str());
    for (size_t i = 0; i < r.errors.size() && i < 5; ++i) {
      std::fprintf(stderr, "  rejected: %s\n", r.errors[i].c_str());
    }
    return absl::OkStatus();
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
                               {"realtime", "no-images", "keep-open", "quiet", "hist", "help"});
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
