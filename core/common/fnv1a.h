// FNV-1a, 64 bits: the checksum that our versioned state blobs end with
// (appearance models, the camera-motion estimator's snapshot). Not a
// cryptographic hash; its value is fixed by the FNV specification, so a
// blob stored by one release verifies in the next.
//
//   writer.U64(common::Fnv1a64(writer.bytes()));
#ifndef MOANA_CORE_COMMON_FNV1A_H_
#define MOANA_CORE_COMMON_FNV1A_H_

#include <cstddef>
#include <cstdint>

#include "absl/strings/string_view.h"

namespace moana::common {

inline constexpr uint64_t kFnv1a64Offset = 0xcbf29ce484222325ULL;
inline constexpr uint64_t kFnv1a64Prime = 0x100000001b3ULL;

// The FNV-1a 64 hash of `n` bytes at `data`.
inline uint64_t Fnv1a64(const void* data, size_t n) {
  const auto* p = static_cast<const unsigned char*>(data);
  uint64_t h = kFnv1a64Offset;
  for (size_t i = 0; i < n; ++i) h = (h ^ p[i]) * kFnv1a64Prime;
  return h;
}

inline uint64_t Fnv1a64(absl::string_view bytes) { return Fnv1a64(bytes.data(), bytes.size()); }

}  // namespace moana::common

#endif  // MOANA_CORE_COMMON_FNV1A_H_
