// Options of the MOANA server, their defaults, and the config-file format
// read by `moana-server --config FILE`.
//
// Config file: one `key = value` per line; `#` starts a comment; keys as in
// deploy/site.example.conf:
//   site = lobby                 listen = 127.0.0.1:50051
//   token = lobby:s3cret         (repeatable; "TOKEN" alone belongs to `site`)
//   tls_cert = /etc/moana/server.crt   tls_key = ...   tls_client_ca = ...
//   tls_require_client_cert = true
//   max_streams = 64   max_frame_bytes = 8388608   max_detections = 1000
//   idle_timeout_s = 300   worker_threads = 2   shutdown_deadline_s = 5
//   max_streams_per_site = 16     (sessions one site may hold; 0: no limit)
//   detached_release_s = 30       (with a database: a detached session is
//                                  released from memory after this; 0: never)
//   write_timeout_s = 30          (a reply waiting this long for the client's
//                                  flow-control window ends the call; 0: never)
//   stream_window_bytes = 1048576  (flow-control window per call)
//   metrics_address = 127.0.0.1   metrics_port = 9464   (-1: off)
//   db_path = /var/lib/moana/lobby.db   (trajectory database; absent: none)
//   db_query_time_limit_s = 2     (one database query longer than this is
//                                  stopped: HTTP 504 / gRPC DEADLINE_EXCEEDED; 0: none)
//   db_max_queue_mb = 256         (memory bound of the store's write queue)
//   snapshot_interval_frames = 50  (tracker snapshot every N steps; 0: off)
//   close_streams_on_shutdown = false  (true: a graceful stop closes the streams)
//   http_listen = 127.0.0.1:8080  (web API and viewer; off: none)
//   http_threads = 16   http_max_live_clients = 8   live_buffer_updates = 4096
//   web_root = /srv/moana-web     (serve the viewer from disk, not the binary)
//   http_cors_origin = https://ops.example   (repeatable; none: no CORS)
//   tracker.<flag> = value       (a `moana track` flag, e.g. tracker.tau-s = 0.3:
//                                 the default of every stream's absent option)
//
//   ServerOptions options;
//   MOANA_RETURN_IF_ERROR(ApplyConfigFile("/etc/moana/site.conf", &options));
//   MOANA_RETURN_IF_ERROR(options.Validate());
#ifndef MOANA_SERVER_SERVER_OPTIONS_H_
#define MOANA_SERVER_SERVER_OPTIONS_H_

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "core/common/args.h"
#include "core/tracker/tracker.h"

namespace moana::server {

struct ServerOptions {
  // host:port; 127.0.0.1 by default so nothing is exposed without a decision.
  // Port 0 picks a free port (MoanaServer::port() tells which).
  std::string listen_address = "127.0.0.1:50051";
  // The site this process serves: streams opened without a site and without
  // a token belong to it.
  std::string site = "default";
  // Access tokens: token -> site. Empty: no authentication (any caller may
  // use any stream). Non-empty: every RPC needs "authorization: Bearer <t>".
  std::map<std::string, std::string> tokens;

  // TLS: both files set = TLS on. With a client CA, client certificates are
  // requested (and required with tls_require_client_cert).
  std::string tls_cert_file;
  std::string tls_key_file;
  std::string tls_client_ca_file;
  bool tls_require_client_cert = false;

  // Limits.
  int max_streams = 64;                     // live sessions; RESOURCE_EXHAUSTED beyond
  // Live sessions of one site (attached or detached, counted by the site
  // they belong to); RESOURCE_EXHAUSTED beyond, naming the site. So that one
  // site opening streams without end (or hanging up and reopening under new
  // ids) cannot take every one of max_streams from the others. 0: no limit
  // but max_streams (a server of one site).
  int max_streams_per_site = 0;
  int64_t max_frame_bytes = 8 << 20;        // encoded image bytes per frame
  int max_detections = 1000;                // detections per frame
  // Pixels (width x height) a frame's image header may declare; checked
  // before decoding, so a small file that declares a huge image (a
  // decompression bomb) is refused without being decoded. Also the limit on
  // open.image_width x open.image_height.
  int64_t max_frame_pixels = int64_t{32} << 20;
  // Reduced-scale decoding of full frames (not crops): a JPEG frame whose
  // every box, at 1/f of its size, still spans reduced_decode_min_ratio x
  // the appearance template is decoded at 1/f (libjpeg DCT scaling,
  // cv::IMREAD_REDUCED_COLOR_f; f the largest power of two up to
  // reduced_decode), and tracked as crops made from it (core::MakeCrops), so
  // such a stream has no camera-motion estimate. Changes the output against
  // full decoding (see BENCHMARKS.md, issue 14); 1 (the default): off.
  // 1, 2, 4 or 8.
  int reduced_decode = 1;
  double reduced_decode_min_ratio = 1.0;  // (0, 16]
  double idle_timeout_s = 300;              // an unattached session is closed after this
  // With a database: a session detached for this long is released from
  // memory (and from max_streams and max_streams_per_site) after a final
  // snapshot at its last frame is committed. It stays open in the store:
  // opening it again restores it there, exactly as an in-memory resume
  // would continue; after idle_timeout_s it is closed in the store. Without
  // a database this does nothing (the session is the only copy). 0: keep
  // detached sessions in memory for the whole idle timeout.
  double detached_release_s = 30;
  // A reply that has waited this long for the client's HTTP/2 flow-control
  // window (the client does not read) ends its Track call with
  // DEADLINE_EXCEEDED naming the stream, and the stream is detached, so that
  // it can be resumed by another call and is released or closed like any
  // detached stream. 0: wait for ever.
  double write_timeout_s = 30;
  int worker_threads = 0;                   // tracking threads; 0 = hardware concurrency
  double shutdown_deadline_s = 5;           // graceful shutdown gives streams this long
  // HTTP/2 flow-control window of each call's incoming data, fixed (gRPC's
  // bandwidth-delay probing, which grows windows to megabytes, is off): what
  // a client that sends frames faster than it reads the replies can make
  // the server buffer for one stream, beside the one frame being tracked. A
  // larger frame still arrives (the window is extended while it is read).
  // Raise it for high-latency links.
  int stream_window_bytes = 1 << 20;

  // Metrics over HTTP (GET /metrics); port -1 = off, 0 = any free port.
  std::string metrics_address = "127.0.0.1";
  int metrics_port = -1;

  // Trajectory database (SQLite file, created when missing); empty: the
  // server keeps nothing (NullResultSink) and the query RPCs answer
  // FAILED_PRECONDITION. Used by MoanaServer::Start(options).
  std::string db_path;
  // With a store: each query of the web API and the query RPCs (one store
  // call: a page of points, a track, ...) still running after this many
  // seconds is interrupted (SqliteTrackStoreOptions::query_time_limit) and
  // answered DEADLINE_EXCEEDED (HTTP 504) naming the limit; the server and
  // the other queries go on. 0: no limit.
  double db_query_time_limit_s = 2;
  // With a store: the bytes its write queue may hold (points, gallery models,
  // snapshots; SqliteTrackStoreOptions::max_queue_bytes), in MiB. Writes
  // beyond it are refused like those beyond the queue's item and point
  // bounds (RESOURCE_EXHAUSTED, counted as store write errors, the stream's
  // later snapshots not stored), so the memory stays bounded when the writer
  // falls behind.
  int64_t db_max_queue_mb = 256;
  // With a store: every this many tracked steps of a stream its tracker's
  // snapshot is stored (ResultSink::OnSnapshot), so that after a crash a
  // stream re-opened with the same id continues from the newest snapshot
  // (SessionRegistry::OpenAndAttach). 0: no periodic snapshots (a graceful
  // shutdown still stores a final one per open stream, see below).
  int snapshot_interval_frames = 50;
  // What a graceful shutdown (SIGTERM, MoanaServer::Shutdown) does with the
  // open streams. false (default), with a store: each one keeps its session
  // in the store, with a final snapshot at its last processed frame, so that
  // after the restart a client re-opening it resumes exactly there (an
  // operator's routine restart keeps every stream's track identities).
  // true: they are closed (their targets finished, the close stored), as
  // before this option existed: for decommissioning a site or a camera
  // set-up that changes with the restart, where resuming would be wrong.
  // Without a store nothing survives the process, so streams are closed
  // either way. A stream the client closed (CloseStream) is never resumed.
  bool close_streams_on_shutdown = false;

  // The web API, /metrics and the viewer (server/http/): host:port, or
  // empty / "off" for none. Empty here so that an embedding program (and a
  // test) opens no port it did not ask for; moana-server's own default is
  // 127.0.0.1:8080 (server_main.cc). Port 0 picks a free port.
  std::string http_listen_address;
  // HTTP worker threads. Every open connection and every SSE response holds
  // one, so this bounds concurrent clients.
  int http_threads = 16;
  // SSE and long-poll clients at once (< http_threads, so that queries still
  // get workers); beyond it they get 503 with Retry-After.
  int http_max_live_clients = 8;
  // Per-frame updates kept in memory for the live endpoints; a client that
  // falls further behind gets 410 and re-reads from the store.
  int live_buffer_updates = 4096;
  // Serve the viewer from this folder instead of the embedded copy.
  std::string web_root;
  // Origins allowed to call the API from their pages (CORS); empty: none.
  std::vector<std::string> http_cors_origins;

  // Defaults for the tracker options a stream's open message leaves absent.
  core::TrackerOptions tracker_defaults = core::TrackerOptions::Tuned();

  // INVALID_ARGUMENT naming the field when a value is out of range or a TLS
  // file is given without its partner.
  absl::Status Validate() const;
  // Worker threads after resolving 0.
  int ResolvedWorkerThreads() const;
  // Whether http_listen_address asks for the web server.
  bool HttpEnabled() const { return !http_listen_address.empty() && http_listen_address != "off"; }
};

// Applies `key = value` lines to `options`. INVALID_ARGUMENT naming
// `source_name`, the line number and the key for an unknown key or bad value.
absl::Status ApplyConfigText(const std::string& text, const std::string& source_name,
                             ServerOptions* options);
// Reads the file and applies it; NOT_FOUND when it cannot be read.
absl::Status ApplyConfigFile(const std::string& path, ServerOptions* options);

// Applies moana-server's option flags in `args` (--listen, --max-streams,
// ...: the same table as the config keys) over `options`; flags not given
// leave their field as it is. Neither --config nor the tracker flags.
// INVALID_ARGUMENT naming the flag for a bad value.
absl::Status ApplyServerFlags(common::Args& args, ServerOptions* options);

}  // namespace moana::server

#endif  // MOANA_SERVER_SERVER_OPTIONS_H_
