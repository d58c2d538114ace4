// core::TrackerOptions <-> v1::TrackerOptions, field by field through
// protobuf reflection, by the dotted names of the options table
// (core/tracker/tracker_options.h): `appearance.tau_color` is the field
// tau_color of the message in field appearance. No field is listed by hand
// here: a field added to the table and to tracker.proto is carried.
//
// The one mapping the client (to send) and the server (to receive) share;
// it lives beside the generated code so that the client does not depend on
// the server.
//
//   v1::OpenStream open;
//   *open.mutable_options() = proto::TrackerOptionsToProto(options);
//   ...
//   core::TrackerOptions o = server_defaults;
//   MOANA_RETURN_IF_ERROR(proto::ApplyTrackerOptionsProto(open.options(), "open.options.", &o));
#ifndef MOANA_PROTO_TRACKER_OPTIONS_PROTO_H_
#define MOANA_PROTO_TRACKER_OPTIONS_PROTO_H_

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"
#include "core/tracker/tracker.h"
#include "moana/v1/tracker.pb.h"

namespace moana::proto {

/// Every per-stream field of `options` (OptionOrigin::kUser), set in the
/// proto, so that the receiver uses exactly these values.
v1::TrackerOptions TrackerOptionsToProto(const core::TrackerOptions& options);

/// Sets in `options` every field present in `proto` (a set optional scalar,
/// a non-zero enum); absent fields keep their value (the receiver's
/// defaults). Each present value is checked against the table's bounds:
/// INVALID_ARGUMENT "<prefix><name>: <value> is not in <bounds>", or
/// "<prefix><name>: unknown value N" for an enum. `options` may be partly
/// written when it fails. Cross-field rules are TrackerOptions::Validate's.
absl::Status ApplyTrackerOptionsProto(const v1::TrackerOptions& proto, absl::string_view prefix,
                                      core::TrackerOptions* options);

/// For the completeness test: the table's per-stream fields with no proto
/// field of that path and type, and the proto's scalar fields (by path) that
/// are not per-stream fields of the table. Both empty when they agree.
std::vector<std::string> TableFieldsMissingFromProto();
std::vector<std::string> ProtoFieldsMissingFromTable();

}  // namespace moana::proto

#endif  // MOANA_PROTO_TRACKER_OPTIONS_PROTO_H_
