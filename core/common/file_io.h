// Whole-file reads for the tools and the server (TLS material, config
// files, calibrations, frames to send): one definition of how a file that
// cannot be opened or read is reported.
//
//   MOANA_ASSIGN_OR_RETURN(std::string pem, common::ReadFile(options.tls_cert_file));
#ifndef MOANA_CORE_COMMON_FILE_IO_H_
#define MOANA_CORE_COMMON_FILE_IO_H_

#include <string>

#include "absl/status/statusor.h"

namespace moana::common {

// The bytes of the file at `path`. NOT_FOUND "<path>: cannot open" when it
// cannot be opened, DATA_LOSS "<path>: read error" when reading it fails.
// Thread-safe.
absl::StatusOr<std::string> ReadFile(const std::string& path);

}  // namespace moana::common

#endif  // MOANA_CORE_COMMON_FILE_IO_H_
