// A small, fast, seedable random generator whose whole state is two 64-bit
// words, so that a tracker snapshot can store and restore it exactly and the
// same input always gives the same output (xoroshiro128+ family, seeded with
// splitmix64). Not thread-safe: one per stream.
#ifndef MOANA_CORE_COMMON_RANDOM_H_
#define MOANA_CORE_COMMON_RANDOM_H_

#include <array>
#include <cstdint>

namespace moana::common {

class Rng {
 public:
  explicit Rng(uint64_t seed = 0x6d6f616e61ULL) { Seed(seed); }

  void Seed(uint64_t seed) {
    uint64_t z = seed;
    for (auto& s : state_) s = SplitMix(z);
  }

  // Uniform 64-bit value.
  uint64_t Next() {
    const uint64_t s0 = state_[0];
    uint64_t s1 = state_[1];
    const uint64_t result = Rotl(s0 + s1, 17) + s0;  // xoroshiro128++
    s1 ^= s0;
    state_[0] = Rotl(s0, 49) ^ s1 ^ (s1 << 21);
    state_[1] = Rotl(s1, 28);
    return result;
  }

  // Uniform in [0, 1) with 53 bits.
  double Uniform() { return static_cast<double>(Next() >> 11) * 0x1.0p-53; }

  // Uniform 32-bit value.
  uint32_t Next32() { return static_cast<uint32_t>(Next() >> 32); }

  // Uniform integer in [0, bound), bound > 0 (Lemire's multiply-shift; the
  // tiny bias for bounds near 2^32 does not matter here).
  uint32_t Below(uint32_t bound) {
    return static_cast<uint32_t>((static_cast<uint64_t>(Next32()) * bound) >> 32);
  }

  std::array<uint64_t, 2> state() const { return state_; }
  void set_state(const std::array<uint64_t, 2>& s) { state_ = s; }

 private:
  static uint64_t Rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  static uint64_t SplitMix(uint64_t& z) {
    uint64_t r = (z += 0x9e3779b97f4a7c15ULL);
    r = (r ^ (r >> 30)) * 0xbf58476d1ce4e5b9ULL;
    r = (r ^ (r >> 27)) * 0x94d049bb133111ebULL;
    return r ^ (r >> 31);
  }

  std::array<uint64_t, 2> state_{};
};

}  // namespace moana::common

#endif  // MOANA_CORE_COMMON_RANDOM_H_
