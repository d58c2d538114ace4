// Fuzz target: the image header check that runs on every frame a client
// sends, before anything is decoded (server/image_header.h).
//
// Input: the encoded frame's bytes.
#include <cstdint>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "server/image_header.h"
#include "tests/fuzz/fuzz_support.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  // A copy of exactly `size` bytes, so that a read past the end is seen by
  // AddressSanitizer.
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  const absl::string_view view(bytes);
  absl::StatusOr<moana::server::ImageSize> s = moana::server::ReadImageSize(view);
  moana::fuzz::CheckError(s.status(), "ReadImageSize", {absl::StatusCode::kInvalidArgument});
  if (!s.ok()) {
    moana::fuzz::Check(s.status().message().find("frame.image") != absl::string_view::npos,
                       "ReadImageSize's error does not name frame.image: " +
                           s.status().ToString());
    return 0;
  }
  moana::fuzz::Check(s->width > 0 && s->height > 0,
                     absl::StrCat("ReadImageSize accepted ", s->width, "x", s->height));
  const absl::Status whole = moana::server::CheckImageComplete(view, s->jpeg);
  moana::fuzz::CheckError(whole, "CheckImageComplete", {absl::StatusCode::kInvalidArgument});
  return 0;
}
