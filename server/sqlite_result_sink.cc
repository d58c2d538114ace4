#include "server/sqlite_result_sink.h"

#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/common/logging.h"
#include "core/tracker/tracker_options.h"
#include "server/convert.h"
#include "storage/core_records.h"

namespace moana::server {

storage::StreamInfo ToStoreStream(const StreamRecord& s) {
  storage::StreamInfo info;
  info.stream_id = s.stream_id;
  info.site = s.site;
  info.camera_id = s.camera_id;
  info.calibration = s.calibration;
  info.self_calibration = s.self_calibration;
  // Every field of the options (core::TrackerOptionsText), so that a resume
  // with any different value is refused.
  info.options = core::TrackerOptionsText(s.options);
  info.frame_rate_hz = s.frame_rate_hz;
  info.image_width = s.image_width;
  info.image_height = s.image_height;
  info.opened_at_us = s.opened_unix_us;
  return info;
}

SqliteResultSink::SqliteResultSink(std::shared_ptr<storage::TrackStore> store, Metrics* metrics,
                                   absl::Duration flush_timeout)
    : store_(std::move(store)), metrics_(metrics), flush_timeout_(flush_timeout) {}

void SqliteResultSink::Refused(const std::string& what, const std::string& stream_id,
                               const absl::Status& status, int64_t points) {
  write_errors_.fetch_add(1, std::memory_order_relaxed);
  dropped_points_.fetch_add(points, std::memory_order_relaxed);
  if (metrics_ != nullptr) metrics_->RecordError(status.code());
  int64_t unlogged = 0;
  {
    std::lock_guard<std::mutex> lock(mu_);
    lossy_.insert(stream_id);
    const auto now = std::chrono::steady_clock::now();
    if (last_log_ != std::chrono::steady_clock::time_point{} &&
        now - last_log_ < std::chrono::seconds(10)) {
      ++unlogged_;
      return;
    }
    last_log_ = now;
    unlogged = unlogged_;
    unlogged_ = 0;
  }
  MOANA_LOG(ERROR) << "result store: " << what << " of stream " << stream_id << " refused ("
                   << absl::StatusCodeToString(status.code()) << ": " << status.message() << "), "
                   << points << " points not stored"
                   << (unlogged > 0 ? absl::StrCat("; ", unlogged, " more refusals not logged")
                                    : std::string());
}

void SqliteResultSink::OnStreamOpened(const StreamRecord& stream) {
  storage::StreamInfo info = ToStoreStream(stream);
  absl::StatusOr<storage::Ticket> t = store_->OpenStream(info);
  if (t.ok()) {
    std::lock_guard<std::mutex> lock(mu_);
    unopened_.erase(stream.stream_id);
    lossy_.erase(stream.stream_id);
    return;
  }
  Refused("OpenStream", stream.stream_id, t.status(), 0);
  std::lock_guard<std::mutex> lock(mu_);
  unopened_[stream.stream_id] = std::move(info);
}

bool SqliteResultSink::EnsureOpen(const std::string& stream_id) {
  storage::StreamInfo info;
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = unopened_.find(stream_id);
    if (it == unopened_.end()) return true;
    info = it->second;
  }
  absl::StatusOr<storage::Ticket> t = store_->OpenStream(info);
  if (!t.ok()) {
    Refused("OpenStream (retry)", stream_id, t.status(), 0);
    return false;
  }
  std::lock_guard<std::mutex> lock(mu_);
  unopened_.erase(stream_id);
  return true;
}

void SqliteResultSink::WriteStep(const StepRecord& step) {
  const int64_t n = static_cast<int64_t>(step.result.points.size());
  if (!EnsureOpen(step.stream_id)) {
    // The refused re-open was counted; the step's points (and events) are
    // lost with it.
    dropped_points_.fetch_add(n, std::memory_order_relaxed);
    return;
  }
  if (n > 0) {
    std::vector<storage::PointRecord> points = storage::ToPointRecords(step.result.points);
    for (storage::PointRecord& p : points) p.metric = step.metric;
    absl::StatusOr<storage::Ticket> t = store_->AppendPoints(step.stream_id, points);
    if (!t.ok()) Refused(absl::StrCat("AppendPoints (frame ", step.frame_index, ")"),
                         step.stream_id, t.status(), n);
  }
  if (!step.self_calibration.empty()) {
    absl::StatusOr<storage::Ticket> t =
        store_->PutSelfCalibration(step.stream_id, step.self_calibration);
    if (!t.ok()) {
      Refused(absl::StrCat("PutSelfCalibration (frame ", step.frame_index, ")"), step.stream_id,
              t.status(), 0);
    }
  }
  for (const core::TrackEvent& e : step.result.events) {
    absl::StatusOr<storage::Ticket> t =
        store_->UpdateTrackState(step.stream_id, e.track_id, storage::ToTrackState(e.type),
                                 storage::ToMicros(e.timestamp_s));
    if (!t.ok()) {
      Refused(absl::StrCat("UpdateTrackState (track ", e.track_id, ")"), step.stream_id,
              t.status(), 0);
    }
    if (!e.appearance_model.empty()) {
      storage::GalleryEntry entry;
      entry.track_id = e.track_id;
      entry.updated_at_us = storage::ToMicros(e.timestamp_s);
      entry.format_version = 1;  // AppearanceModel::Serialize, "MOAM" version 1
      entry.model = e.appearance_model;
      absl::StatusOr<storage::Ticket> g = store_->PutGallery(step.stream_id, entry);
      if (!g.ok()) {
        Refused(absl::StrCat("PutGallery (track ", e.track_id, ")"), step.stream_id, g.status(),
                0);
      }
    }
  }
}

void SqliteResultSink::OnStep(const StepRecord& step) { WriteStep(step); }

void SqliteResultSink::OnStreamClosed(const StreamRecord& stream, const StepRecord& final_step) {
  StepRecord last = final_step;
  if (last.stream_id.empty()) last.stream_id = stream.stream_id;
  WriteStep(last);
  if (!EnsureOpen(stream.stream_id)) return;
  const int64_t closed_at = stream.closed_unix_us > 0 ? stream.closed_unix_us : NowUnixMicros();
  absl::StatusOr<storage::Ticket> t = store_->CloseStream(stream.stream_id, closed_at);
  if (!t.ok()) Refused("CloseStream", stream.stream_id, t.status(), 0);
}

void SqliteResultSink::OnSnapshot(const std::string& stream_id, int64_t last_frame_index,
                                  std::string blob) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (lossy_.contains(stream_id)) {
      MOANA_LOG(WARNING) << "result store: snapshot of stream " << stream_id << " at frame "
                         << last_frame_index
                         << " not stored: some of its writes were refused earlier";
      return;
    }
  }
  if (!EnsureOpen(stream_id)) return;
  storage::SnapshotRecord record;
  record.last_frame_index = last_frame_index;
  record.created_at_us = NowUnixMicros();
  record.blob = std::move(blob);
  absl::StatusOr<storage::Ticket> t = store_->PutSnapshot(stream_id, record);
  if (!t.ok()) {
    Refused(absl::StrCat("PutSnapshot (frame ", last_frame_index, ")"), stream_id, t.status(), 0);
  }
}

absl::Status SqliteResultSink::Flush() { return store_->Flush(absl::Now() + flush_timeout_); }

}  // namespace moana::server
