#include "client/tracker_client.h"

#include <algorithm>
#include <chrono>
#include <functional>
#include <optional>
#include <random>
#include <thread>

#include "absl/strings/cord.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "google/protobuf/util/json_util.h"
#include "core/appearance/crops.h"
#include "core/cli/track_command.h"
#include "core/common/file_io.h"
#include "core/common/status_macros.h"
#include "core/common/progress.h"
#include "opencv2/imgcodecs.hpp"
#include "proto/tracker_options_proto.h"

namespace moana::client {
namespace {

using Clock = std::chrono::steady_clock;

// Crops mode: decodes the frame at `path` as `moana track --crops` does and
// puts each detection's patch into its crop.
absl::Status AddCrops(const core::FeatureExtractor& crop_maker, const std::string& path,
                      v1::Frame* frame) {
  cv::Mat image;
  try {
    image = cv::imread(path, cv::IMREAD_COLOR);
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": cannot decode: ", e.what()));
  }
  if (image.empty()) return absl::NotFoundError(absl::StrCat(path, ": missing or unreadable frame"));
  std::vector<core::Detection> detections;
  detections.reserve(frame->detections_size());
  for (const v1::Detection& d : frame->detections()) {
    detections.push_back({{d.box().left(), d.box().top(), d.box().width(), d.box().height()},
                          d.score(), d.has_class_id() ? d.class_id() : -1});
  }
  absl::StatusOr<std::vector<cv::Mat>> crops = core::MakeCrops(crop_maker, image, detections);
  if (!crops.ok()) {
    return absl::Status(crops.status().code(), absl::StrCat(path, ": ", crops.status().message()));
  }
  for (int i = 0; i < frame->detections_size(); ++i) {
    frame->mutable_detections(i)->set_crop(core::CropBytes((*crops)[i]));
  }
  return absl::OkStatus();
}

// `status` with the server's retry hint (trailing metadata
// kRetryAfterMetadata of the ended call in `context`) as its payload.
absl::Status WithRetryHint(absl::Status status, const grpc::ClientContext& context) {
  if (status.ok()) return status;
  const auto& trailing = context.GetServerTrailingMetadata();
  auto it = trailing.find(kRetryAfterMetadata);
  if (it == trailing.end()) return status;
  int64_t ms = -1;
  if (absl::SimpleAtoi(absl::string_view(it->second.data(), it->second.size()), &ms) && ms >= 0) {
    status.SetPayload(kRetryAfterPayload, absl::Cord(absl::StrCat(ms)));
  }
  return status;
}

// A factor in [0.8, 1.2): spreads the retries of many clients refused at
// once (a server restart) so that they do not come back in lockstep.
double Jitter() {
  thread_local std::minstd_rand random(static_cast<unsigned>(
      std::hash<std::thread::id>()(std::this_thread::get_id()) ^
      static_cast<size_t>(Clock::now().time_since_epoch().count())));
  return std::uniform_real_distribution<double>(0.8, 1.2)(random);
}

}  // namespace

bool IsTransientTrackStatus(const absl::Status& status, TrackPhase phase) {
  switch (status.code()) {
    case absl::StatusCode::kUnavailable:
    case absl::StatusCode::kDeadlineExceeded:
      return true;
    case absl::StatusCode::kAborted:
      return phase == TrackPhase::kOpen;
    case absl::StatusCode::kResourceExhausted:
      return phase == TrackPhase::kOpen && RetryAfterMs(status) >= 0;
    default:
      return false;
  }
}

int64_t RetryAfterMs(const absl::Status& status) {
  const auto hint = status.GetPayload(kRetryAfterPayload);
  int64_t ms = -1;
  if (!hint.has_value() || !absl::SimpleAtoi(std::string(*hint), &ms) || ms < 0) return -1;
  return ms;
}

double RetryBackoffSeconds(int retry, int64_t retry_after_ms) {
  double seconds = 0.1;
  for (int i = 1; i < retry && seconds < 2.0; ++i) seconds *= 2;
  seconds = std::min(seconds, 2.0);
  if (retry_after_ms >= 0) seconds = std::max(seconds, std::min(10.0, retry_after_ms / 1000.0));
  return seconds;
}

absl::Status FromGrpcStatus(const grpc::Status& status) {
  if (status.ok()) return absl::OkStatus();
  return absl::Status(static_cast<absl::StatusCode>(status.error_code()), status.error_message());
}

v1::TrackerOptions TrackerOptionsToProto(const core::TrackerOptions& o) {
  return proto::TrackerOptionsToProto(o);
}

// ------------------------------------------------------------ TrackerClient

absl::StatusOr<std::unique_ptr<TrackerClient>> TrackerClient::Connect(const ClientOptions& options) {
  std::shared_ptr<grpc::ChannelCredentials> creds = grpc::InsecureChannelCredentials();
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(64 << 20);
  args.SetMaxSendMessageSize(-1);
  // After a server restart the channel reconnects within a second or so
  // rather than gRPC's default backoff of up to two minutes, so a replay
  // that reconnects (ReplayOptions::reconnect_timeout_s) resumes promptly.
  // Not GRPC_ARG_MIN_RECONNECT_BACKOFF_MS: gRPC also takes it as the timeout
  // of each connection attempt (20 s), and a short one fails connections
  // on a loaded machine.
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, 100);
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, 1000);
  if (!options.tls_root_ca_file.empty()) {
    grpc::SslCredentialsOptions ssl;
    absl::StatusOr<std::string> ca = common::ReadFile(options.tls_root_ca_file);
    if (!ca.ok()) return ca.status();
    ssl.pem_root_certs = *ca;
    if (!options.tls_client_cert_file.empty()) {
      absl::StatusOr<std::string> cert = common::ReadFile(options.tls_client_cert_file);
      if (!cert.ok()) return cert.status();
      absl::StatusOr<std::string> key = common::ReadFile(options.tls_client_key_file);
      if (!key.ok()) return key.status();
      ssl.pem_cert_chain = *cert;
      ssl.pem_private_key = *key;
    }
    creds = grpc::SslCredentials(ssl);
    if (!options.tls_server_name.empty()) {
      args.SetSslTargetNameOverride(options.tls_server_name);
    }
  }
  std::shared_ptr<grpc::Channel> channel =
      grpc::CreateCustomChannel(options.address, creds, args);
  return std::unique_ptr<TrackerClient>(new TrackerClient(options, std::move(channel)));
}

TrackerClient::TrackerClient(const ClientOptions& options, std::shared_ptr<grpc::Channel> channel)
    : options_(options),
      channel_(std::move(channel)),
      stub_(v1::TrackerService::NewStub(channel_)) {}

void TrackerClient::Prepare(grpc::ClientContext* context, bool deadline) const {
  if (!options_.token.empty()) {
    context->AddMetadata("authorization", absl::StrCat("Bearer ", options_.token));
  }
  if (deadline) {
    context->set_deadline(std::chrono::system_clock::now() +
                          std::chrono::milliseconds(
                              static_cast<int64_t>(options_.rpc_timeout_s * 1000)));
  }
}

absl::StatusOr<std::vector<v1::StreamInfo>> TrackerClient::ListStreams() {
  grpc::ClientContext context;
  Prepare(&context, true);
  v1::ListStreamsResponse response;
  absl::Status st = FromGrpcStatus(stub_->ListStreams(&context, {}, &response));
  if (!st.ok()) return st;
  return std::vector<v1::StreamInfo>(response.streams().begin(), response.streams().end());
}

absl::StatusOr<v1::StreamInfo> TrackerClient::DescribeStream(const std::string& stream_id) {
  grpc::ClientContext context;
  Prepare(&context, true);
  v1::DescribeStreamRequest request;
  request.set_stream_id(stream_id);
  v1::StreamInfo response;
  absl::Status st = FromGrpcStatus(stub_->DescribeStream(&context, request, &response));
  if (!st.ok()) return st;
  return response;
}

absl::StatusOr<v1::StreamInfo> TrackerClient::CloseStream(const std::string& stream_id) {
  grpc::ClientContext context;
  Prepare(&context, true);
  v1::CloseStreamRequest request;
  request.set_stream_id(stream_id);
  v1::CloseStreamResponse response;
  absl::Status st = FromGrpcStatus(stub_->CloseStream(&context, request, &response));
  if (!st.ok()) return st;
  return response.stream();
}

absl::StatusOr<v1::ServerStatus> TrackerClient::GetServerStatus() {
  grpc::ClientContext context;
  Prepare(&context, true);
  v1::ServerStatus response;
  absl::Status st = FromGrpcStatus(stub_->GetServerStatus(&context, {}, &response));
  if (!st.ok()) return st;
  return response;
}

absl::StatusOr<std::string> TrackerClient::GetMetrics() {
  grpc::ClientContext context;
  Prepare(&context, true);
  v1::GetMetricsResponse response;
  absl::Status st = FromGrpcStatus(stub_->GetMetrics(&context, {}, &response));
  if (!st.ok()) return st;
  return response.prometheus_text();
}

absl::StatusOr<v1::QueryTrajectoriesResponse> TrackerClient::QueryTrajectories(
    const v1::QueryTrajectoriesRequest& request) {
  grpc::ClientContext context;
  Prepare(&context, true);
  v1::QueryTrajectoriesResponse response;
  absl::Status st = FromGrpcStatus(stub_->QueryTrajectories(&context, request, &response));
  if (!st.ok()) return st;
  return response;
}

absl::StatusOr<std::vector<v1::TrackPoint>> TrackerClient::QueryAllPoints(
    v1::QueryTrajectoriesRequest request) {
  std::vector<v1::TrackPoint> points;
  for (;;) {
    absl::StatusOr<v1::QueryTrajectoriesResponse> page = QueryTrajectories(request);
    if (!page.ok()) return page.status();
    for (v1::TrackPoint& p : *page->mutable_points()) points.push_back(std::move(p));
    if (page->next_page_token().empty()) return points;
    request.set_page_token(page->next_page_token());
  }
}

absl::StatusOr<v1::GetTrackResponse> TrackerClient::GetTrack(const std::string& stream_id,
                                                             int64_t track_id) {
  grpc::ClientContext context;
  Prepare(&context, true);
  v1::GetTrackRequest request;
  request.set_stream_id(stream_id);
  request.set_track_id(track_id);
  v1::GetTrackResponse response;
  absl::Status st = FromGrpcStatus(stub_->GetTrack(&context, request, &response));
  if (!st.ok()) return st;
  return response;
}

absl::StatusOr<std::vector<v1::TrackSummary>> TrackerClient::TracksActiveAt(
    const std::string& stream_id, int64_t timestamp_us) {
  grpc::ClientContext context;
  Prepare(&context, true);
  v1::TracksActiveAtRequest request;
  request.set_stream_id(stream_id);
  request.set_timestamp_us(timestamp_us);
  v1::TracksActiveAtResponse response;
  absl::Status st = FromGrpcStatus(stub_->TracksActiveAt(&context, request, &response));
  if (!st.ok()) return st;
  return std::vector<v1::TrackSummary>(response.tracks().begin(), response.tracks().end());
}

absl::StatusOr<std::vector<v1::GalleryEntry>> TrackerClient::GetGallery(
    const std::string& stream_id, int64_t track_id) {
  grpc::ClientContext context;
  Prepare(&context, true);
  v1::GetGalleryRequest request;
  request.set_stream_id(stream_id);
  request.set_track_id(track_id);
  v1::GetGalleryResponse response;
  absl::Status st = FromGrpcStatus(stub_->GetGallery(&context, request, &response));
  if (!st.ok()) return st;
  return std::vector<v1::GalleryEntry>(response.entries().begin(), response.entries().end());
}

absl::StatusOr<std::unique_ptr<TrackStream>> TrackerClient::OpenStream(const v1::OpenStream& open) {
  std::unique_ptr<TrackStream> stream(new TrackStream());
  stream->context_ = std::make_unique<grpc::ClientContext>();
  Prepare(stream->context_.get(), false);
  stream->call_ = stub_->Track(stream->context_.get());
  v1::TrackRequest request;
  *request.mutable_open() = open;
  absl::StatusOr<v1::TrackResponse> response = stream->SendRaw(request);
  if (!response.ok()) return response.status();
  if (!response->has_opened()) {
    stream->Cancel();
    return absl::InternalError("Track: the reply to 'open' is not 'opened'");
  }
  stream->opened_ = response->opened();
  return stream;
}

// -------------------------------------------------------------- TrackStream

TrackStream::~TrackStream() {
  if (!finished_ && context_ != nullptr) {
    context_->TryCancel();
    call_->Finish();
  }
}

absl::Status TrackStream::EndWithStatus() {
  if (!finished_) {
    finished_ = true;
    final_status_ = WithRetryHint(FromGrpcStatus(call_->Finish()), *context_);
    if (final_status_.ok()) {
      final_status_ = absl::UnknownError("Track: the server ended the call without a reply");
    }
  }
  return final_status_;
}

absl::StatusOr<v1::TrackResponse> TrackStream::SendRaw(const v1::TrackRequest& request) {
  if (finished_) return final_status_;
  if (!call_->Write(request)) return EndWithStatus();
  v1::TrackResponse response;
  if (!call_->Read(&response)) return EndWithStatus();
  return response;
}

absl::StatusOr<v1::FrameResult> TrackStream::Send(const v1::Frame& frame) {
  v1::TrackRequest request;
  *request.mutable_frame() = frame;
  absl::StatusOr<v1::TrackResponse> response = SendRaw(request);
  if (!response.ok()) return response.status();
  if (!response->has_frame()) return absl::InternalError("Track: the reply to a frame is not 'frame'");
  return std::move(*response->mutable_frame());
}

absl::Status TrackStream::Finish() {
  if (finished_) return final_status_;
  call_->WritesDone();
  v1::TrackResponse extra;
  while (call_->Read(&extra)) {
  }
  finished_ = true;
  final_status_ = WithRetryHint(FromGrpcStatus(call_->Finish()), *context_);
  return final_status_;
}

void TrackStream::Cancel() { context_->TryCancel(); }

// ------------------------------------------------------------------ replay

absl::StatusOr<std::string> FormatPoints(const std::vector<v1::TrackPoint>& points,
                                         const std::string& format) {
  std::string out;
  if (format == "table") {
    absl::StrAppend(&out, absl::StrFormat("%-16s %12s %7s %6s %9s %9s %8s %8s %9s %9s %6s %s\n",
                                          "stream", "time_s", "frame", "track", "left", "top",
                                          "width", "height", "ground_x", "ground_y", "conf",
                                          "flags"));
    for (const v1::TrackPoint& p : points) {
      absl::StrAppend(
          &out, absl::StrFormat(
                    "%-16s %12.6f %7d %6d %9.2f %9.2f %8.2f %8.2f %9s %9s %6.2f %s\n",
                    p.stream_id(), p.timestamp_us() / 1e6, p.frame_index(), p.track_id(),
                    p.box().left(), p.box().top(), p.box().width(), p.box().height(),
                    p.has_ground() ? absl::StrFormat("%.3f", p.ground_x_m()) : "-",
                    p.has_ground() ? absl::StrFormat("%.3f", p.ground_y_m()) : "-",
                    p.confidence(), p.interpolated() ? "interp" : ""));
    }
    return out;
  }
  if (format == "csv") {
    out = "stream_id,timestamp_us,frame,track_id,left,top,width,height,ground_x_m,ground_y_m,"
          "confidence,interpolated\n";
    for (const v1::TrackPoint& p : points) {
      absl::StrAppend(&out, p.stream_id(), ",", p.timestamp_us(), ",", p.frame_index(), ",",
                      p.track_id(), ",", p.box().left(), ",", p.box().top(), ",", p.box().width(),
                      ",", p.box().height(), ",", p.has_ground() ? absl::StrCat(p.ground_x_m()) : "",
                      ",", p.has_ground() ? absl::StrCat(p.ground_y_m()) : "", ",",
                      p.confidence(), ",", p.interpolated() ? 1 : 0, "\n");
    }
    return out;
  }
  if (format == "json") {
    google::protobuf::util::JsonPrintOptions json;
    json.always_print_primitive_fields = true;
    json.preserve_proto_field_names = true;
    for (const v1::TrackPoint& p : points) {
      std::string line;
      if (!google::protobuf::util::MessageToJsonString(p, &line, json).ok()) {
        return absl::InternalError("format json: a point could not be converted");
      }
      absl::StrAppend(&out, line, "\n");
    }
    return out;
  }
  if (format == "mot") {
    // Byte for byte what core::WriteMotFile writes for the same rows.
    for (const core::MotRow& r : PointsToRows(points)) {
      const bool world = r.world_x.has_value() && r.world_y.has_value();
      absl::StrAppend(&out, absl::StrFormat("%d,%d,%.2f,%.2f,%.2f,%.2f,%.4f,%.4f,%.4f,%.4f\n",
                                            r.frame, r.id, r.box.left, r.box.top, r.box.width,
                                            r.box.height, r.conf, world ? *r.world_x : -1.0,
                                            world ? *r.world_y : -1.0,
                                            world ? r.world_z.value_or(0.0) : -1.0));
    }
    return out;
  }
  return absl::InvalidArgumentError(
      absl::StrCat("format '", format, "': must be table, mot, csv or json"));
}

std::vector<SiteAnswer> QueryAcrossSites(const std::vector<ClientOptions>& sites,
                                         const v1::QueryTrajectoriesRequest& request) {
  std::vector<SiteAnswer> answers(sites.size());
  std::vector<std::thread> threads;
  threads.reserve(sites.size());
  for (size_t i = 0; i < sites.size(); ++i) {
    threads.emplace_back([&sites, &request, &answers, i] {
      SiteAnswer& a = answers[i];
      a.address = sites[i].address;
      absl::StatusOr<std::unique_ptr<TrackerClient>> c = TrackerClient::Connect(sites[i]);
      if (!c.ok()) {
        a.status = c.status();
        return;
      }
      absl::StatusOr<std::vector<v1::TrackPoint>> points = (*c)->QueryAllPoints(request);
      if (!points.ok()) {
        a.status = points.status();
        return;
      }
      a.points = *std::move(points);
    });
  }
  for (std::thread& t : threads) t.join();
  return answers;
}

std::vector<core::MotRow> PointsToRows(std::vector<v1::TrackPoint> points) {
  std::sort(points.begin(), points.end(), [](const v1::TrackPoint& a, const v1::TrackPoint& b) {
    return a.frame_index() != b.frame_index() ? a.frame_index() < b.frame_index()
                                              : a.track_id() < b.track_id();
  });
  std::vector<core::MotRow> rows;
  rows.reserve(points.size());
  for (const v1::TrackPoint& p : points) {
    core::MotRow row;
    row.frame = static_cast<int>(p.frame_index());
    row.id = static_cast<int>(p.track_id());
    row.box = {p.box().left(), p.box().top(), p.box().width(), p.box().height()};
    row.conf = p.confidence();
    if (p.has_ground()) {
      row.world_x = p.ground_x_m();
      row.world_y = p.ground_y_m();
      row.world_z = 0.0;
    }
    rows.push_back(row);
  }
  return rows;
}

absl::StatusOr<ReplayResult> ReplaySequence(TrackerClient& client, const core::Sequence& seq,
                                            const ReplayOptions& options) {
  core::TrackerOptions tracker = options.tracker;
  tracker.frame_rate_hz = seq.info.frame_rate;
  // The same choices as `moana track`, so the results can be compared.
  if (options.calib == "online") tracker.self_calibrate = true;
  if (options.calib == "none") tracker.self_calibrate = false;
  bool use_images = tracker.use_appearance && options.send_images && seq.has_images;
  if (!use_images) tracker.use_appearance = false;
  std::optional<core::FeatureExtractor> crop_maker;
  if (use_images && options.send_crops) crop_maker.emplace(tracker.appearance);
  std::string how;
  absl::StatusOr<std::shared_ptr<const core::Camera>> camera =
      cli::ChooseCamera(seq, options.calib, &how);
  if (!camera.ok()) return camera.status();

  v1::OpenStream open;
  open.set_stream_id(options.stream_id.empty() ? seq.info.name : options.stream_id);
  open.set_camera_id(options.camera_id.empty() ? seq.info.name : options.camera_id);
  open.set_site(options.site);
  open.set_frame_rate_hz(seq.info.frame_rate);
  open.set_image_width(seq.info.im_width);
  open.set_image_height(seq.info.im_height);
  if (*camera != nullptr) open.set_calibration((*camera)->Serialize());
  *open.mutable_options() = TrackerOptionsToProto(tracker);

  ReplayResult result;
  const auto start = Clock::now();
  const bool reconnect = options.reconnect_timeout_s > 0;
  const auto reconnect_window = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double>(options.reconnect_timeout_s));
  // Opens the stream; with `reconnect`, a transiently refused open (the
  // server is stopping, starting, or not there; the stream is still attached
  // to a call being torn down; the server is full for now) is retried with
  // backoff until the window has passed since `since`.
  auto open_stream = [&](Clock::time_point since) -> absl::StatusOr<std::unique_ptr<TrackStream>> {
    for (int retry = 1;; ++retry) {
      absl::StatusOr<std::unique_ptr<TrackStream>> s = client.OpenStream(open);
      if (s.ok() || !reconnect || !IsTransientTrackStatus(s.status(), TrackPhase::kOpen)) return s;
      const Clock::duration left = since + reconnect_window - Clock::now();
      if (left <= Clock::duration::zero()) return s;
      ++result.open_retries;
      if (options.on_retry) options.on_retry(s.status(), retry);
      // Jittered, but never sooner than the server's hint.
      const int64_t hint_ms = RetryAfterMs(s.status());
      double wait_s = RetryBackoffSeconds(retry, hint_ms) * Jitter();
      if (hint_ms >= 0) wait_s = std::max(wait_s, std::min(10.0, hint_ms / 1000.0));
      const auto wait =
          std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(wait_s));
      std::this_thread::sleep_for(std::min(wait, left));
    }
  };
  absl::StatusOr<std::unique_ptr<TrackStream>> stream = open_stream(start);
  if (!stream.ok()) return stream.status();
  result.opened = (*stream)->opened();
  result.has_camera = result.opened.has_camera();
  const std::map<int, std::vector<core::MotRow>> by_frame = core::GroupByFrame(seq.detections);
  const int first = static_cast<int>(result.opened.last_frame_index()) + 1;
  // The frame whose reply brought each point of result.points: after a
  // reconnect the replies to frames the server no longer has are dropped
  // (a reply may carry points of earlier frames, so the point's own frame
  // index cannot tell).
  std::vector<int64_t> reply_frame_of_point;
  common::Progress bar(absl::StrCat("replay ", open.stream_id()),
                       std::max(0, seq.info.seq_length - first + 1), options.progress);
  for (int f = first; f <= seq.info.seq_length; ++f) {
    if (options.stop_after_frames > 0 && result.frames_sent >= options.stop_after_frames) break;
    if (options.before_frame && !options.before_frame(f)) {
      (*stream)->Cancel();
      return absl::CancelledError(absl::StrCat("replay cancelled before frame ", f));
    }
    v1::Frame frame;
    frame.set_frame_index(f);
    frame.set_timestamp_us(static_cast<int64_t>(std::llround((f - 1) * 1e6 / seq.info.frame_rate)));
    auto it = by_frame.find(f);
    if (it != by_frame.end()) {
      for (const core::MotRow& r : it->second) {
        v1::Detection* d = frame.add_detections();
        d->mutable_box()->set_left(r.box.left);
        d->mutable_box()->set_top(r.box.top);
        d->mutable_box()->set_width(r.box.width);
        d->mutable_box()->set_height(r.box.height);
        d->set_score(r.conf);
        if (r.class_id >= 0) d->set_class_id(r.class_id);
      }
    }
    if (crop_maker && options.precomputed_crops != nullptr) {
      const std::vector<std::string>& crops = options.precomputed_crops->at(f - 1);
      if (static_cast<int>(crops.size()) != frame.detections_size()) {
        return absl::InvalidArgumentError(absl::StrCat(
            "precomputed_crops[", f - 1, "]: ", crops.size(), " crops for ",
            frame.detections_size(), " detections"));
      }
      for (int i = 0; i < frame.detections_size(); ++i) {
        frame.mutable_detections(i)->set_crop(crops[i]);
      }
    } else if (crop_maker) {
      MOANA_RETURN_IF_ERROR(AddCrops(*crop_maker, core::FramePath(seq, f), &frame));
    } else if (use_images) {
      absl::StatusOr<std::string> bytes = common::ReadFile(core::FramePath(seq, f));
      if (!bytes.ok()) {
        return absl::NotFoundError(absl::StrCat(core::FramePath(seq, f),
                                                ": missing or unreadable frame ", f));
      }
      frame.set_image(*std::move(bytes));
    }
    if (options.realtime) {
      std::this_thread::sleep_until(
          start + std::chrono::duration_cast<Clock::duration>(
                      std::chrono::duration<double>((f - first) / seq.info.frame_rate)));
    }
    const int64_t frame_bytes = static_cast<int64_t>(frame.ByteSizeLong());
    const auto t0 = Clock::now();
    absl::StatusOr<v1::FrameResult> reply = (*stream)->Send(frame);
    if (!reply.ok() && reconnect && IsTransientTrackStatus(reply.status(), TrackPhase::kFrames)) {
      // The server went away (a restart: its message says the stream is
      // kept; or a crash), or ended a call it had to give up on (the stream
      // is detached). Open the stream again and go on after the last frame
      // the server has.
      stream = open_stream(Clock::now());
      if (!stream.ok()) {
        return absl::Status(stream.status().code(),
                            absl::StrCat("frame ", f, ": reconnecting after '",
                                         reply.status().message(),
                                         "': ", stream.status().message()));
      }
      const int64_t resumed = (*stream)->opened().resumed()
                                  ? (*stream)->opened().last_frame_index()
                                  : 0;
      ++result.reconnects;
      result.resumed_after.push_back(resumed);
      size_t keep = 0;
      for (size_t i = 0; i < result.points.size(); ++i) {
        if (reply_frame_of_point[i] > resumed) continue;
        if (keep != i) {
          result.points[keep] = std::move(result.points[i]);
          reply_frame_of_point[keep] = reply_frame_of_point[i];
        }
        ++keep;
      }
      result.points.resize(keep);
      reply_frame_of_point.resize(keep);
      f = static_cast<int>(resumed);  // the loop goes on with resumed + 1
      continue;
    }
    if (!reply.ok()) {
      return absl::Status(reply.status().code(),
                          absl::StrCat("frame ", f, ": ", reply.status().message()));
    }
    result.reply_latency_s.push_back(std::chrono::duration<double>(Clock::now() - t0).count());
    ++result.frames_sent;
    result.frame_bytes_sent += frame_bytes;
    if (reply->has_error()) {
      ++result.frames_rejected;
      result.errors.push_back(reply->error().message());
    }
    for (v1::TrackPoint& p : *reply->mutable_points()) {
      result.points.push_back(std::move(p));
      reply_frame_of_point.push_back(f);
    }
    bar.Advance();
  }
  bar.Finish();
  absl::Status st = (*stream)->Finish();
  if (!st.ok()) return st;
  std::optional<v1::StreamInfo> final_info;
  if (options.close_at_end && options.stop_after_frames == 0) {
    // With `reconnect`, a server restarting just now keeps the stream: close
    // it once it is back.
    const auto since = Clock::now();
    absl::StatusOr<v1::StreamInfo> closed = client.CloseStream(open.stream_id());
    while (reconnect && absl::IsUnavailable(closed.status()) &&
           Clock::now() - since < reconnect_window) {
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
      closed = client.CloseStream(open.stream_id());
    }
    if (!closed.ok()) return closed.status();
    final_info = *std::move(closed);
  } else if (absl::StatusOr<v1::StreamInfo> info = client.DescribeStream(open.stream_id());
             info.ok()) {
    final_info = *std::move(info);
  }
  result.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  result.rows = PointsToRows(result.points);
  // As `moana track` writes them: a camera dropped at some frame leaves the
  // whole result 2D (the points before the drop were measured with the
  // camera the check refused).
  if (final_info.has_value() && final_info->camera_state() == "dropped") {
    result.camera_dropped = true;
    for (core::MotRow& row : result.rows) {
      row.world_x.reset();
      row.world_y.reset();
      row.world_z.reset();
    }
  }
  return result;
}

}  // namespace moana::client
