#include "core/tracker/online_calibration.h"

#include <cmath>
#include <utility>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "core/common/byte_io.h"
#include "core/geometry/pole_collector.h"
#include "core/geometry/self_calibration.h"
#include "opencv2/core.hpp"

namespace moana::core {
namespace {

// Attempts at these multiples of the warm-up; the last ends the collection.
constexpr double kSchedule[] = {1, 2, 4, 8};
constexpr int kAttempts = 4;
constexpr double kRadToDeg = 180.0 / M_PI;

constexpr uint32_t kSaveMagic = 0x4C43534Fu;  // "OSCL"
constexpr uint32_t kSaveVersion = 1;

constexpr char kTextHeader[] = "moana-self-calibration v1";

std::string OneLine(const std::string& s) {
  std::string out = s;
  for (char& c : out) {
    if (c == '\n' || c == '\r') c = ' ';
  }
  return out;
}

void PutString(common::ByteWriter& w, const std::string& s) {
  w.I64(static_cast<int64_t>(s.size()));
  w.Raw(s.data(), s.size());
}

bool GetString(common::ByteReader& r, std::string& s) {
  const int64_t n = r.I64();
  if (!r.ok() || n < 0 || static_cast<size_t>(n) > r.remaining()) return false;
  const char* p = r.Raw(static_cast<size_t>(n));
  if (p == nullptr) return false;
  s.assign(p, static_cast<size_t>(n));
  return true;
}

// The numeric fields of the status, by name, for the text form.
struct NumericField {
  const char* key;
  double SelfCalibrationStatus::*member;
};
constexpr NumericField kNumericFields[] = {
    {"timestamp_s", &SelfCalibrationStatus::timestamp_s},
    {"focal_px", &SelfCalibrationStatus::focal_px},
    {"focal_sd_px", &SelfCalibrationStatus::focal_sd_px},
    {"tilt_deg", &SelfCalibrationStatus::tilt_deg},
    {"tilt_sd_deg", &SelfCalibrationStatus::tilt_sd_deg},
    {"roll_deg", &SelfCalibrationStatus::roll_deg},
    {"roll_sd_deg", &SelfCalibrationStatus::roll_sd_deg},
    {"camera_height_m", &SelfCalibrationStatus::camera_height_m},
    {"camera_height_sd_m", &SelfCalibrationStatus::camera_height_sd_m},
};

}  // namespace

const char* SelfCalibrationStateName(SelfCalibrationState state) {
  switch (state) {
    case SelfCalibrationState::kOff:
      return "off";
    case SelfCalibrationState::kCollecting:
      return "collecting";
    case SelfCalibrationState::kAdopted:
      return "adopted";
    case SelfCalibrationState::kRefused:
      return "refused";
  }
  return "unknown";
}

std::string SelfCalibrationText(const SelfCalibrationStatus& s) {
  std::string out = absl::StrCat(kTextHeader, "\n");
  absl::StrAppend(&out, "state ", SelfCalibrationStateName(s.state), "\n");
  absl::StrAppend(&out, "attempts ", s.attempts, "\n");
  absl::StrAppend(&out, "frame_index ", s.frame_index, "\n");
  absl::StrAppend(&out, "poles ", s.poles, "\n");
  absl::StrAppend(&out, "lean_poles ", s.lean_poles, "\n");
  absl::StrAppend(&out, "inliers ", s.inliers, "\n");
  for (const NumericField& f : kNumericFields) {
    absl::StrAppend(&out, f.key, " ", absl::StrFormat("%.17g", s.*f.member), "\n");
  }
  absl::StrAppend(&out, "focal_from_prior ", s.focal_from_prior ? 1 : 0, "\n");
  absl::StrAppend(&out, "reason ", OneLine(s.reason), "\n");
  absl::StrAppend(&out, "camera\n", s.camera);
  return out;
}

absl::StatusOr<SelfCalibrationStatus> ParseSelfCalibrationText(absl::string_view text) {
  SelfCalibrationStatus s;
  auto bad = [](int line, absl::string_view why) {
    return absl::InvalidArgumentError(
        absl::StrCat("self-calibration text line ", line, ": ", why));
  };
  const size_t camera_at = text.find("\ncamera\n");
  if (camera_at == absl::string_view::npos) return bad(0, "no 'camera' line");
  s.camera = std::string(text.substr(camera_at + 8));
  const std::vector<absl::string_view> lines =
      absl::StrSplit(text.substr(0, camera_at), '\n');
  if (lines.empty() || lines[0] != kTextHeader) {
    return bad(1, absl::StrCat("is not '", kTextHeader, "'"));
  }
  for (size_t i = 1; i < lines.size(); ++i) {
    const int line = static_cast<int>(i) + 1;
    const size_t space = lines[i].find(' ');
    const absl::string_view key = lines[i].substr(0, space);
    const absl::string_view value =
        space == absl::string_view::npos ? absl::string_view() : lines[i].substr(space + 1);
    if (key == "reason") {
      s.reason = std::string(value);
      continue;
    }
    if (key == "state") {
      bool found = false;
      for (SelfCalibrationState st :
           {SelfCalibrationState::kOff, SelfCalibrationState::kCollecting,
            SelfCalibrationState::kAdopted, SelfCalibrationState::kRefused}) {
        if (value == SelfCalibrationStateName(st)) {
          s.state = st;
          found = true;
        }
      }
      if (!found) return bad(line, absl::StrCat("unknown state '", value, "'"));
      continue;
    }
    int64_t integer = 0;
    if (key == "attempts" || key == "frame_index" || key == "poles" || key == "lean_poles" ||
        key == "inliers" || key == "focal_from_prior") {
      if (!absl::SimpleAtoi(value, &integer)) {
        return bad(line, absl::StrCat(key, " '", value, "' is not an integer"));
      }
      if (key == "attempts") s.attempts = static_cast<int>(integer);
      if (key == "frame_index") s.frame_index = integer;
      if (key == "poles") s.poles = integer;
      if (key == "lean_poles") s.lean_poles = static_cast<int>(integer);
      if (key == "inliers") s.inliers = static_cast<int>(integer);
      if (key == "focal_from_prior") s.focal_from_prior = integer != 0;
      continue;
    }
    bool known = false;
    for (const NumericField& f : kNumericFields) {
      if (key != f.key) continue;
      known = true;
      double v = 0;
      if (!absl::SimpleAtod(value, &v)) {
        return bad(line, absl::StrCat(key, " '", value, "' is not a number"));
      }
      s.*f.member = v;
    }
    if (!known) return bad(line, absl::StrCat("unknown key '", key, "'"));
  }
  return s;
}

OnlineCalibrator::OnlineCalibrator(const Params& params) : params_(params) {
  status_.state = SelfCalibrationState::kCollecting;
  if (params_.image_width > 0 && params_.image_height > 0) {
    poles_ = std::make_unique<PoleCollector>(params_.image_width, params_.image_height,
                                             PoleCollectorOptions{});
  }
}

OnlineCalibrator::~OnlineCalibrator() = default;
OnlineCalibrator::OnlineCalibrator(OnlineCalibrator&&) noexcept = default;
OnlineCalibrator& OnlineCalibrator::operator=(OnlineCalibrator&&) noexcept = default;

void OnlineCalibrator::EnsureCollector(const cv::Mat* image) {
  if (poles_ != nullptr || image == nullptr || image->empty()) return;
  params_.image_width = image->cols;
  params_.image_height = image->rows;
  poles_ = std::make_unique<PoleCollector>(image->cols, image->rows, PoleCollectorOptions{});
}

bool OnlineCalibrator::Due(double timestamp_s) const {
  return started_ && next_attempt_ >= 0 &&
         timestamp_s - first_t_ >= kSchedule[next_attempt_] * params_.warmup_s;
}

std::unique_ptr<Camera> OnlineCalibrator::Calibrate(int64_t frame_index, double timestamp_s) {
  ++status_.attempts;
  status_.frame_index = frame_index;
  status_.timestamp_s = timestamp_s;
  const bool had_camera = status_.state == SelfCalibrationState::kAdopted;
  ++next_attempt_;
  if (next_attempt_ >= kAttempts) next_attempt_ = -1;
  auto refuse = [&](const std::string& why) -> std::unique_ptr<Camera> {
    status_.state = SelfCalibrationState::kRefused;
    status_.camera.clear();
    status_.reason = why;
    if (next_attempt_ < 0) poles_.reset();  // nothing more to collect
    return nullptr;
  };
  if (poles_ == nullptr) {
    return refuse("the image size is unknown (no frame had an image and the stream declared "
                  "no image size)");
  }
  status_.poles = static_cast<int64_t>(poles_->samples().size());
  SelfCalibrationOptions options;
  options.person_height_m = params_.person_height_m;
  absl::StatusOr<SelfCalibrationResult> r = SelfCalibrateFromPoles(
      poles_->samples(), params_.image_width, params_.image_height, options);
  if (!r.ok() || r->camera == nullptr) {
    const std::string why =
        r.ok() ? "the calibration gave no camera" : std::string(r.status().message());
    if (had_camera) {
      // A refinement that fails keeps the camera in use.
      status_.reason = absl::StrCat("refinement at frame ", frame_index, " refused (", why,
                                    "); the earlier camera is kept");
      if (next_attempt_ < 0) poles_.reset();
      return nullptr;
    }
    return refuse(absl::StrCat("self-calibration from ", status_.poles, " poles refused: ", why));
  }
  status_.state = SelfCalibrationState::kAdopted;
  status_.lean_poles = r->num_lean_poles;
  status_.inliers = r->num_inliers;
  status_.focal_px = r->focal_px;
  status_.focal_sd_px = r->focal_sd_px;
  status_.tilt_deg = r->tilt_rad * kRadToDeg;
  status_.tilt_sd_deg = r->tilt_sd_rad * kRadToDeg;
  status_.roll_deg = r->roll_rad * kRadToDeg;
  status_.roll_sd_deg = r->roll_sd_rad * kRadToDeg;
  status_.camera_height_m = r->camera_height_m;
  status_.camera_height_sd_m = r->camera_height_sd_m;
  status_.focal_from_prior = r->focal_from_prior;
  status_.camera = r->camera->Serialize();
  status_.reason = absl::StrFormat(
      "self-calibrated at frame %d from %d poles (%d with lean): focal %.0f px%s, tilt %.1f "
      "deg, roll %.1f deg, height %.2f m",
      frame_index, status_.poles, status_.lean_poles, status_.focal_px,
      status_.focal_from_prior ? " (from the prior)" : "", status_.tilt_deg, status_.roll_deg,
      status_.camera_height_m);
  if (params_.freeze) next_attempt_ = -1;
  if (next_attempt_ < 0) poles_.reset();  // nothing more to collect
  return std::move(r->camera);
}

void OnlineCalibrator::Add(int64_t frame_index, double timestamp_s, const cv::Mat* image,
                           const std::vector<Detection>& detections,
                           const std::vector<int64_t>& track_ids) {
  if (!started_) {
    started_ = true;
    first_t_ = timestamp_s;
  }
  if (next_attempt_ < 0) return;
  EnsureCollector(image);
  if (poles_ == nullptr) return;
  const bool sized = image != nullptr && !image->empty() &&
                     image->cols == params_.image_width && image->rows == params_.image_height;
  poles_->Add(frame_index, sized ? image : nullptr, detections, track_ids);
}

void OnlineCalibrator::Reject(const std::string& reason, bool final) {
  status_.state = SelfCalibrationState::kRefused;
  status_.camera.clear();
  status_.reason = reason;
  if (final || params_.freeze) {
    next_attempt_ = -1;
    poles_.reset();
  }
}

std::string OnlineCalibrator::Save() const {
  common::ByteWriter w;
  w.U32(kSaveMagic);
  w.U32(kSaveVersion);
  w.U8(started_);
  w.F64(first_t_);
  w.I64(next_attempt_);
  w.I64(params_.image_width);
  w.I64(params_.image_height);
  w.U8(static_cast<uint8_t>(status_.state));
  w.I64(status_.attempts);
  w.I64(status_.frame_index);
  w.I64(status_.poles);
  w.I64(status_.lean_poles);
  w.I64(status_.inliers);
  for (const NumericField& f : kNumericFields) w.F64(status_.*f.member);
  w.U8(status_.focal_from_prior);
  PutString(w, status_.camera);
  PutString(w, status_.reason);
  w.U8(poles_ != nullptr);
  if (poles_ != nullptr) PutString(w, poles_->Save());
  return std::move(w.bytes());
}

absl::Status OnlineCalibrator::Load(absl::string_view saved) {
  auto bad = [](const char* what) {
    return absl::InvalidArgumentError(absl::StrCat("self-calibration state: ", what));
  };
  common::ByteReader r(saved);
  if (r.U32() != kSaveMagic || !r.ok()) return bad("not a self-calibration state");
  if (r.U32() != kSaveVersion) return bad("unknown version");
  started_ = r.U8() != 0;
  first_t_ = r.F64();
  const int64_t next = r.I64();
  const int64_t width = r.I64(), height = r.I64();
  const uint8_t state = r.U8();
  status_.attempts = static_cast<int>(r.I64());
  status_.frame_index = r.I64();
  status_.poles = r.I64();
  status_.lean_poles = static_cast<int>(r.I64());
  status_.inliers = static_cast<int>(r.I64());
  for (const NumericField& f : kNumericFields) status_.*f.member = r.F64();
  status_.focal_from_prior = r.U8() != 0;
  if (!r.ok() || next < -1 || next >= kAttempts || state > 3 || width < 0 || height < 0 ||
      width > 1000000 || height > 1000000) {
    return bad("truncated or out of range");
  }
  if (!GetString(r, status_.camera) || !GetString(r, status_.reason)) return bad("truncated");
  next_attempt_ = static_cast<int>(next);
  status_.state = static_cast<SelfCalibrationState>(state);
  params_.image_width = static_cast<int>(width);
  params_.image_height = static_cast<int>(height);
  const uint8_t has_poles = r.U8();
  poles_.reset();
  if (has_poles != 0) {
    std::string blob;
    if (!GetString(r, blob) || width == 0 || height == 0) return bad("truncated pole samples");
    poles_ = std::make_unique<PoleCollector>(params_.image_width, params_.image_height,
                                             PoleCollectorOptions{});
    absl::Status st = poles_->Load(blob);
    if (!st.ok()) return st;
  }
  if (!r.ok() || r.remaining() != 0) return bad("truncated or trailing bytes");
  return absl::OkStatus();
}

}  // namespace moana::core
