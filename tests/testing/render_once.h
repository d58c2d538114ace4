// Renders a generated sequence into a folder shared by test processes, once.
// ctest runs the tests of one binary (and of several binaries) as separate
// processes at the same time; two of them rendering one folder in place
// would write into each other's files. So a sequence is rendered into a
// folder of this process's own and renamed into place (atomic on one file
// system); a process that finds the folder already there discards its copy.
#ifndef MOANA_TESTS_TESTING_RENDER_ONCE_H_
#define MOANA_TESTS_TESTING_RENDER_ONCE_H_

#include <unistd.h>

#include <filesystem>
#include <string>
#include <system_error>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "core/synth/synth.h"

namespace moana::testing {

// OK once `dir` holds the sequence `options` renders (by this process or
// another); the generator's error otherwise.
inline absl::Status RenderOnce(core::SynthOptions options, const std::string& dir) {
  namespace fs = std::filesystem;
  if (fs::exists(dir + "/seqinfo.ini")) return absl::OkStatus();
  const std::string tmp = absl::StrCat(dir, ".tmp-", ::getpid());
  std::error_code ec;
  fs::remove_all(tmp, ec);
  fs::create_directories(fs::path(dir).parent_path(), ec);
  options.overwrite = true;
  absl::Status st = core::GenerateSequence(options, tmp);
  if (!st.ok()) return st;
  fs::rename(tmp, dir, ec);
  if (ec) {
    fs::remove_all(tmp, ec);  // another process got there first
    if (!fs::exists(dir + "/seqinfo.ini")) {
      return absl::InternalError(absl::StrCat("cannot rename ", tmp, " to ", dir));
    }
  }
  return absl::OkStatus();
}

}  // namespace moana::testing

#endif  // MOANA_TESTS_TESTING_RENDER_ONCE_H_
