#include "server/image_header.h"

#include "absl/strings/str_cat.h"

namespace moana::server {
namespace {

absl::Status Bad(absl::string_view what) {
  return absl::InvalidArgumentError(absl::StrCat("frame.image: ", what));
}

uint32_t Be16(absl::string_view b, size_t at) {
  return (static_cast<uint32_t>(static_cast<uint8_t>(b[at])) << 8) |
         static_cast<uint8_t>(b[at + 1]);
}

uint32_t Be32(absl::string_view b, size_t at) { return (Be16(b, at) << 16) | Be16(b, at + 2); }

absl::StatusOr<ImageSize> PngSize(absl::string_view b) {
  // Signature (8), IHDR length (4), "IHDR" (4), width (4), height (4).
  if (b.size() < 24) return Bad("PNG header cut short");
  if (b.substr(12, 4) != "IHDR") return Bad("PNG without an IHDR chunk first");
  ImageSize s{Be32(b, 16), Be32(b, 20), false};
  if (s.width == 0 || s.height == 0) return Bad("PNG declares a zero size");
  return s;
}

absl::StatusOr<ImageSize> JpegSize(absl::string_view b) {
  size_t at = 2;  // after SOI
  while (true) {
    // Markers may be preceded by any number of 0xFF fill bytes.
    while (at < b.size() && static_cast<uint8_t>(b[at]) == 0xFF) ++at;
    if (at >= b.size()) return Bad("JPEG ends before its frame header");
    const uint8_t marker = static_cast<uint8_t>(b[at++]);
    if (marker == 0xD8 || marker == 0x01 || (marker >= 0xD0 && marker <= 0xD7)) continue;
    if (marker == 0xD9 || marker == 0xDA) return Bad("JPEG has no frame header before its data");
    if (at + 2 > b.size()) return Bad("JPEG segment cut short");
    const uint32_t length = Be16(b, at);
    if (length < 2) return Bad("JPEG segment with a bad length");
    const bool frame_header = marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 &&
                              marker != 0xC8 && marker != 0xCC;
    if (frame_header) {
      // Length (2), precision (1), height (2), width (2).
      if (at + 7 > b.size() || length < 7) return Bad("JPEG frame header cut short");
      ImageSize s{Be16(b, at + 5), Be16(b, at + 3), true};
      if (s.width == 0 || s.height == 0) return Bad("JPEG declares a zero size");
      return s;
    }
    at += length;
  }
}

}  // namespace

absl::StatusOr<ImageSize> ReadImageSize(absl::string_view bytes) {
  static constexpr char kPng[] = "\x89PNG\r\n\x1a\n";
  if (bytes.size() >= 8 && bytes.substr(0, 8) == absl::string_view(kPng, 8)) {
    return PngSize(bytes);
  }
  if (bytes.size() >= 2 && static_cast<uint8_t>(bytes[0]) == 0xFF &&
      static_cast<uint8_t>(bytes[1]) == 0xD8) {
    return JpegSize(bytes);
  }
  return Bad(absl::StrCat(bytes.size(), " bytes are neither a JPEG nor a PNG image"));
}

absl::Status CheckImageComplete(absl::string_view bytes, bool jpeg) {
  if (jpeg) {
    // The scan data stuffs every FF byte (FF 00), so an FF D9 after the last
    // FF DA can only be the end marker.
    const size_t sos = bytes.rfind("\xFF\xDA");
    if (sos != absl::string_view::npos &&
        bytes.find("\xFF\xD9", sos + 2) != absl::string_view::npos) {
      return absl::OkStatus();
    }
    return absl::InvalidArgumentError(absl::StrCat(
        "frame.image: a JPEG of ", bytes.size(),
        " bytes without its end-of-image marker after the scan: truncated"));
  }
  // IEND: length 0, type, CRC AE 42 60 82.
  constexpr absl::string_view kIend("\0\0\0\0IEND\xAE\x42\x60\x82", 12);
  if (bytes.size() >= kIend.size() && bytes.substr(bytes.size() - kIend.size()) == kIend) {
    return absl::OkStatus();
  }
  return absl::InvalidArgumentError(absl::StrCat(
      "frame.image: a PNG of ", bytes.size(), " bytes that does not end with its IEND chunk: truncated"));
}

}  // namespace moana::server
