// The size an encoded frame declares, read from its header before anything
// is decoded. A small PNG or JPEG can declare 20000 x 20000 pixels: decoding
// it costs seconds of CPU and gigabytes of memory (a decompression bomb), so
// the session checks the declared size against the stream's and a pixel cap
// first, and decodes only what passes.
//
//   absl::StatusOr<ImageSize> size = ReadImageSize(bytes);  // no decoding
//
// Thread-safe (a pure function).
#ifndef MOANA_SERVER_IMAGE_HEADER_H_
#define MOANA_SERVER_IMAGE_HEADER_H_

#include <cstdint>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace moana::server {

struct ImageSize {
  int64_t width = 0;
  int64_t height = 0;
  bool jpeg = false;  // else PNG
};

// The width and height in a JPEG's first frame header (SOF0-SOF15 except
// the DHT/JPG/DAC markers) or a PNG's IHDR chunk. INVALID_ARGUMENT naming
// `frame.image` for bytes of another format, a header cut short, or a zero
// size. Reads at most the bytes before the frame header (JPEG) or 33 (PNG).
absl::StatusOr<ImageSize> ReadImageSize(absl::string_view bytes);

// Whether the file is whole: a JPEG has its end-of-image marker (FF D9)
// after its last start-of-scan (trailing bytes after it are allowed), a PNG
// ends with its IEND chunk. A cut file still decodes (libjpeg fills what is
// missing with grey and only warns), so it is refused before decoding:
// INVALID_ARGUMENT "frame.image: ... truncated". `jpeg` as ReadImageSize
// found it.
absl::Status CheckImageComplete(absl::string_view bytes, bool jpeg);

}  // namespace moana::server

#endif  // MOANA_SERVER_IMAGE_HEADER_H_
