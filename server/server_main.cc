// moana-server: serves the MOANA tracker over gRPC for one site.
//
//   moana-server [--config FILE] [--listen HOST:PORT] [--site NAME]
//                [--token [SITE:]TOKEN]... [--tls-cert F --tls-key F [--tls-client-ca F]
//                [--require-client-cert]] [--max-streams N] [--max-frame-bytes N]
//                [--max-detections N] [--idle-timeout S] [--workers N]
//                [--max-streams-per-site N] [--detached-release-s S] [--write-timeout-s S]
//                [--shutdown-deadline S] [--stream-window-bytes N]
//                [--metrics-port P] [--metrics-address A]
//                [--db PATH] [--db-query-time-limit S] [--db-max-queue-mb N]
//                [--snapshot-every N]
//                [--close-streams-on-shutdown]
//                [--http-listen HOST:PORT|off] [--web-root DIR] [--http-threads N]
//                [--cors-origin ORIGIN[,ORIGIN...]]
//                [tracker flags: defaults for the streams' absent options]
// Flags override the config file. SIGINT / SIGTERM shut down gracefully: with
// --db the open streams are kept (final snapshot) and resume after the
// restart; --close-streams-on-shutdown closes them instead. Exit status 0.
#include <signal.h>
#include <time.h>

#include <cstdio>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/time.h"
#include "core/cli/track_command.h"
#include "core/common/args.h"
#include "core/common/status_macros.h"
#include "moana/version.h"
#include "server/moana_server.h"
#include "server/sd_notify.h"
#include "storage/track_store.h"

namespace {

using moana::server::ServerOptions;

void Usage() {
  std::fprintf(stderr,
               "usage: moana-server [--config FILE] [--listen HOST:PORT] [--site NAME]\n"
               "  --version              print the version and exit\n"
               "  --token [SITE:]TOKEN   access token (repeat with commas: a:t1,b:t2)\n"
               "  --tls-cert F --tls-key F [--tls-client-ca F] [--require-client-cert]\n"
               "  --max-streams N (64) --max-frame-bytes N (8 MiB) --max-detections N (1000)\n"
               "  --max-frame-pixels N (33554432: width x height a frame may declare)\n"
               "  --reduced-decode F (1: off; 2, 4, 8: decode JPEG frames at 1/2.. 1/F where\n"
               "                   every box still fills the appearance template; changes the\n"
               "                   output, see BENCHMARKS.md)\n"
               "  --reduced-decode-min-ratio R (1: a box at 1/f spans R x the template)\n"
               "  --idle-timeout S (300) --workers N (cores) --shutdown-deadline S (5)\n"
               "  --max-streams-per-site N (0: no limit but --max-streams): sessions one\n"
               "                         site may hold, so that it cannot take the others'\n"
               "  --detached-release-s S (30; 0: never) with --db: a stream detached this long\n"
               "                         leaves memory (and the limits); reopening restores it\n"
               "  --write-timeout-s S (30; 0: never): a reply waiting this long for a client\n"
               "                         that does not read ends its call, the stream detached\n"
               "  --stream-window-bytes N (1 MiB): flow-control window per call, what a\n"
               "                         client not reading its replies can make us buffer\n"
               "  --metrics-port P (-1: off) --metrics-address A (127.0.0.1)\n"
               "  --db PATH              trajectory database (SQLite; created when missing);\n"
               "                         without it nothing is kept and queries are refused\n"
               "  --db-query-time-limit S (2; 0: none) a database query running longer is\n"
               "                         stopped (HTTP 504, gRPC DEADLINE_EXCEEDED)\n"
               "  --db-max-queue-mb N    (256) memory bound of the database write queue;\n"
               "                         writes beyond it are refused and counted\n"
               "  --snapshot-every N     with --db: store each stream's tracker state every N\n"
               "                         frames (50; 0: off), to resume streams after a crash\n"
               "  --close-streams-on-shutdown  SIGTERM closes the open streams; without it (and\n"
               "                         with --db) they are kept at their last frame and resume\n"
               "                         when their clients reconnect after the restart\n"
               "  --http-listen HOST:PORT  web API (/api/v1), /metrics and the viewer\n"
               "                         (127.0.0.1:8080; off: none)\n"
               "  --web-root DIR         serve the viewer from DIR instead of the binary's copy\n"
               "  --http-threads N (16)  --cors-origin O[,O...]  origins allowed to call the API\n"
               "tracker flags (defaults of every stream):\n%s",
               moana::cli::TrackerFlagsHelp().c_str());
}

absl::Status ApplyFlags(moana::common::Args& args, ServerOptions* o) {
  o->http_listen_address = "127.0.0.1:8080";  // the binary's default; a library user opts in
  if (args.Has("config")) {
    MOANA_RETURN_IF_ERROR(moana::server::ApplyConfigFile(args.GetString("config", ""), o));
  }
  MOANA_RETURN_IF_ERROR(moana::server::ApplyServerFlags(args, o));
  MOANA_RETURN_IF_ERROR(moana::cli::ApplyTrackerFlags(args, o->tracker_defaults));
  MOANA_RETURN_IF_ERROR(args.CheckAllUsed());
  if (!args.positionals().empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat("unexpected argument '", args.positionals()[0], "'"));
  }
  return o->Validate();
}

void LogNotifyError(const absl::Status& st) {
  if (!st.ok()) std::fprintf(stderr, "moana-server: sd_notify: %s\n", std::string(st.message()).c_str());
}

// Blocks until SIGINT or SIGTERM (blocked in `signals`) arrives and returns
// it. With the systemd watchdog on, wakes every half period to send
// WATCHDOG=1, and stops sending once the store's writer has failed for good.
int WaitForSignal(const sigset_t& signals, moana::server::MoanaServer& server) {
  const absl::Duration every = moana::server::SdWatchdogInterval();
  if (every <= absl::ZeroDuration()) {
    int sig = 0;
    sigwait(&signals, &sig);
    return sig;
  }
  const timespec timeout = absl::ToTimespec(every);
  bool reported = false;
  while (true) {
    const int sig = sigtimedwait(&signals, nullptr, &timeout);
    if (sig > 0) return sig;
    moana::storage::TrackStore* store = server.store();
    const absl::Status writer =
        store == nullptr ? absl::OkStatus() : store->health().writer_status;
    if (writer.ok()) {
      LogNotifyError(moana::server::SdNotify("WATCHDOG=1"));
    } else if (!reported) {
      reported = true;
      std::fprintf(stderr, "moana-server: store writer failed (%s): watchdog pings stop\n",
                   std::string(writer.message()).c_str());
      LogNotifyError(moana::server::SdNotify(
          absl::StrCat("STATUS=store writer failed: ", writer.message())));
    }
  }
}

}  // namespace

int main(int argc, char** argv) {
  moana::common::Args args;
  absl::Status st = args.Parse(
      argc - 1, argv + 1, {"require-client-cert", "close-streams-on-shutdown", "hist", "help", "version"});
  if (args.GetBool("version")) {
    std::printf("moana-server %s\n", MOANA_VERSION);
    return 0;
  }
  if (args.GetBool("help")) {
    Usage();
    return 0;
  }
  ServerOptions options;
  if (st.ok()) st = ApplyFlags(args, &options);
  if (!st.ok()) {
    std::fprintf(stderr, "moana-server: %s\n", std::string(st.message()).c_str());
    Usage();
    return 2;
  }
  // Signals are taken synchronously by this thread; every other thread
  // (gRPC's, the pool's) inherits the blocked mask.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  absl::StatusOr<std::unique_ptr<moana::server::MoanaServer>> server =
      moana::server::MoanaServer::Start(options);
  if (!server.ok()) {
    std::fprintf(stderr, "moana-server: %s\n", std::string(server.status().message()).c_str());
    return 1;
  }
  std::fprintf(stderr, "moana-server: listening on port %d%s%s; %s\n", (*server)->port(),
               (*server)->metrics_port() >= 0
                   ? absl::StrCat(", metrics on http port ", (*server)->metrics_port()).c_str()
                   : "",
               (*server)->http_port() >= 0
                   ? absl::StrCat(", web API and viewer on http port ", (*server)->http_port()).c_str()
                   : "",
               options.db_path.empty()
                   ? "no database (--db): results are not kept, queries are refused"
                   : absl::StrCat("trajectory database ", options.db_path).c_str());
  // Under systemd (Type=notify) say we are ready; with WatchdogSec= keep
  // pinging while the store's writer can still write, so that a hung process
  // or a dead database gets the unit restarted. No-ops elsewhere.
  LogNotifyError(moana::server::SdNotify(
      absl::StrCat("READY=1\nSTATUS=serving on port ", (*server)->port())));
  const int sig = WaitForSignal(signals, **server);
  std::fprintf(stderr, "moana-server: signal %d: shutting down\n", sig);
  LogNotifyError(moana::server::SdNotify("STOPPING=1\nSTATUS=draining streams"));
  (*server)->Shutdown();
  return 0;
}
