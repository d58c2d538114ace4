// Whole-file reads (see file_io.h).
#include "core/common/file_io.h"

#include <fstream>
#include <sstream>

#include "absl/strings/str_cat.h"

namespace moana::common {

absl::StatusOr<std::string> ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": cannot open"));
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) return absl::DataLossError(absl::StrCat(path, ": read error"));
  return ss.str();
}

}  // namespace moana::common
