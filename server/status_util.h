// The one place where absl::Status becomes grpc::Status. Both use the
// canonical codes with the same numbers; the message is kept as is.
//
//   reactor->Finish(ToGrpcStatus(absl::NotFoundError("stream_id 'cam1': unknown stream")));
#ifndef MOANA_SERVER_STATUS_UTIL_H_
#define MOANA_SERVER_STATUS_UTIL_H_

#include <string>

#include "absl/status/status.h"
#include "grpcpp/support/status.h"

namespace moana::server {

// Same code, same message; OK stays OK.
grpc::Status ToGrpcStatus(const absl::Status& status);

// Upper-case code name as in google.rpc.Code ("INVALID_ARGUMENT"): the label
// of the error metrics.
std::string CodeName(absl::StatusCode code);

}  // namespace moana::server

#endif  // MOANA_SERVER_STATUS_UTIL_H_
