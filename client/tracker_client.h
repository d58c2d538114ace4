// Client library of the MOANA tracking service: a channel with TLS and the
// access token, the unary RPCs, a synchronous Track stream, and the replay of
// a MOTChallenge sequence folder (what `moana-client replay` runs).
//
//   ClientOptions options;
//   options.address = "127.0.0.1:50051";
//   MOANA_ASSIGN_OR_RETURN(std::unique_ptr<TrackerClient> client, TrackerClient::Connect(options));
//   MOANA_ASSIGN_OR_RETURN(core::Sequence seq, core::LoadSequence("data/SYNTH-CI"));
//   ReplayOptions replay;
//   MOANA_ASSIGN_OR_RETURN(ReplayResult result, ReplaySequence(*client, seq, replay));
//   MOANA_RETURN_IF_ERROR(core::WriteMotFile("result.txt", result.rows));
//
// Thread-safety: TrackerClient is thread-safe (several replays may share one);
// a TrackStream is used by one thread at a time, except Cancel().
#ifndef MOANA_CLIENT_TRACKER_CLIENT_H_
#define MOANA_CLIENT_TRACKER_CLIENT_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/mot/mot_io.h"
#include "core/tracker/tracker.h"
#include "grpcpp/grpcpp.h"
#include "moana/v1/tracker.grpc.pb.h"

namespace moana::client {

struct ClientOptions {
  std::string address = "127.0.0.1:50051";  // host:port
  std::string token;                        // sent as "authorization: Bearer <token>"
  // TLS: set tls_root_ca_file (the server's CA) to use TLS; a client
  // certificate and key for servers that ask for one.
  std::string tls_root_ca_file;
  std::string tls_client_cert_file;
  std::string tls_client_key_file;
  std::string tls_server_name;  // overrides the name checked in the certificate
  double rpc_timeout_s = 30;    // deadline of each unary RPC
};

// The one place where grpc::Status becomes absl::Status (same code, same message).
absl::Status FromGrpcStatus(const grpc::Status& status);

// Every per-stream field of `options` set explicitly (the server then uses
// exactly these, whatever its defaults): proto::TrackerOptionsToProto.
// frame_rate_hz travels in OpenStream; export_galleries is the server's.
v1::TrackerOptions TrackerOptionsToProto(const core::TrackerOptions& options);

class TrackStream;

class TrackerClient {
 public:
  // Creates the channel (does not wait for it). NOT_FOUND for a TLS file.
  static absl::StatusOr<std::unique_ptr<TrackerClient>> Connect(const ClientOptions& options);

  absl::StatusOr<std::vector<v1::StreamInfo>> ListStreams();
  absl::StatusOr<v1::StreamInfo> DescribeStream(const std::string& stream_id);
  absl::StatusOr<v1::StreamInfo> CloseStream(const std::string& stream_id);
  absl::StatusOr<v1::ServerStatus> GetServerStatus();
  absl::StatusOr<std::string> GetMetrics();

  // Stored trajectories (servers started with --db). One page as the server
  // returns it; QueryAllPoints follows next_page_token until the last page
  // (the request's page_token is the starting point) and returns every
  // point, ordered by (timestamp, stream, track id).
  absl::StatusOr<v1::QueryTrajectoriesResponse> QueryTrajectories(
      const v1::QueryTrajectoriesRequest& request);
  absl::StatusOr<std::vector<v1::TrackPoint>> QueryAllPoints(v1::QueryTrajectoriesRequest request);
  absl::StatusOr<v1::GetTrackResponse> GetTrack(const std::string& stream_id, int64_t track_id);
  absl::StatusOr<std::vector<v1::TrackSummary>> TracksActiveAt(const std::string& stream_id,
                                                               int64_t timestamp_us);
  absl::StatusOr<std::vector<v1::GalleryEntry>> GetGallery(const std::string& stream_id,
                                                           int64_t track_id);

  // Starts a Track call and sends `open`; the server's StreamOpened is in
  // the returned stream's opened(). A refused open is the call's status
  // (INVALID_ARGUMENT, PERMISSION_DENIED, RESOURCE_EXHAUSTED, ABORTED, ...).
  absl::StatusOr<std::unique_ptr<TrackStream>> OpenStream(const v1::OpenStream& open);

  v1::TrackerService::Stub& stub() { return *stub_; }
  const ClientOptions& options() const { return options_; }

 private:
  TrackerClient(const ClientOptions& options, std::shared_ptr<grpc::Channel> channel);
  void Prepare(grpc::ClientContext* context, bool deadline) const;
  friend class TrackStream;

  ClientOptions options_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::TrackerService::Stub> stub_;
};

// One open Track call.
class TrackStream {
 public:
  ~TrackStream();  // cancels the call if Finish() was not called
  const v1::StreamOpened& opened() const { return opened_; }

  // Sends one frame and waits for its reply. A rejected frame is a reply with
  // `error` set (the stream goes on); a non-OK status means the call has
  // ended and is its final status.
  absl::StatusOr<v1::FrameResult> Send(const v1::Frame& frame);
  // Sends a raw message (tests: a second open, an empty message) and waits
  // for the reply or the call's end.
  absl::StatusOr<v1::TrackResponse> SendRaw(const v1::TrackRequest& request);
  // Half-closes and returns the call's final status (OK after a clean end).
  absl::Status Finish();
  // Cancels the call; the next Send/Finish fails with CANCELLED. Any thread.
  void Cancel();

 private:
  friend class TrackerClient;
  TrackStream() = default;
  absl::Status EndWithStatus();

  std::unique_ptr<grpc::ClientContext> context_;
  std::unique_ptr<grpc::ClientReaderWriter<v1::TrackRequest, v1::TrackResponse>> call_;
  v1::StreamOpened opened_;
  bool finished_ = false;
  absl::Status final_status_;
};

// Output formats of `moana-client query`: "table" (aligned columns, a
// header), "csv" (a header, then one line per point), "json" (JSON Lines:
// one TrackPoint object per line), "mot" (MOTChallenge result rows sorted by
// frame then track, as `moana track` writes them). Points print in the given
// order; interpolated ones are marked ("interp" column / field). Returns
// INVALID_ARGUMENT naming `format` for another name.
absl::StatusOr<std::string> FormatPoints(const std::vector<v1::TrackPoint>& points,
                                         const std::string& format);

// Sorts points by frame, then track id, and converts them into result rows
// exactly as `moana track` does (world columns only with a camera).
std::vector<core::MotRow> PointsToRows(std::vector<v1::TrackPoint> points);

// One site's answer to a query fanned out across sites.
struct SiteAnswer {
  std::string address;
  absl::Status status;                 // OK, or why this site answered nothing
  std::vector<v1::TrackPoint> points;  // every page (QueryAllPoints)
};

// Sends `request` to every site at once (operators run one moana-server per
// site; N sites are N servers): one connection and one thread per site, the
// answers in the order of `sites`. A site that is down or refuses does not
// stop the others: its answer carries the error and no points.
std::vector<SiteAnswer> QueryAcrossSites(const std::vector<ClientOptions>& sites,
                                         const v1::QueryTrajectoriesRequest& request);

struct ReplayOptions {
  std::string stream_id;   // empty: the sequence's name
  std::string camera_id;   // empty: the sequence's name
  std::string site;        // empty: the token's site
  // As `moana track --calib`: "" (SEQ/calib/, else det.txt world columns),
  // a file, "det", or "none".
  std::string calib;
  bool realtime = false;     // pace frames at the sequence's frame rate
  bool send_images = true;   // false: motion-only, no image bytes sent
  // Crops mode (with send_images): decode each frame here and send every
  // detection's template patch (core::MakeCrops, Detection.crop) instead of
  // the frame: the result equals `moana track --crops`.
  bool send_crops = false;
  // With send_crops: the crops to send, [frame - 1][detection] as
  // core::CropBytes makes them, instead of decoding each frame again (a load
  // generator replaying one sequence on many streams). Not owned; null: made
  // per frame.
  const std::vector<std::vector<std::string>>* precomputed_crops = nullptr;
  core::TrackerOptions tracker = core::TrackerOptions::Tuned();  // frame_rate_hz from the sequence
  bool progress = false;     // one-line progress on stderr
  bool close_at_end = true;  // CloseStream after the last frame
  int64_t stop_after_frames = 0;  // > 0: stop (half-close) after sending this many
  // > 0: when the open is refused, or the call ends, with a transient
  // status (IsTransientTrackStatus: the server is restarting, has crashed,
  // cannot be reached, still holds the stream for a call being torn down, is
  // full for now), open the stream again with bounded exponential backoff
  // (RetryBackoffSeconds), retrying for up to this many seconds, and go on
  // after the frame the server says it has (StreamOpened.last_frame_index):
  // after a graceful restart that is the last frame it answered, after a
  // crash its newest snapshot. Replies to frames after it are dropped from
  // the result (those frames are sent and answered again), so the result is
  // that of an uninterrupted run. A final status (INVALID_ARGUMENT,
  // PERMISSION_DENIED, UNAUTHENTICATED, FAILED_PRECONDITION, ...) is never
  // retried. 0: the replay fails with the first non-OK status.
  double reconnect_timeout_s = 0;
  // Called before each frame is sent (again for a frame resent after a
  // reconnect); returning false cancels the call (tests).
  std::function<bool(int64_t frame_index)> before_frame;
  // Called (with reconnect_timeout_s) for each refused open that is retried:
  // the refusal and the number of the retry (1, 2, ...), before the backoff
  // (tests, logs).
  std::function<void(const absl::Status& status, int retry)> on_retry;
};

// Where a Track call's status came from: the open (the call ended before
// StreamOpened) or a later frame (the call ended after the stream opened).
enum class TrackPhase { kOpen, kFrames };

// The statuses a reconnecting replay treats as transient (the stream is
// opened again and resumed after the server's last frame); every other
// status is final and ends the replay.
//
//   UNAVAILABLE        open and frames: the server is shutting down,
//                      starting, unreachable or cannot read its store.
//   DEADLINE_EXCEEDED  open and frames: the server ended a call whose reply
//                      waited too long for the client (write_timeout_s; the
//                      stream is detached and resumable), or the open did
//                      not complete in time.
//   ABORTED            open only: the stream is still attached to another
//                      Track call (e.g. this client's previous call, which
//                      the server is still tearing down) or is being closed;
//                      both end by themselves. A call that ends with ABORTED
//                      after the open (the stream was closed by CloseStream
//                      under it) is final: the stream is gone.
//   RESOURCE_EXHAUSTED open only, and only with the server's retry hint
//                      (trailing metadata kRetryAfterMetadata, RetryAfterMs
//                      >= 0): max_streams or max_streams_per_site is full for
//                      now. Without the hint (a message over a size limit)
//                      it is final.
//
// Never transient: OK, CANCELLED, UNKNOWN, INVALID_ARGUMENT, NOT_FOUND,
// ALREADY_EXISTS, PERMISSION_DENIED, UNAUTHENTICATED, FAILED_PRECONDITION,
// OUT_OF_RANGE, UNIMPLEMENTED, INTERNAL, DATA_LOSS.
bool IsTransientTrackStatus(const absl::Status& status, TrackPhase phase);

// The server's retry hint: the trailing metadata "moana-retry-after-ms" of a
// refused call, which TrackStream / OpenStream carry into the status as the
// payload kRetryAfterPayload. Milliseconds, or -1 when there is none.
inline constexpr char kRetryAfterMetadata[] = "moana-retry-after-ms";
inline constexpr char kRetryAfterPayload[] = "type.moana/retry-after-ms";
int64_t RetryAfterMs(const absl::Status& status);

// The wait before retry number `retry` (1, 2, ...) of a refused open:
// 100 ms doubling per retry up to 2 s, at least the server's hint (capped at
// 10 s). ReplaySequence spreads it by +-20 % (never below the hint), and
// retries only within its reconnect_timeout_s.
double RetryBackoffSeconds(int retry, int64_t retry_after_ms);

struct ReplayResult {
  std::vector<core::MotRow> rows;       // sorted as `moana track` writes them
  std::vector<v1::TrackPoint> points;   // as received
  v1::StreamOpened opened;
  int64_t frames_sent = 0;
  int64_t frames_rejected = 0;          // replies with an error
  int64_t frame_bytes_sent = 0;         // serialized Frame messages, summed
  std::vector<std::string> errors;      // their messages
  std::vector<double> reply_latency_s;  // per frame: send to reply
  int reconnects = 0;                   // calls re-opened after a transient end
  int open_retries = 0;                 // opens retried after a transient refusal
  // Per reconnect: the frame the server resumed after (0: it started the
  // stream afresh, e.g. one closed on shutdown; the replay then began again
  // at frame 1).
  std::vector<int64_t> resumed_after;
  double seconds = 0;
  bool has_camera = false;
  // The check dropped the stream's camera: `rows` are 2D throughout, as
  // `moana track` writes them (`points` keep the ground the server sent).
  bool camera_dropped = false;
};

// Streams the loaded sequence into the server (frames 1..seqLength, the
// image files' bytes as they are on disk or, with send_crops, the crops of
// the decoded frames, timestamps (f - 1) / frameRate),
// and collects the returned points. Resumes after the server's last frame
// when the stream id already has a session (or a stored one after a server
// restart), and with reconnect_timeout_s across a server restart during the
// replay. Errors: the sequence's (camera, missing frame), or the call's
// final status when it ends early (a transient one only once reconnecting
// has failed for reconnect_timeout_s).
absl::StatusOr<ReplayResult> ReplaySequence(TrackerClient& client, const core::Sequence& seq,
                                            const ReplayOptions& options);

}  // namespace moana::client

#endif  // MOANA_CLIENT_TRACKER_CLIENT_H_
