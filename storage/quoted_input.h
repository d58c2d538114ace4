// QuoteInput: how an error message shows a value the client sent (a stream
// id, a page token, a site, a query parameter): quoted, at most
// kQuotedInputBytes of it, non-printable bytes escaped, and the full length
// when it was cut. So that a message never grows with the input: gRPC sends
// the message in a trailer, and a trailer over the metadata limit (8 KB)
// turns the caller's INVALID_ARGUMENT into RESOURCE_EXHAUSTED.
//
//   QuoteInput("cam-1")                -> 'cam-1'
//   QuoteInput(std::string(9000, 'x')) -> 'xxx...xxx...' (9000 bytes)
//
// In storage/ because it is the lowest layer the store's and the server's
// messages share (core/ quotes no client input).
#ifndef MOANA_STORAGE_QUOTED_INPUT_H_
#define MOANA_STORAGE_QUOTED_INPUT_H_

#include <cstddef>
#include <string>

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"

namespace moana::storage {

inline constexpr size_t kQuotedInputBytes = 64;

// `input` in single quotes, cut to kQuotedInputBytes ("..." and the length
// appended when cut), C-escaped. Thread-safe.
inline std::string QuoteInput(absl::string_view input) {
  if (input.size() <= kQuotedInputBytes) return absl::StrCat("'", absl::CHexEscape(input), "'");
  return absl::StrCat("'", absl::CHexEscape(input.substr(0, kQuotedInputBytes)), "...' (",
                      input.size(), " bytes)");
}

}  // namespace moana::storage

#endif  // MOANA_STORAGE_QUOTED_INPUT_H_
