#include "storage/core_records.h"

#include <cmath>

namespace moana::storage {

int64_t ToMicros(double seconds) { return std::llround(seconds * 1e6); }

PointRecord ToPointRecord(const core::TrackPoint& point) {
  PointRecord r;
  r.track_id = point.track_id;
  r.timestamp_us = ToMicros(point.timestamp_s);
  r.frame_index = point.frame_index;
  r.box = point.box;
  r.ground_x_m = point.ground_m.x();
  r.ground_y_m = point.ground_m.y();
  r.confidence = point.confidence;
  r.interpolated = point.interpolated;
  return r;
}

std::vector<PointRecord> ToPointRecords(absl::Span<const core::TrackPoint> points) {
  std::vector<PointRecord> out;
  out.reserve(points.size());
  for (const core::TrackPoint& p : points) out.push_back(ToPointRecord(p));
  return out;
}

TrackState ToTrackState(core::TrackEventType type) {
  switch (type) {
    case core::TrackEventType::kConfirmed:
    case core::TrackEventType::kReidentified:
      return TrackState::kActive;
    case core::TrackEventType::kLost:
      return TrackState::kLost;
    case core::TrackEventType::kDeleted:
      return TrackState::kDeleted;
  }
  return TrackState::kActive;
}

}  // namespace moana::storage
