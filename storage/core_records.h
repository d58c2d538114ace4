// Conversions from the tracker's output (core::TrackPoint, core::TrackEvent)
// to the storage records, so that the server's persistence path is one call
// per point or event.
//
//   MOANA_ASSIGN_OR_RETURN(core::StepResult r, tracker->Step(frame));
//   std::vector<PointRecord> points = ToPointRecords(r.points);
//   MOANA_ASSIGN_OR_RETURN(Ticket t, store->AppendPoints(stream_id, points));
//   for (const core::TrackEvent& e : r.events) {
//     MOANA_RETURN_IF_ERROR(store->UpdateTrackState(stream_id, e.track_id,
//                           ToTrackState(e.type), ToMicros(e.timestamp_s)).status());
//   }
#ifndef MOANA_STORAGE_CORE_RECORDS_H_
#define MOANA_STORAGE_CORE_RECORDS_H_

#include <cstdint>
#include <vector>

#include "absl/types/span.h"
#include "core/tracker/tracker.h"
#include "storage/track_store.h"

namespace moana::storage {

// Seconds (the tracker's clock) to whole microseconds, rounded to nearest.
int64_t ToMicros(double seconds);

// Copies every field; timestamp_s becomes timestamp_us (ToMicros).
PointRecord ToPointRecord(const core::TrackPoint& point);
std::vector<PointRecord> ToPointRecords(absl::Span<const core::TrackPoint> points);

// kConfirmed and kReidentified -> kActive, kLost -> kLost, kDeleted -> kDeleted.
TrackState ToTrackState(core::TrackEventType type);

}  // namespace moana::storage

#endif  // MOANA_STORAGE_CORE_RECORDS_H_
