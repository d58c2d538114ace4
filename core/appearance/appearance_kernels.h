// Internal: the hot loops of the appearance model (match counting for eq. 10
// and the nearest-sample search for eq. 8), in a scalar, an AVX2 and an
// AVX-512 (BW/VL) version chosen at run time. Not part of the public API; the
// tests use it to force a path.
//
//   appearance_internal::PlanarView view = ...;
//   uint64_t matches = appearance_internal::CountMatches(ActiveKernel(), view, spec);
//
// Every version gives exactly the same integers for the same input (the
// tests compare them on random data). Only this translation unit is compiled
// with AVX code, through target attributes; the library still runs on a CPU
// with neither AVX2 nor AVX-512.
//
// Environment: MOANA_APPEARANCE_KERNEL=scalar|avx2|avx512 picks the default
// kernel at first use (a kernel the CPU lacks falls back to the best one it
// has).
#ifndef MOANA_CORE_APPEARANCE_APPEARANCE_KERNELS_H_
#define MOANA_CORE_APPEARANCE_APPEARANCE_KERNELS_H_

#include <cstddef>
#include <cstdint>
#include <optional>

namespace moana::core::appearance_internal {

enum class Kernel { kScalar = 0, kAvx2 = 1, kAvx512 = 2 };

const char* KernelName(Kernel kernel);
// Whether this CPU can run `kernel`.
bool KernelSupported(Kernel kernel);
// The kernel used by AppearanceModel: the testing override if set, else the
// environment's choice, else the best supported one.
Kernel ActiveKernel();
// Forces a kernel (must be supported) or, with nullopt, restores the default.
// Not thread-safe with concurrent model use; for tests and benchmarks.
void SetKernelForTesting(std::optional<Kernel> kernel);

// Units (cells) are processed in blocks of this many; every plane, mask and
// count array is padded with zeros to a multiple of it.
inline constexpr int kUnitBlock = 64;

// Which channels of a feature vector form which group, and the thresholds.
// A sample matches when, for every enabled group, the squared distance d2
// (integer) is below the group's threshold: d2 < t (t = ceil(tau^2), so the
// test is exactly d < tau). Thresholds are in 1..65025 (tau <= 255).
struct MatchSpec {
  int color = -1;  // first of 3 channels, -1 when off
  int lbp = -1;    // 1 channel, -1 when off
  int grad = -1;   // first of 2 channels, -1 when off
  uint32_t color_t = 0;
  uint32_t lbp_t = 0;
  uint32_t lbp_limit = 0;  // smallest L with L*L >= lbp_t: |d| < L <=> d*d < lbp_t
  uint32_t grad_t = 0;
};

// One observation against the stored samples of one model.
struct PlanarView {
  const uint8_t* obs = nullptr;      // channel c of unit u at obs[c * obs_stride + u]
  size_t obs_stride = 0;             // >= padded_units
  const uint8_t* mask = nullptr;     // padded_units bytes, 0xFF visible / 0 not
  const uint8_t* counts = nullptr;   // padded_units bytes, samples stored per unit
  const uint8_t* samples = nullptr;  // sample k, channel c, unit u at
                                     // samples[(k * channels + c) * plane_stride + u]
  size_t plane_stride = 0;           // >= padded_units
  int channels = 0;
  int units = 0;                     // real units
  int padded_units = 0;              // multiple of kUnitBlock
  int num_samples = 0;               // samples 0..num_samples-1 exist (max count)
};

// The number of (unit, sample k) pairs with mask[u] != 0, k < counts[u] and
// sample k matching the observation in every group of `spec`.
uint64_t CountMatches(Kernel kernel, const PlanarView& view, const MatchSpec& spec);

// For every unit u < padded_units: key[u] = min over k < counts[u] of
// max over enabled groups of min(d2_group, 65535); 0xFFFF when counts[u] == 0.
// (The mask is ignored: skipping invisible blocks was measured to cost more
// than it saves.) Used by the update when all groups share one tau: then
// min_k max_g (sqrt(d2_g) - tau) = sqrt(key) - tau exactly.
void MinKey(Kernel kernel, const PlanarView& view, const MatchSpec& spec, uint16_t* key);

// Eq. 8's learning rates of a w x h template in fixed point: for unit
// u = y * w + x, alpha[u] = ((gx[x] * gy[y] + 2^14) >> 15) * t[u] when
// mask[u] != 0, else 0. gx, gy and t are in [0, 2^15] (15 fractional bits),
// so every product fits 32 bits; all kernels give the same integers.
void LearningRates(Kernel kernel, const uint32_t* gx, const uint32_t* gy, int w, int h,
                   const uint32_t* t, const uint8_t* mask, uint32_t* alpha);

}  // namespace moana::core::appearance_internal

#endif  // MOANA_CORE_APPEARANCE_APPEARANCE_KERNELS_H_
