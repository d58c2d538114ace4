// Little-endian binary fields for versioned state blobs (snapshots of the
// camera-motion estimator, the pole collector, appearance models): a writer
// that appends and a reader whose every read past the end fails (ok() turns
// false and stays false) instead of reading garbage, so a caller checks once
// at the end. LoadLittleEndian reads one field at a known offset of a blob
// whose size was checked before.
#ifndef MOANA_CORE_COMMON_BYTE_IO_H_
#define MOANA_CORE_COMMON_BYTE_IO_H_

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>

#include "absl/strings/string_view.h"

namespace moana::common {

// The unsigned little-endian integer of `bytes` (1 to 8) bytes at `p`.
inline uint64_t LoadLittleEndian(const unsigned char* p, int bytes) {
  uint64_t v = 0;
  for (int i = 0; i < bytes; ++i) v |= static_cast<uint64_t>(p[i]) << (8 * i);
  return v;
}

class ByteWriter {
 public:
  void Raw(const void* p, size_t n) { out_.append(static_cast<const char*>(p), n); }
  void U8(uint8_t v) { out_.push_back(static_cast<char>(v)); }
  void U16(uint16_t v) { Le(v, 2); }
  void U32(uint32_t v) { Le(v, 4); }
  void I64(int64_t v) { Le(static_cast<uint64_t>(v), 8); }
  void U64(uint64_t v) { Le(v, 8); }
  void F64(double v) {
    uint64_t bits;
    std::memcpy(&bits, &v, 8);
    Le(bits, 8);
  }
  void F32(float v) {
    uint32_t bits;
    std::memcpy(&bits, &v, 4);
    Le(bits, 4);
  }
  std::string& bytes() { return out_; }

 private:
  void Le(uint64_t v, int n) {
    for (int i = 0; i < n; ++i) out_.push_back(static_cast<char>((v >> (8 * i)) & 0xFF));
  }
  std::string out_;
};

class ByteReader {
 public:
  explicit ByteReader(absl::string_view in) : in_(in) {}
  bool ok() const { return ok_; }
  size_t remaining() const { return ok_ ? in_.size() - pos_ : 0; }
  const char* Raw(size_t n) {
    if (!Need(n)) return nullptr;
    const char* p = in_.data() + pos_;
    pos_ += n;
    return p;
  }
  uint8_t U8() { return static_cast<uint8_t>(Le(1)); }
  uint16_t U16() { return static_cast<uint16_t>(Le(2)); }
  uint32_t U32() { return static_cast<uint32_t>(Le(4)); }
  int64_t I64() { return static_cast<int64_t>(Le(8)); }
  double F64() {
    const uint64_t bits = Le(8);
    double v;
    std::memcpy(&v, &bits, 8);
    return v;
  }
  float F32() {
    const uint32_t bits = static_cast<uint32_t>(Le(4));
    float v;
    std::memcpy(&v, &bits, 4);
    return v;
  }

 private:
  bool Need(size_t n) {
    if (!ok_ || in_.size() - pos_ < n) ok_ = false;
    return ok_;
  }
  uint64_t Le(int n) {
    if (!Need(n)) return 0;
    const uint64_t v = LoadLittleEndian(reinterpret_cast<const unsigned char*>(in_.data()) + pos_, n);
    pos_ += n;
    return v;
  }
  absl::string_view in_;
  size_t pos_ = 0;
  bool ok_ = true;
};

}  // namespace moana::common

#endif  // MOANA_CORE_COMMON_BYTE_IO_H_
