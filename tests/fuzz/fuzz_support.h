// Shared by the fuzz targets of tests/fuzz/: each target is a plain
// `LLVMFuzzerTestOneInput` that feeds one parser of outside input and checks
// the parser's contract, not just that it returns. A broken contract aborts
// with a message (libFuzzer reports it as a crash; the GoogleTest replay
// driver, fuzz_replay_test.cc, dies and ctest shows the message).
//
//   extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
//     moana::fuzz::Input in(data, size);
//     absl::Status s = Parse(in.Rest());
//     moana::fuzz::CheckError(s, "Parse", {absl::StatusCode::kInvalidArgument});
//     return 0;
//   }
#ifndef MOANA_TESTS_FUZZ_FUZZ_SUPPORT_H_
#define MOANA_TESTS_FUZZ_FUZZ_SUPPORT_H_

#include <unistd.h>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <initializer_list>
#include <string>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"

namespace moana::fuzz {

// Prints "fuzz contract broken: <what>" and aborts.
[[noreturn]] inline void Fail(const std::string& what) {
  std::fprintf(stderr, "fuzz contract broken: %s\n", what.c_str());
  std::fflush(stderr);
  std::abort();
}

inline void Check(bool ok, const std::string& what) {
  if (!ok) Fail(what);
}

// A non-OK status must carry one of `allowed` codes and a message (the
// project's errors name the field; an empty message names nothing).
inline void CheckError(const absl::Status& s, const char* call,
                       std::initializer_list<absl::StatusCode> allowed) {
  if (s.ok()) return;
  bool known = false;
  for (absl::StatusCode c : allowed) known = known || s.code() == c;
  Check(known, std::string(call) + " returned an unexpected code: " + s.ToString());
  Check(!s.message().empty(), std::string(call) + " returned an error without a message");
}

// Reads a fuzz input front to back: small integers and doubles for the
// choices a target makes, then the rest as the text or bytes to parse.
// Reading past the end gives zeros (so every input is a valid choice).
class Input {
 public:
  Input(const uint8_t* data, size_t size) : data_(data), size_(size) {}

  uint8_t Byte() { return pos_ < size_ ? data_[pos_++] : 0; }
  uint32_t U32() {
    uint32_t v = 0;
    for (int i = 0; i < 4; ++i) v |= static_cast<uint32_t>(Byte()) << (8 * i);
    return v;
  }
  uint64_t U64() { return static_cast<uint64_t>(U32()) | (static_cast<uint64_t>(U32()) << 32); }
  // Any bit pattern: NaN, infinities and denormals included.
  double Double() {
    const uint64_t bits = U64();
    double d;
    std::memcpy(&d, &bits, sizeof d);
    return d;
  }
  // A double from a small set of ordinary values and edge cases, or any bit
  // pattern, chosen by the next byte.
  double Number() {
    static constexpr double kValues[] = {0, 1, -1, 0.5, 2, 100, 1e-300, 1e300, -1e300, 768, 576};
    const uint8_t b = Byte();
    if (b < 128) return static_cast<double>(static_cast<int8_t>(Byte())) * 0.25;
    if (b < 200) return kValues[b % (sizeof(kValues) / sizeof(kValues[0]))];
    return Double();
  }
  // Up to `max` bytes, the length chosen by the next two bytes.
  std::string Bytes(size_t max) {
    const size_t high = Byte();
    const size_t low = Byte();
    const size_t n = std::min<size_t>((high << 8 | low) % (max + 1), size_ - pos_);
    std::string out(reinterpret_cast<const char*>(data_ + pos_), n);
    pos_ += n;
    return out;
  }
  // The next `n` bytes (fewer at the end).
  std::string Take(size_t n) {
    n = std::min(n, size_ - pos_);
    std::string out(reinterpret_cast<const char*>(data_ + pos_), n);
    pos_ += n;
    return out;
  }
  std::string Rest() {
    std::string out(reinterpret_cast<const char*>(data_ + pos_), size_ - pos_);
    pos_ = size_;
    return out;
  }
  bool empty() const { return pos_ >= size_; }

 private:
  const uint8_t* data_;
  size_t size_;
  size_t pos_ = 0;
};

// A scratch file of this process (the parsers that take a path): `bytes`
// written to it, its path returned. Reused by every input.
inline std::string WriteScratchFile(absl::string_view bytes, const char* suffix) {
  const char* dir = std::getenv("TMPDIR");
  const std::string path = std::string(dir != nullptr && *dir != '\0' ? dir : "/tmp") +
                           "/moana-fuzz-" + std::to_string(getpid()) + suffix;
  std::FILE* f = std::fopen(path.c_str(), "wb");
  Check(f != nullptr, "cannot create the scratch file " + path);
  Check(std::fwrite(bytes.data(), 1, bytes.size(), f) == bytes.size(),
        "cannot write the scratch file " + path);
  std::fclose(f);
  return path;
}

}  // namespace moana::fuzz

#endif  // MOANA_TESTS_FUZZ_FUZZ_SUPPORT_H_
