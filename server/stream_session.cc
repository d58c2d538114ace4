#include "server/stream_session.h"

#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "core/appearance/crops.h"
#include "core/common/logging.h"
#include "core/common/status_macros.h"
#include "core/tracker/tracker_options.h"
#include "opencv2/imgcodecs.hpp"
#include "server/convert.h"
#include "server/image_header.h"
#include "server/sqlite_result_sink.h"
#include "storage/quoted_input.h"

namespace moana::server {
namespace {

using Clock = std::chrono::steady_clock;

double ThreadCpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + ts.tv_nsec * 1e-9;
}

absl::Status CheckBoxField(int i, const char* field, double v, bool positive) {
  if (!std::isfinite(v) || (positive && !(v > 0))) {
    return absl::InvalidArgumentError(absl::StrCat("frame.detections[", i, "].box.", field, " is ",
                                                   v, ": must be finite",
                                                   positive ? " and > 0" : ""));
  }
  return absl::OkStatus();
}

absl::Status AccessCheck(const StreamSession& s, const std::string& caller_site) {
  if (!caller_site.empty() && caller_site != s.site()) {
    return absl::PermissionDeniedError(absl::StrCat("stream_id ", storage::QuoteInput(s.id()), " belongs to another site"));
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status CheckStreamId(const std::string& id, absl::string_view field) {
  bool ok = !id.empty() && id.size() <= 128;
  for (char c : id) {
    ok = ok && ((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                c == '.' || c == '_' || c == ':' || c == '-');
  }
  if (ok) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat(field, " ", storage::QuoteInput(id), ": must be 1 to 128 of [A-Za-z0-9._:-]"));
}

int64_t NowUnixMicros() {
  return std::chrono::duration_cast<std::chrono::microseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

absl::StatusOr<std::shared_ptr<const core::Camera>> ParseCalibrationText(const std::string& text) {
  absl::StatusOr<std::unique_ptr<core::Camera>> cam;
  if (absl::StartsWith(text, "moana-camera")) {
    cam = core::ParseCamera(text, "open.calibration");
  } else {
    // Other formats are recognised by LoadCamera from a file's content.
    char path[] = "/tmp/moana-calib-XXXXXX";
    const int fd = mkstemp(path);
    if (fd < 0) return absl::InternalError("open.calibration: cannot create a temporary file");
    const bool written = write(fd, text.data(), text.size()) == static_cast<ssize_t>(text.size());
    close(fd);
    if (written) cam = core::LoadCamera(path);
    unlink(path);
    if (!written) return absl::InternalError("open.calibration: cannot write a temporary file");
  }
  if (!cam.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("open.calibration: ", cam.status().message()));
  }
  return std::shared_ptr<const core::Camera>(std::move(*cam));
}

// ------------------------------------------------------------ StreamSession

StreamSession::StreamSession(StreamRecord record, std::unique_ptr<core::Tracker> tracker,
                             bool has_camera, int64_t max_frame_bytes, int max_detections,
                             int64_t max_frame_pixels, int reduced_decode,
                             double reduced_decode_min_ratio)
    : record_(std::move(record)),
      has_camera_(has_camera),
      max_frame_bytes_(max_frame_bytes),
      max_frame_pixels_(max_frame_pixels),
      max_detections_(max_detections),
      reduced_decode_(reduced_decode),
      reduced_decode_min_ratio_(reduced_decode_min_ratio),
      tracker_(std::move(tracker)) {
  if (reduced_decode_ > 1 && tracker_->options().use_appearance && record_.image_width > 0) {
    crop_maker_.emplace(tracker_->options().appearance);
  }
  stats_ = tracker_->Stats();
  camera_ = tracker_->camera_status();
  self_calibration_ = reported_self_calibration_ = tracker_->self_calibration();
}

std::string StreamSession::TakeSelfCalibrationChange() {
  const core::SelfCalibrationStatus now = tracker_->self_calibration();
  const core::SelfCalibrationStatus& before = reported_self_calibration_;
  if (now.state == before.state && now.attempts == before.attempts &&
      now.reason == before.reason) {
    return "";
  }
  reported_self_calibration_ = now;
  return core::SelfCalibrationText(now);
}

std::string StreamSession::camera_state() const {
  std::lock_guard<std::mutex> lock(stats_mu_);
  return core::CameraStateName(camera_.state);
}

int64_t StreamSession::last_frame_index() const {
  std::lock_guard<std::mutex> lock(stats_mu_);
  return last_frame_index_;
}

int64_t StreamSession::last_timestamp_us() const {
  std::lock_guard<std::mutex> lock(stats_mu_);
  return last_timestamp_us_;
}

bool StreamSession::SnapshotDue(int interval) {
  if (interval <= 0) return false;
  std::lock_guard<std::mutex> lock(stats_mu_);
  if (++steps_since_snapshot_ < interval) return false;
  steps_since_snapshot_ = 0;
  return true;
}

std::string StreamSession::Snapshot(int64_t* last_frame_index) {
  *last_frame_index = tracker_->last_frame_index();
  std::string blob = tracker_->Snapshot();
  std::lock_guard<std::mutex> lock(stats_mu_);
  last_snapshot_frame_ = *last_frame_index;
  return blob;
}

absl::Status StreamSession::ProcessFrame(const v1::Frame& frame, v1::FrameResult* reply,
                                         core::StepResult* step) {
  int64_t last_index, last_ts;
  bool has_ts;
  {
    std::lock_guard<std::mutex> lock(stats_mu_);
    last_index = last_frame_index_;
    last_ts = last_timestamp_us_;
    has_ts = has_timestamp_;
  }
  auto reject = [this](absl::Status st) {
    std::lock_guard<std::mutex> lock(stats_mu_);
    ++frame_errors_;
    return st;
  };
  if (frame.frame_index() < 1) {
    return reject(absl::InvalidArgumentError(
        absl::StrCat("frame.frame_index ", frame.frame_index(), ": must be >= 1")));
  }
  if (frame.frame_index() <= last_index) {
    return reject(absl::InvalidArgumentError(
        absl::StrCat("frame.frame_index ", frame.frame_index(), " already processed (last ",
                     last_index, ")")));
  }
  // |t| < 2^51 us: t / 1e6 and back by llround(s x 1e6) is then exact (the
  // two roundings err by less than t x 2^-52 < 0.5 us), and no difference of
  // two timestamps overflows.
  constexpr int64_t kTimestampLimitUs = int64_t{1} << 51;
  if (frame.timestamp_us() <= -kTimestampLimitUs || frame.timestamp_us() >= kTimestampLimitUs) {
    return reject(absl::InvalidArgumentError(absl::StrCat(
        "frame.timestamp_us ", frame.timestamp_us(), " is out of range: |timestamp_us| must be < ",
        kTimestampLimitUs, " (2^51 us, unix time until 2041)")));
  }
  if (has_ts && frame.timestamp_us() < last_ts) {
    return reject(absl::InvalidArgumentError(
        absl::StrCat("frame.timestamp_us ", frame.timestamp_us(), " goes backwards (last ",
                     last_ts, ")")));
  }
  if (has_ts && frame.timestamp_us() == last_ts) {
    return reject(absl::InvalidArgumentError(
        absl::StrCat("frame.timestamp_us ", frame.timestamp_us(),
                     " repeats the last frame's: timestamps must increase")));
  }
  if (static_cast<int64_t>(frame.image().size()) > max_frame_bytes_) {
    return reject(absl::ResourceExhaustedError(absl::StrCat(
        "frame.image: ", frame.image().size(), " bytes exceeds max_frame_bytes ", max_frame_bytes_)));
  }
  if (frame.detections_size() > max_detections_) {
    return reject(absl::ResourceExhaustedError(
        absl::StrCat("frame.detections: ", frame.detections_size(),
                     " detections exceeds max_detections ", max_detections_)));
  }
  core::FrameInput in;
  in.frame_index = frame.frame_index();
  in.timestamp_s = TimestampSeconds(frame.timestamp_us());
  in.detections.reserve(frame.detections_size());
  for (int i = 0; i < frame.detections_size(); ++i) {
    const v1::Detection& d = frame.detections(i);
    absl::Status st = CheckBoxField(i, "left", d.box().left(), false);
    if (st.ok()) st = CheckBoxField(i, "top", d.box().top(), false);
    if (st.ok()) st = CheckBoxField(i, "width", d.box().width(), true);
    if (st.ok()) st = CheckBoxField(i, "height", d.box().height(), true);
    if (st.ok() && !std::isfinite(d.score())) {
      st = absl::InvalidArgumentError(
          absl::StrCat("frame.detections[", i, "].score is ", d.score(), ": must be finite"));
    }
    if (!st.ok()) return reject(st);
    core::Detection det;
    det.box = {d.box().left(), d.box().top(), d.box().width(), d.box().height()};
    det.score = d.score();
    det.class_id = d.has_class_id() ? d.class_id() : -1;
    in.detections.push_back(det);
  }
  const double cpu0 = ThreadCpuSeconds();
  last_decode_factor_ = 1;
  cv::Mat image;
  if (absl::Status st = AppearanceInput(frame, &in, &image); !st.ok()) return reject(st);
  const double cpu1 = ThreadCpuSeconds();
  absl::StatusOr<core::StepResult> r = tracker_->Step(in);
  const double cpu2 = ThreadCpuSeconds();
  if (!r.ok()) {
    return reject(absl::Status(r.status().code(), absl::StrCat("frame ", frame.frame_index(),
                                                               ": ", r.status().message())));
  }
  reply->set_frame_index(frame.frame_index());
  const core::CameraStatus camera = tracker_->camera_status();
  const bool metric =
      camera.state == core::CameraState::kInUse || camera.state == core::CameraState::kChecking;
  StepToProto(*r, frame.frame_index(), metric, reply);
  last_step_metric_ = metric;
  {
    std::lock_guard<std::mutex> lock(stats_mu_);
    last_frame_index_ = frame.frame_index();
    last_timestamp_us_ = frame.timestamp_us();
    has_timestamp_ = true;
    ++frames_;
    stats_ = tracker_->Stats();
    camera_ = camera;
    self_calibration_ = tracker_->self_calibration();
  }
  *step = std::move(*r);
  last_decode_cpu_s_ = cpu1 - cpu0;
  last_track_cpu_s_ = cpu2 - cpu1;
  return absl::OkStatus();
}

absl::Status StreamSession::AppearanceInput(const v1::Frame& frame, core::FrameInput* in,
                                            cv::Mat* image) {
  bool any_crop = false;
  for (const v1::Detection& d : frame.detections()) any_crop = any_crop || !d.crop().empty();
  if (any_crop) return CropsInput(frame, in);
  if (tracker_->options().use_appearance && !frame.image().empty()) {
    return DecodeImage(frame, in, image);
  }
  return absl::OkStatus();
}

absl::Status StreamSession::CropsInput(const v1::Frame& frame, core::FrameInput* in) const {
  if (!frame.image().empty()) {
    return absl::InvalidArgumentError(
        "frame.image and frame.detections[].crop: a frame carries its image or its "
        "detections' crops, not both");
  }
  const core::AppearanceOptions& a = tracker_->options().appearance;
  const size_t expected = static_cast<size_t>(a.template_width) * a.template_height * 3;
  // The crops count against the frame's byte limit as an image would (the
  // gRPC message limit is set from it).
  const int64_t total = static_cast<int64_t>(expected) * frame.detections_size();
  if (total > max_frame_bytes_) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "frame.detections[].crop: ", frame.detections_size(), " crops of ", expected,
        " bytes exceed max_frame_bytes ", max_frame_bytes_));
  }
  for (int i = 0; i < frame.detections_size(); ++i) {
    const std::string& crop = frame.detections(i).crop();
    if (crop.empty()) {
      return absl::InvalidArgumentError(absl::StrCat(
          "frame.detections[", i, "].crop is empty: in a frame with crops every detection "
          "carries one"));
    }
    if (crop.size() != expected) {
      return absl::InvalidArgumentError(absl::StrCat(
          "frame.detections[", i, "].crop: ", crop.size(), " bytes, expected ", expected, " (",
          a.template_width, "x", a.template_height,
          " raw 8-bit BGR: the stream's appearance template)"));
    }
  }
  if (record_.image_width <= 0) {
    return absl::InvalidArgumentError(
        "frame.detections[0].crop: crops need the stream's open.image_width x "
        "open.image_height (0x0: unknown)");
  }
  if (!tracker_->options().use_appearance) return absl::OkStatus();
  in->image_size = cv::Size(record_.image_width, record_.image_height);
  in->crops.reserve(frame.detections_size());
  for (const v1::Detection& d : frame.detections()) {
    // A view of the request's bytes: nothing is copied; the tracker only reads.
    in->crops.emplace_back(a.template_height, a.template_width, CV_8UC3,
                           const_cast<char*>(d.crop().data()));
  }
  return absl::OkStatus();
}

absl::Status StreamSession::DecodeImage(const v1::Frame& frame, core::FrameInput* in,
                                        cv::Mat* image) {
  // The declared size first: nothing is decoded that could not be used.
  absl::StatusOr<ImageSize> declared = ReadImageSize(frame.image());
  if (!declared.ok()) return declared.status();
  if (declared->width * declared->height > max_frame_pixels_) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "frame.image declares ", declared->width, "x", declared->height, " = ",
        declared->width * declared->height, " pixels, over max_frame_pixels ",
        max_frame_pixels_));
  }
  if (record_.image_width > 0 &&
      (declared->width != record_.image_width || declared->height != record_.image_height)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "frame.image declares ", declared->width, "x", declared->height,
        ", not the stream's open.image_width x open.image_height ", record_.image_width, "x",
        record_.image_height));
  }
  MOANA_RETURN_IF_ERROR(CheckImageComplete(frame.image(), declared->jpeg));
  // Reduced decoding: JPEG only (PNG has no DCT scaling), and only with the
  // stream's size known, so that the crops' frame size is the declared one.
  const int factor = crop_maker_ && declared->jpeg
                         ? core::ReducedDecodeFactor(in->detections,
                                                     tracker_->options().appearance,
                                                     reduced_decode_min_ratio_, reduced_decode_)
                         : 1;
  try {
    const cv::Mat raw(1, static_cast<int>(frame.image().size()), CV_8UC1,
                      const_cast<char*>(frame.image().data()));
    *image = cv::imdecode(raw, core::ReducedDecodeFlag(factor));
  } catch (const cv::Exception& e) {
    image->release();
  }
  if (image->empty()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "frame.image: ", frame.image().size(), " bytes are not a decodable JPEG or PNG image"));
  }
  const int want_w = (record_.image_width + factor - 1) / factor;
  const int want_h = (record_.image_height + factor - 1) / factor;
  if (record_.image_width > 0 && (image->cols != want_w || image->rows != want_h)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "frame.image: decoded size ", image->cols, "x", image->rows,
        factor > 1 ? absl::StrCat(" at 1/", factor) : std::string(),
        " differs from the stream's open.image_width x open.image_height ", record_.image_width,
        "x", record_.image_height));
  }
  last_decode_factor_ = factor;
  if (!crop_maker_ || !declared->jpeg) {
    in->image = image;
    return absl::OkStatus();
  }
  absl::StatusOr<std::vector<cv::Mat>> crops =
      core::MakeCrops(*crop_maker_, *image, in->detections, 1.0 / factor);
  if (!crops.ok()) {
    return absl::Status(crops.status().code(),
                        absl::StrCat("frame.image: ", crops.status().message()));
  }
  in->crops = *std::move(crops);
  in->image_size = cv::Size(record_.image_width, record_.image_height);
  return absl::OkStatus();
}

v1::StreamInfo StreamSession::Info() const {
  v1::StreamInfo info;
  info.set_stream_id(record_.stream_id);
  info.set_camera_id(record_.camera_id);
  info.set_site(record_.site);
  info.set_frame_rate_hz(record_.frame_rate_hz);
  info.set_image_width(record_.image_width);
  info.set_image_height(record_.image_height);
  info.set_has_camera(has_camera_);
  info.set_opened_unix_us(record_.opened_unix_us);
  std::lock_guard<std::mutex> lock(stats_mu_);
  info.set_frames(frames_);
  info.set_frame_errors(frame_errors_);
  info.set_last_frame_index(last_frame_index_);
  info.set_last_timestamp_us(last_timestamp_us_);
  info.set_active_targets(stats_.active_targets);
  info.set_lost_targets(stats_.lost_targets);
  info.set_confirmed_total(stats_.confirmed_total);
  info.set_camera_state(core::CameraStateName(camera_.state));
  info.set_camera_note(camera_.reason);
  info.set_camera_dropped_at_frame(camera_.dropped_at_frame);
  info.set_camera_moving(camera_.moving);
  info.set_detections(stats_.detections);
  info.set_rejected_score(stats_.rejected_score);
  info.set_rejected_geometry(stats_.rejected_geometry);
  info.set_rejected_duplicate(stats_.rejected_duplicate);
  info.set_warning(core::QuietStreamWarning(stats_));
  if (self_calibration_.state != core::SelfCalibrationState::kOff) {
    SelfCalibrationToProto(self_calibration_, info.mutable_self_calibration());
  }
  return info;
}

// ---------------------------------------------------------- SessionRegistry

SessionRegistry::SessionRegistry(const ServerOptions& options, std::shared_ptr<ResultSink> sink,
                                 Metrics* metrics,
                                 std::function<void(std::function<void()>)> run_async,
                                 std::shared_ptr<storage::TrackStore> store)
    : options_(options),
      sink_(std::move(sink)),
      metrics_(metrics),
      run_async_(std::move(run_async)),
      store_(std::move(store)) {}

absl::StatusOr<std::unique_ptr<core::Tracker>> SessionRegistry::RestoreFromStore(
    StreamRecord* record, const std::string& caller_site,
    std::shared_ptr<const core::Camera> camera, int64_t* last_frame_index) {
  const std::string& id = record->stream_id;
  if (store_ == nullptr) return std::unique_ptr<core::Tracker>();
  absl::StatusOr<storage::StreamInfo> stored = store_->GetStream(id);
  if (absl::IsNotFound(stored.status())) return std::unique_ptr<core::Tracker>();
  if (!stored.ok()) {
    return absl::UnavailableError(
        absl::StrCat("stream_id ", storage::QuoteInput(id), ": reading its stored record: ", stored.status().message()));
  }
  if (stored->closed_at_us.has_value()) return std::unique_ptr<core::Tracker>();  // starts fresh
  {
    // Closed by CloseStored: the store's close may not be committed yet.
    std::lock_guard<std::mutex> lock(mu_);
    if (closed_in_store_.count(id) > 0) return std::unique_ptr<core::Tracker>();
  }
  absl::StatusOr<storage::SnapshotRecord> snapshot = store_->LatestSnapshot(id);
  if (absl::IsNotFound(snapshot.status())) {
    MOANA_LOG(INFO) << "stream " << id
                    << " is stored but has no snapshot: it starts again from its first frame";
    return std::unique_ptr<core::Tracker>();
  }
  if (!snapshot.ok()) {
    return absl::UnavailableError(absl::StrCat("stream_id ", storage::QuoteInput(id), ": reading its snapshot: ",
                                               snapshot.status().message()));
  }
  if (stored->site != record->site) {
    if (!caller_site.empty()) {
      return absl::PermissionDeniedError(
          absl::StrCat("stream_id ", storage::QuoteInput(id), " belongs to another site"));
    }
    return absl::FailedPreconditionError(
        absl::StrCat("open.site ", storage::QuoteInput(record->site), ": stream_id ",
                     storage::QuoteInput(id), " is stored for site ", storage::QuoteInput(stored->site)));
  }
  auto mismatch = [&id](const std::string& field, const std::string& detail) {
    return absl::FailedPreconditionError(absl::StrCat(
        field, ": differs from what stream_id ", storage::QuoteInput(id),
        " was opened with before the server restarted", detail,
        "; open it with the same values, or use another stream_id"));
  };
  const std::string options_text = core::TrackerOptionsText(record->options);
  if (options_text != stored->options) {
    // Name the first differing key=value.
    const std::vector<std::string> now = absl::StrSplit(options_text, ' ');
    const std::vector<std::string> before = absl::StrSplit(stored->options, ' ');
    std::string detail;
    for (size_t i = 0; i < std::max(now.size(), before.size()); ++i) {
      const std::string a = i < now.size() ? now[i] : "";
      const std::string b = i < before.size() ? before[i] : "";
      if (a != b) {
        detail = absl::StrCat(" (now ", a.empty() ? "(none)" : a, ", stored ",
                              b.empty() ? "(none)" : b, ")");
        break;
      }
    }
    return mismatch("open.options", detail);
  }
  if (record->calibration != stored->calibration) return mismatch("open.calibration", "");
  if (record->image_width != stored->image_width || record->image_height != stored->image_height) {
    return mismatch("open.image_width x open.image_height",
                    absl::StrCat(" (now ", record->image_width, "x", record->image_height,
                                 ", stored ", stored->image_width, "x", stored->image_height, ")"));
  }
  absl::StatusOr<std::unique_ptr<core::Tracker>> tracker =
      core::Tracker::Restore(record->options, std::move(camera), snapshot->blob);
  if (!tracker.ok()) {
    return absl::DataLossError(absl::StrCat("stream_id ", storage::QuoteInput(id), ": its snapshot at frame ",
                                            snapshot->last_frame_index,
                                            " cannot be restored: ", tracker.status().message()));
  }
  record->opened_unix_us = stored->opened_at_us;
  *last_frame_index = snapshot->last_frame_index;
  MOANA_LOG(INFO) << "stream " << id << " restored from its snapshot at frame "
                  << snapshot->last_frame_index;
  return tracker;
}

absl::StatusOr<SessionRegistry::Attached> SessionRegistry::OpenAndAttach(
    const v1::OpenStream& open, const std::string& caller_site) {
  absl::Status id_status = CheckStreamId(open.stream_id(), "open.stream_id");
  if (!id_status.ok()) return id_status;
  if (!caller_site.empty() && !open.site().empty() && open.site() != caller_site) {
    return absl::PermissionDeniedError(absl::StrCat(
        "open.site ", storage::QuoteInput(open.site()), ": the caller's token is for another site"));
  }
  // Without tokens the server serves its own site only.
  if (caller_site.empty() && !open.site().empty() && open.site() != options_.site) {
    return absl::PermissionDeniedError(absl::StrCat(
        "open.site ", storage::QuoteInput(open.site()), ": this server serves site ",
        storage::QuoteInput(options_.site), " (and has no tokens for others)"));
  }
  const std::string site =
      !open.site().empty() ? open.site() : (!caller_site.empty() ? caller_site : options_.site);
  auto resume = [&](const std::shared_ptr<StreamSession>& s) -> absl::StatusOr<Attached> {
    absl::Status st = AccessCheck(*s, caller_site);
    if (!st.ok()) return st;
    if (s->attached_) {
      return absl::AbortedError(
          absl::StrCat("stream_id ", storage::QuoteInput(s->id()), " is attached to another Track call"));
    }
    if (s->close_requested_) {
      return absl::AbortedError(absl::StrCat("stream_id ", storage::QuoteInput(s->id()), " is being closed"));
    }
    s->attached_ = true;
    return Attached{s, true};
  };
  {
    std::unique_lock<std::mutex> lock(mu_);
    if (shutting_down_) return absl::UnavailableError("server is shutting down");
    // A session being released is restored from the store once it is there.
    released_cv_.wait(lock, [&] {
      auto r = sessions_.find(open.stream_id());
      return r == sessions_.end() || !r->second->releasing_;
    });
    auto it = sessions_.find(open.stream_id());
    if (it != sessions_.end()) return resume(it->second);
    absl::Status room = CheckRoomLocked(site);
    if (!room.ok()) return room;
  }
  // A new session: validate and build it outside the lock.
  if (!(open.frame_rate_hz() > 0) || !std::isfinite(open.frame_rate_hz())) {
    return absl::InvalidArgumentError(
        absl::StrCat("open.frame_rate_hz is ", open.frame_rate_hz(), ": must be > 0"));
  }
  if (open.image_width() < 0 || open.image_height() < 0 ||
      (open.image_width() == 0) != (open.image_height() == 0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("open.image_width x open.image_height ", open.image_width(), "x",
                     open.image_height(), ": both > 0, or both 0 (unknown)"));
  }
  if (static_cast<int64_t>(open.image_width()) * open.image_height() >
      options_.max_frame_pixels) {
    return absl::InvalidArgumentError(absl::StrCat(
        "open.image_width x open.image_height ", open.image_width(), "x", open.image_height(),
        ": over the server's max_frame_pixels ", options_.max_frame_pixels));
  }
  StreamRecord record;
  record.stream_id = open.stream_id();
  record.site = site;
  record.camera_id = open.camera_id();
  record.frame_rate_hz = open.frame_rate_hz();
  record.image_width = open.image_width();
  record.image_height = open.image_height();
  record.calibration = open.calibration();
  record.options = options_.tracker_defaults;
  absl::Status st = ApplyProtoTrackerOptions(open.options(), &record.options);
  if (!st.ok()) return st;
  record.options.frame_rate_hz = open.frame_rate_hz();
  record.options.image_width = open.image_width();
  record.options.image_height = open.image_height();
  // With a store, lost and deleted targets' models go to the galleries.
  record.options.export_galleries = store_ != nullptr;
  st = record.options.Validate();
  if (!st.ok()) return absl::InvalidArgumentError(absl::StrCat("open.options: ", st.message()));
  std::shared_ptr<const core::Camera> camera;
  if (!open.calibration().empty()) {
    absl::StatusOr<std::shared_ptr<const core::Camera>> cam =
        ParseCalibrationText(open.calibration());
    if (!cam.ok()) return cam.status();
    camera = *cam;
  }
  absl::StatusOr<std::unique_ptr<core::Tracker>> tracker =
      core::Tracker::Create(record.options, camera);
  if (!tracker.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("open.options: ", tracker.status().message()));
  }
  record.opened_unix_us = NowUnixMicros();
  int64_t restored_frame = 0;
  absl::StatusOr<std::unique_ptr<core::Tracker>> restored =
      RestoreFromStore(&record, caller_site, camera, &restored_frame);
  if (!restored.ok()) return restored.status();
  const bool is_restored = *restored != nullptr;
  if (is_restored) tracker = std::move(restored);
  const core::SelfCalibrationStatus self_calibration = (*tracker)->self_calibration();
  if (self_calibration.state != core::SelfCalibrationState::kOff) {
    record.self_calibration = core::SelfCalibrationText(self_calibration);
  }
  auto session = std::make_shared<StreamSession>(record, std::move(*tracker), camera != nullptr,
                                                 options_.max_frame_bytes, options_.max_detections,
                                                 options_.max_frame_pixels,
                                                 options_.reduced_decode,
                                                 options_.reduced_decode_min_ratio);
  session->last_frame_index_ = restored_frame;
  // The stored snapshot already covers everything up to it.
  session->last_snapshot_frame_ = restored_frame;
  {
    std::unique_lock<std::mutex> lock(mu_);
    if (shutting_down_) return absl::UnavailableError("server is shutting down");
    auto it = sessions_.find(open.stream_id());
    if (it != sessions_.end() && it->second->releasing_) {
      // Lost a race with a release: what was built above may predate the
      // release's snapshot. Start again once it is stored.
      lock.unlock();
      return OpenAndAttach(open, caller_site);
    }
    if (it != sessions_.end()) return resume(it->second);  // lost a race: resume theirs
    absl::Status room = CheckRoomLocked(site);
    if (!room.ok()) return room;
    session->attached_ = true;
    sessions_[record.stream_id] = session;
    released_.erase(record.stream_id);
    // Its OnStreamOpened re-opens it in the store, after any queued close.
    closed_in_store_.erase(record.stream_id);
  }
  metrics_->RecordStreamOpened();
  // Before any OnStep of this stream: the caller processes frames only after
  // this returns.
  sink_->OnStreamOpened(record);
  return Attached{session, is_restored};
}

void SessionRegistry::Detach(const std::shared_ptr<StreamSession>& session) {
  std::string reason;
  {
    std::lock_guard<std::mutex> lock(mu_);
    session->attached_ = false;
    session->detached_at_ = Clock::now();
    if (!session->close_requested_ || session->closed_) return;
    session->closed_ = true;
    reason = session->close_reason_;
    sessions_.erase(session->id());
  }
  run_async_([this, session, reason] { CloseNow(session, reason); });
}

bool SessionRegistry::CloseRequested(const StreamSession& session) const {
  std::lock_guard<std::mutex> lock(mu_);
  return session.close_requested_;
}

absl::StatusOr<v1::StreamInfo> SessionRegistry::Describe(const std::string& stream_id,
                                                         const std::string& caller_site) const {
  absl::Status id_status = CheckStreamId(stream_id, "stream_id");
  if (!id_status.ok()) return id_status;
  std::shared_ptr<StreamSession> s;
  bool attached;
  Clock::time_point detached_at;
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = sessions_.find(stream_id);
    if (it == sessions_.end()) {
      return absl::NotFoundError(absl::StrCat("stream_id ", storage::QuoteInput(stream_id), ": unknown stream"));
    }
    s = it->second;
    attached = s->attached_;
    detached_at = s->detached_at_;
  }
  absl::Status st = AccessCheck(*s, caller_site);
  if (!st.ok()) return st;
  v1::StreamInfo info = s->Info();
  info.set_attached(attached);
  if (!attached) {
    info.set_idle_seconds(
        std::chrono::duration_cast<std::chrono::seconds>(Clock::now() - detached_at).count());
  }
  return info;
}

absl::StatusOr<v1::StreamInfo> SessionRegistry::CloseStored(const std::string& stream_id,
                                                            const std::string& caller_site) {
  auto unknown = [&stream_id] {
    return absl::NotFoundError(absl::StrCat("stream_id ", storage::QuoteInput(stream_id), ": unknown stream"));
  };
  if (store_ == nullptr) return unknown();
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (closed_in_store_.count(stream_id) > 0) return unknown();  // closed a moment ago
  }
  absl::StatusOr<storage::StreamInfo> stored = store_->GetStream(stream_id);
  if (absl::IsNotFound(stored.status())) return unknown();
  if (!stored.ok()) {
    return absl::UnavailableError(absl::StrCat("stream_id ", storage::QuoteInput(stream_id),
                                               ": reading its stored record: ",
                                               stored.status().message()));
  }
  if (stored->closed_at_us.has_value()) return unknown();  // closed before: nothing to resume
  if (!caller_site.empty() && caller_site != stored->site) {
    return absl::PermissionDeniedError(
        absl::StrCat("stream_id ", storage::QuoteInput(stream_id), " belongs to another site"));
  }
  absl::StatusOr<storage::Ticket> t;
  {
    // Under the lock (the store only queues the write): a Track call that
    // restores the stream either did so before (its session is closed
    // instead) or queues its re-open after this close.
    std::lock_guard<std::mutex> lock(mu_);
    if (sessions_.count(stream_id) > 0) return absl::AbortedError("a session appeared");
    t = store_->CloseStream(stream_id, NowUnixMicros());
    released_.erase(stream_id);
    // The store's reads see the close only once it is committed; until then
    // a re-open must still start fresh.
    if (t.ok()) closed_in_store_.insert(stream_id);
  }
  if (!t.ok()) {
    return absl::UnavailableError(absl::StrCat("stream_id ", storage::QuoteInput(stream_id),
                                               ": storing its close: ", t.status().message()));
  }
  MOANA_LOG(INFO) << "stream " << stream_id
                  << " closed (CloseStream) while kept in the store for a resume";
  v1::StreamInfo info;
  info.set_stream_id(stored->stream_id);
  info.set_camera_id(stored->camera_id);
  info.set_site(stored->site);
  info.set_frame_rate_hz(stored->frame_rate_hz);
  info.set_image_width(stored->image_width);
  info.set_image_height(stored->image_height);
  info.set_has_camera(!stored->calibration.empty());
  info.set_opened_unix_us(stored->opened_at_us);
  if (!stored->self_calibration.empty()) {
    absl::StatusOr<core::SelfCalibrationStatus> cal =
        core::ParseSelfCalibrationText(stored->self_calibration);
    if (cal.ok()) SelfCalibrationToProto(*cal, info.mutable_self_calibration());
  }
  return info;
}

absl::StatusOr<v1::StreamInfo> SessionRegistry::Close(const std::string& stream_id,
                                                      const std::string& caller_site) {
  absl::StatusOr<v1::StreamInfo> info = Describe(stream_id, caller_site);
  if (absl::IsNotFound(info.status())) {
    info = CloseStored(stream_id, caller_site);
    // Lost a race with a Track call restoring it: close that session.
    if (absl::IsAborted(info.status())) info = Describe(stream_id, caller_site);
    else return info;
  }
  if (!info.ok()) return info;
  std::shared_ptr<StreamSession> to_close;
  {
    std::unique_lock<std::mutex> lock(mu_);
    auto it = sessions_.find(stream_id);
    if (it == sessions_.end()) {
      return absl::NotFoundError(absl::StrCat("stream_id ", storage::QuoteInput(stream_id), ": unknown stream"));
    }
    if (it->second->releasing_) {
      // The reaper is storing it: once it is released, close it in the store.
      released_cv_.wait(lock, [&] {
        auto r = sessions_.find(stream_id);
        return r == sessions_.end() || !r->second->releasing_;
      });
      lock.unlock();
      return Close(stream_id, caller_site);
    }
    std::shared_ptr<StreamSession> s = it->second;
    s->close_requested_ = true;
    s->close_reason_ = "CloseStream";
    if (!s->attached_) {
      s->closed_ = true;
      sessions_.erase(it);
      to_close = s;
    }
  }
  if (to_close) run_async_([this, to_close] { CloseNow(to_close, "CloseStream"); });
  return info;
}

std::vector<v1::StreamInfo> SessionRegistry::List(const std::string& caller_site) const {
  std::vector<std::string> ids;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (const auto& [id, s] : sessions_) {
      if (caller_site.empty() || s->site() == caller_site) ids.push_back(id);
    }
  }
  std::vector<v1::StreamInfo> out;
  for (const std::string& id : ids) {
    absl::StatusOr<v1::StreamInfo> info = Describe(id, caller_site);
    if (info.ok()) out.push_back(*std::move(info));  // may have closed meanwhile
  }
  return out;
}

int SessionRegistry::CloseIdle() {
  std::vector<std::shared_ptr<StreamSession>> idle, to_release;
  const auto now = Clock::now();
  const auto timeout = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double>(options_.idle_timeout_s));
  // Only with a store: without one the session is the stream's only copy.
  const bool release = store_ != nullptr && options_.detached_release_s > 0;
  const auto release_after = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double>(options_.detached_release_s));
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto it = sessions_.begin(); it != sessions_.end();) {
      StreamSession& s = *it->second;
      const bool detached = !s.attached_ && !s.closed_ && !s.releasing_;
      if (detached && now - s.detached_at_ >= timeout) {
        s.closed_ = true;
        idle.push_back(it->second);
        it = sessions_.erase(it);
        continue;
      }
      if (release && detached && !s.close_requested_ && now - s.detached_at_ >= release_after) {
        s.releasing_ = true;
        to_release.push_back(it->second);
      }
      ++it;
    }
  }
  for (const auto& s : idle) CloseNow(s, "idle timeout");
  for (const auto& s : to_release) Release(s);
  int closed = static_cast<int>(idle.size());
  if (store_ != nullptr) closed += CloseReleasedIdle(now - timeout);
  return closed;
}

void SessionRegistry::Release(const std::shared_ptr<StreamSession>& session) {
  int64_t last = 0, snapshot_frame = 0;
  {
    std::lock_guard<std::mutex> lock(session->stats_mu_);
    last = session->last_frame_index_;
    snapshot_frame = session->last_snapshot_frame_;
  }
  // As KeepAllForResume: a snapshot at the last frame unless the stored one
  // is there (a stream with no frame tracked restores as a fresh one).
  if (last > snapshot_frame) {
    int64_t frame = 0;
    std::string blob = session->Snapshot(&frame);
    sink_->OnSnapshot(session->id(), frame, std::move(blob));
  }
  // Committed before the session leaves memory, so that a re-open restores
  // exactly this state.
  const absl::Status flushed = sink_->Flush();
  if (!flushed.ok()) {
    MOANA_LOG(WARNING) << "stream " << session->id()
                       << " kept in memory: its snapshot could not be stored: "
                       << flushed.message();
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    session->releasing_ = false;
    if (flushed.ok()) {
      sessions_.erase(session->id());
      released_[session->id()] = session->detached_at_;
    }
  }
  released_cv_.notify_all();
  if (flushed.ok()) {
    MOANA_LOG(INFO) << "stream " << session->id() << " released from memory at frame " << last
                    << " (detached for detached_release_s; it resumes from the store)";
  }
}

int SessionRegistry::CloseReleasedIdle(Clock::time_point cutoff) {
  int closed = 0;
  std::lock_guard<std::mutex> lock(mu_);
  for (auto it = released_.begin(); it != released_.end();) {
    if (sessions_.count(it->first) > 0) {  // re-opened meanwhile
      it = released_.erase(it);
      continue;
    }
    if (it->second > cutoff) {
      ++it;
      continue;
    }
    // Under the lock (the store only queues), as in CloseStored.
    absl::StatusOr<storage::Ticket> t = store_->CloseStream(it->first, NowUnixMicros());
    if (t.ok()) {
      closed_in_store_.insert(it->first);
      MOANA_LOG(INFO) << "stream " << it->first << " closed in the store (idle timeout, released)";
      ++closed;
    } else {
      MOANA_LOG(WARNING) << "stream " << it->first << ": storing its idle close: " << t.status().message();
    }
    it = released_.erase(it);
  }
  return closed;
}

absl::Status SessionRegistry::CheckRoomLocked(const std::string& site) const {
  if (static_cast<int>(sessions_.size()) >= options_.max_streams) {
    return absl::ResourceExhaustedError(
        absl::StrCat("max_streams ", options_.max_streams, " streams are open"));
  }
  if (options_.max_streams_per_site > 0) {
    int of_site = 0;
    for (const auto& [id, s] : sessions_) of_site += s->site() == site ? 1 : 0;
    if (of_site >= options_.max_streams_per_site) {
      return absl::ResourceExhaustedError(
          absl::StrCat("max_streams_per_site ", options_.max_streams_per_site, " streams of site ",
                       storage::QuoteInput(site), " are open"));
    }
  }
  return absl::OkStatus();
}

void SessionRegistry::SetShuttingDown() {
  std::lock_guard<std::mutex> lock(mu_);
  shutting_down_ = true;
}

void SessionRegistry::CloseAllDetached(const std::string& reason) {
  std::vector<std::shared_ptr<StreamSession>> all;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto it = sessions_.begin(); it != sessions_.end();) {
      if (!it->second->attached_) {
        it->second->closed_ = true;
        all.push_back(it->second);
        it = sessions_.erase(it);
      } else {
        it->second->close_requested_ = true;
        it->second->close_reason_ = reason;
        ++it;
      }
    }
  }
  for (const auto& s : all) CloseNow(s, reason);
  // Released streams are open only in the store: closed there too.
  if (store_ != nullptr) CloseReleasedIdle(Clock::time_point::max());
}

int SessionRegistry::KeepAllForResume() {
  std::vector<std::shared_ptr<StreamSession>> all;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto it = sessions_.begin(); it != sessions_.end();) {
      if (it->second->attached_) {
        // Its call outlived the shutdown deadline and a worker may still be
        // stepping it: its tracker cannot be read safely. The store keeps its
        // newest periodic snapshot, from which it resumes as after a crash.
        MOANA_LOG(WARNING) << "stream " << it->first
                           << " is still attached at shutdown: no final snapshot; it will "
                              "resume from its last periodic snapshot";
        ++it;
        continue;
      }
      all.push_back(it->second);
      it = sessions_.erase(it);
    }
  }
  int written = 0;
  for (const auto& s : all) {
    int64_t last = 0, snapshot_frame = 0;
    {
      std::lock_guard<std::mutex> lock(s->stats_mu_);
      last = s->last_frame_index_;
      snapshot_frame = s->last_snapshot_frame_;
    }
    // Nothing tracked since the stored snapshot (or nothing tracked at all:
    // such a stream starts fresh after the restart, which is the same).
    if (last <= snapshot_frame) continue;
    int64_t frame = 0;
    std::string blob = s->Snapshot(&frame);
    // After the stream's last OnStep (its call has ended), so the store's
    // FIFO orders it after the points it covers.
    sink_->OnSnapshot(s->id(), frame, std::move(blob));
    ++written;
    MOANA_LOG(INFO) << "stream " << s->id() << " kept for resume at frame " << frame;
  }
  return written;
}

int SessionRegistry::open_count() const {
  std::lock_guard<std::mutex> lock(mu_);
  return static_cast<int>(sessions_.size());
}

int SessionRegistry::attached_count() const {
  std::lock_guard<std::mutex> lock(mu_);
  int n = 0;
  for (const auto& [id, s] : sessions_) n += s->attached_ ? 1 : 0;
  return n;
}

void SessionRegistry::CloseNow(const std::shared_ptr<StreamSession>& session,
                               const std::string& reason) {
  StepRecord final_step;
  final_step.stream_id = session->id();
  final_step.result = session->tracker_->Finish();
  StreamRecord record = session->record();
  record.closed_unix_us = NowUnixMicros();
  record.close_reason = reason;
  {
    std::lock_guard<std::mutex> lock(session->stats_mu_);
    final_step.frame_index = session->last_frame_index_;
    final_step.timestamp_us = session->last_timestamp_us_;
    record.frames = session->frames_;
  }
  sink_->OnStreamClosed(record, final_step);
  MOANA_LOG(INFO) << "stream " << record.stream_id << " closed (" << reason << ") after "
                  << record.frames << " frames";
}

}  // namespace moana::server
