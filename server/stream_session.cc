// A stream's session: frame validation, decoding and tracking (see
// stream_session.h).
#include "server/stream_session.h"

#include <time.h>

#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/appearance/crops.h"
#include "core/common/status_macros.h"
#include "opencv2/imgcodecs.hpp"
#include "server/convert.h"
#include "server/image_header.h"

namespace moana::server {
namespace {

double ThreadCpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + ts.tv_nsec * 1e-9;
}

}  // namespace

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

absl::Status StreamSession::Reject(absl::Status status) {
  std::lock_guard<std::mutex> lock(stats_mu_);
  ++frame_errors_;
  return status;
}

absl::Status StreamSession::CheckFrameOrder(const v1::Frame& frame) const {
  int64_t last_index, last_ts;
  bool has_ts;
  {
    std::lock_guard<std::mutex> lock(stats_mu_);
    last_index = last_frame_index_;
    last_ts = last_timestamp_us_;
    has_ts = has_timestamp_;
  }
  if (frame.frame_index() < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("frame.frame_index ", frame.frame_index(), ": must be >= 1"));
  }
  if (frame.frame_index() <= last_index) {
    return absl::InvalidArgumentError(
        absl::StrCat("frame.frame_index ", frame.frame_index(), " already processed (last ",
                     last_index, ")"));
  }
  // |t| < 2^51 us: t / 1e6 and back by llround(s x 1e6) is then exact (the
  // two roundings err by less than t x 2^-52 < 0.5 us), and no difference of
  // two timestamps overflows.
  constexpr int64_t kTimestampLimitUs = int64_t{1} << 51;
  if (frame.timestamp_us() <= -kTimestampLimitUs || frame.timestamp_us() >= kTimestampLimitUs) {
    return absl::InvalidArgumentError(absl::StrCat(
        "frame.timestamp_us ", frame.timestamp_us(), " is out of range: |timestamp_us| must be < ",
        kTimestampLimitUs, " (2^51 us, unix time until 2041)"));
  }
  if (has_ts && frame.timestamp_us() < last_ts) {
    return absl::InvalidArgumentError(
        absl::StrCat("frame.timestamp_us ", frame.timestamp_us(), " goes backwards (last ",
                     last_ts, ")"));
  }
  if (has_ts && frame.timestamp_us() == last_ts) {
    return absl::InvalidArgumentError(
        absl::StrCat("frame.timestamp_us ", frame.timestamp_us(),
                     " repeats the last frame's: timestamps must increase"));
  }
  if (static_cast<int64_t>(frame.image().size()) > max_frame_bytes_) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "frame.image: ", frame.image().size(), " bytes exceeds max_frame_bytes ", max_frame_bytes_));
  }
  if (frame.detections_size() > max_detections_) {
    return absl::ResourceExhaustedError(
        absl::StrCat("frame.detections: ", frame.detections_size(),
                     " detections exceeds max_detections ", max_detections_));
  }
  return absl::OkStatus();
}

absl::Status StreamSession::ProcessFrame(const v1::Frame& frame, v1::FrameResult* reply,
                                         core::StepResult* step) {
  absl::Status st = CheckFrameOrder(frame);
  core::FrameInput in;
  if (st.ok()) st = FrameFromProto(frame, &in);
  if (!st.ok()) return Reject(st);
  const double cpu0 = ThreadCpuSeconds();
  last_decode_factor_ = 1;
  cv::Mat image;
  if (st = AppearanceInput(frame, &in, &image); !st.ok()) return Reject(st);
  const double cpu1 = ThreadCpuSeconds();
  absl::StatusOr<core::StepResult> r = tracker_->Step(in);
  const double cpu2 = ThreadCpuSeconds();
  if (!r.ok()) {
    return Reject(absl::Status(r.status().code(), absl::StrCat("frame ", frame.frame_index(),
                                                               ": ", r.status().message())));
  }
  RecordStep(frame, *r, reply);
  *step = std::move(*r);
  last_decode_cpu_s_ = cpu1 - cpu0;
  last_track_cpu_s_ = cpu2 - cpu1;
  return absl::OkStatus();
}

void StreamSession::RecordStep(const v1::Frame& frame, const core::StepResult& step,
                               v1::FrameResult* reply) {
  reply->set_frame_index(frame.frame_index());
  const core::CameraStatus camera = tracker_->camera_status();
  const bool metric =
      camera.state == core::CameraState::kInUse || camera.state == core::CameraState::kChecking;
  StepToProto(step, frame.frame_index(), metric, reply);
  last_step_metric_ = metric;
  std::lock_guard<std::mutex> lock(stats_mu_);
  last_frame_index_ = frame.frame_index();
  last_timestamp_us_ = frame.timestamp_us();
  has_timestamp_ = true;
  ++frames_;
  stats_ = tracker_->Stats();
  camera_ = camera;
  self_calibration_ = tracker_->self_calibration();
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
  v1::StreamInfo info = StreamInfoFromRecord(record_, has_camera_);
  std::lock_guard<std::mutex> lock(stats_mu_);
  info.set_frames(frames_);
  info.set_frame_errors(frame_errors_);
  info.set_last_frame_index(last_frame_index_);
  info.set_last_timestamp_us(last_timestamp_us_);
  TrackerStateToProto(stats_, camera_, self_calibration_, &info);
  return info;
}

}  // namespace moana::server
