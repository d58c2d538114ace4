// The one place where absl::Status becomes grpc::Status. Both use the
// canonical codes with the same numbers; the message is kept (cut when over
// 1 KB).
//
//   reactor->Finish(ToGrpcStatus(absl::NotFoundError("stream_id 'cam1': unknown stream")));
#ifndef MOANA_SERVER_STATUS_UTIL_H_
#define MOANA_SERVER_STATUS_UTIL_H_

#include <cstddef>
#include <string>

#include "absl/status/status.h"
#include "grpcpp/support/status.h"

namespace moana::server {

// Same code, same message; OK stays OK. A message over
// kMaxStatusMessageBytes is cut there (its length appended): gRPC sends it
// in a trailer, and a trailer over the metadata limit (8 KB) would turn the
// status into RESOURCE_EXHAUSTED. Messages quote client input cut to 64
// bytes (storage::QuoteInput); this is the backstop for one that does not.
inline constexpr size_t kMaxStatusMessageBytes = 1024;
grpc::Status ToGrpcStatus(const absl::Status& status);

// Upper-case code name as in google.rpc.Code ("INVALID_ARGUMENT"): the label
// of the error metrics.
std::string CodeName(absl::StatusCode code);

}  // namespace moana::server

#endif  // MOANA_SERVER_STATUS_UTIL_H_
