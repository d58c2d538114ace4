// proto <-> core conversion for the server. Pure functions, no gRPC.
#ifndef MOANA_SERVER_CONVERT_H_
#define MOANA_SERVER_CONVERT_H_

#include <cstdint>

#include "absl/status/status.h"
#include "core/tracker/tracker.h"
#include "moana/v1/tracker.pb.h"

namespace moana::server {

// Sets in `options` every field present in `proto`; absent fields keep
// their value (the server's defaults). INVALID_ARGUMENT naming the field,
// "open.options.<dotted name>: ...", for a value out of the options table's
// bounds or an unknown enum value (proto::ApplyTrackerOptionsProto); the
// rules between fields are TrackerOptions::Validate()'s.
absl::Status ApplyProtoTrackerOptions(const v1::TrackerOptions& proto,
                                      core::TrackerOptions* options);

// Seconds (tracker) <-> microseconds (wire). TimestampSeconds is exact for
// every rate whose frame period is a whole number of microseconds.
double TimestampSeconds(int64_t timestamp_us);
int64_t TimestampMicros(double timestamp_s);

// Fills `out` (frame_index left to the caller) from a tracker step at
// `frame_index`: outcomes in input order, events, points (flagging
// back-filled ones: a past frame that is not interpolated).
void StepToProto(const core::StepResult& step, int64_t frame_index, bool has_camera,
                 v1::FrameResult* out);
v1::TrackEvent EventToProto(const core::TrackEvent& event);
// The stream's online self-calibration as StreamInfo.self_calibration.
void SelfCalibrationToProto(const core::SelfCalibrationStatus& status, v1::SelfCalibration* out);

}  // namespace moana::server

#endif  // MOANA_SERVER_CONVERT_H_
