// proto <-> core conversion for the server: a frame's detections, an
// OpenStream's record and tracker options, a calibration's text, a step's
// results, and every StreamInfo the server answers with (a live session's,
// a stored stream's). Pure functions, no gRPC.
#ifndef MOANA_SERVER_CONVERT_H_
#define MOANA_SERVER_CONVERT_H_

#include <cstdint>
#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/tracker/tracker.h"
#include "moana/v1/tracker.pb.h"
#include "server/result_sink.h"
#include "storage/track_store.h"

namespace moana::server {

// Sets in `options` every field present in `proto`; absent fields keep
// their value (the server's defaults). INVALID_ARGUMENT naming the field,
// "open.options.<dotted name>: ...", for a value out of the options table's
// bounds or an unknown enum value (proto::ApplyTrackerOptionsProto); the
// rules between fields are TrackerOptions::Validate()'s.
absl::Status ApplyProtoTrackerOptions(const v1::TrackerOptions& proto,
                                      core::TrackerOptions* options);

// The stream `open` describes, of `site` (access.h's ResolveOpenSite):
// its fields, and its tracker options = `defaults` with open.options
// applied, the stream's rate and image size, and `export_galleries`
// (with a store, lost and deleted targets' models go to the galleries).
// opened_unix_us is left 0. INVALID_ARGUMENT naming the field:
// open.frame_rate_hz, open.image_width x open.image_height (over
// `max_frame_pixels` too), open.options.*.
absl::StatusOr<StreamRecord> StreamRecordFromOpen(const v1::OpenStream& open,
                                                  const std::string& site,
                                                  const core::TrackerOptions& defaults,
                                                  int64_t max_frame_pixels,
                                                  bool export_galleries);

// Parses a calibration's text ("moana-camera v1", PETS Tsai XML or
// TownCentre). INVALID_ARGUMENT "open.calibration: ..." when it cannot.
absl::StatusOr<std::shared_ptr<const core::Camera>> ParseCalibrationText(const std::string& text);

// Sets `in`'s frame_index, timestamp_s and detections from `frame`.
// INVALID_ARGUMENT naming the field ("frame.detections[2].box.width is 0:
// must be finite and > 0") for a box or score that is not finite, or a box
// without a positive size; `in` is then partly filled.
absl::Status FrameFromProto(const v1::Frame& frame, core::FrameInput* in);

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

// StreamInfo's fields of what the stream was opened with.
v1::StreamInfo StreamInfoFromRecord(const StreamRecord& record, bool has_camera);
// StreamInfo's fields of a live tracker's state: its counters, camera and
// self-calibration (left unset when off).
void TrackerStateToProto(const core::TrackerStats& stats, const core::CameraStatus& camera,
                         const core::SelfCalibrationStatus& self_calibration,
                         v1::StreamInfo* info);
// The StreamInfo of a stream kept only in the store: what it was opened
// with and its stored self-calibration.
v1::StreamInfo StreamInfoFromStored(const storage::StreamInfo& stored);

// Wall-clock microseconds since the Unix epoch.
int64_t NowUnixMicros();

}  // namespace moana::server

#endif  // MOANA_SERVER_CONVERT_H_
