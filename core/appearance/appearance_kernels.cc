#include "core/appearance/appearance_kernels.h"

#include <immintrin.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>

namespace moana::core::appearance_internal {
namespace {

#define MOANA_AVX2 __attribute__((target("avx2,popcnt")))
#define MOANA_AVX512 __attribute__((target("avx512f,avx512bw,avx512vl,avx2,popcnt")))

// ---------------------------------------------------------------- scalar

inline const uint8_t* SamplePlane(const PlanarView& v, int k, int c) {
  return v.samples + (static_cast<size_t>(k) * v.channels + c) * v.plane_stride;
}
inline const uint8_t* ObsPlane(const PlanarView& v, int c) { return v.obs + c * v.obs_stride; }

inline uint32_t Sq(int d) { return static_cast<uint32_t>(d * d); }

// The first plane of each enabled group: of sample k (s*) and of the
// observation (o*); null for a group that is off.
struct GroupPlanes {
  const uint8_t *sc, *sl, *sg, *oc, *ol, *og;
};

template <bool kColor, bool kLbp, bool kGrad>
inline GroupPlanes GroupPlanesOf(const PlanarView& v, const MatchSpec& s, int k) {
  return {kColor ? SamplePlane(v, k, s.color) : nullptr, kLbp ? SamplePlane(v, k, s.lbp) : nullptr,
          kGrad ? SamplePlane(v, k, s.grad) : nullptr,   kColor ? ObsPlane(v, s.color) : nullptr,
          kLbp ? ObsPlane(v, s.lbp) : nullptr,           kGrad ? ObsPlane(v, s.grad) : nullptr};
}

template <bool kColor, bool kLbp, bool kGrad>
uint64_t CountScalar(const PlanarView& v, const MatchSpec& s) {
  uint64_t total = 0;
  for (int k = 0; k < v.num_samples; ++k) {
    const auto [sc, sl, sg, oc, ol, og] = GroupPlanesOf<kColor, kLbp, kGrad>(v, s, k);
    uint32_t count = 0;
    for (int u = 0; u < v.units; ++u) {
      uint32_t ok = (v.mask[u] != 0) & (v.counts[u] > k);
      if (kColor) {
        const uint32_t d2 = Sq(oc[u] - sc[u]) + Sq(oc[u + v.obs_stride] - sc[u + v.plane_stride]) +
                            Sq(oc[u + 2 * v.obs_stride] - sc[u + 2 * v.plane_stride]);
        ok &= d2 < s.color_t;
      }
      if (kLbp) ok &= Sq(ol[u] - sl[u]) < s.lbp_t;
      if (kGrad) {
        const uint32_t d2 = Sq(og[u] - sg[u]) + Sq(og[u + v.obs_stride] - sg[u + v.plane_stride]);
        ok &= d2 < s.grad_t;
      }
      count += ok;
    }
    total += count;
  }
  return total;
}

template <bool kColor, bool kLbp, bool kGrad>
void MinKeyScalar(const PlanarView& v, const MatchSpec& s, uint16_t* key) {
  std::fill(key, key + v.padded_units, uint16_t{0xFFFF});
  for (int k = 0; k < v.num_samples; ++k) {
    const auto [sc, sl, sg, oc, ol, og] = GroupPlanesOf<kColor, kLbp, kGrad>(v, s, k);
    for (int u = 0; u < v.units; ++u) {
      uint32_t m = 0;
      if (kColor) {
        const uint32_t d2 = Sq(oc[u] - sc[u]) + Sq(oc[u + v.obs_stride] - sc[u + v.plane_stride]) +
                            Sq(oc[u + 2 * v.obs_stride] - sc[u + 2 * v.plane_stride]);
        m = std::max(m, std::min<uint32_t>(d2, 65535));
      }
      if (kLbp) m = std::max(m, Sq(ol[u] - sl[u]));
      if (kGrad) {
        const uint32_t d2 = Sq(og[u] - sg[u]) + Sq(og[u + v.obs_stride] - sg[u + v.plane_stride]);
        m = std::max(m, std::min<uint32_t>(d2, 65535));
      }
      const uint16_t cand = v.counts[u] > k ? static_cast<uint16_t>(m) : uint16_t{0xFFFF};
      key[u] = std::min(key[u], cand);
    }
  }
}

inline uint32_t RateScalar(uint32_t gx, uint32_t gy, uint32_t t, uint8_t mask) {
  const uint32_t g = (gx * gy + (1u << 14)) >> 15;
  return mask != 0 ? g * t : 0;
}

void LearningRatesScalar(const uint32_t* gx, const uint32_t* gy, int w, int h, const uint32_t* t,
                         const uint8_t* mask, uint32_t* alpha) {
  for (int y = 0; y < h; ++y) {
    const size_t row = static_cast<size_t>(y) * w;
    for (int x = 0; x < w; ++x) alpha[row + x] = RateScalar(gx[x], gy[y], t[row + x], mask[row + x]);
  }
}

// ---------------------------------------------------------------- AVX2

// The loops below are unit-block-outer, sample-inner: a block's observation
// planes are widened once and stay in registers with the block's result
// while the samples stream past. A sum of counts and a min do not depend on
// the order, so every kernel still gives the scalar integers.

MOANA_AVX2 inline __m256i Widen16Avx2(const uint8_t* p) {
  return _mm256_cvtepu8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(p)));
}

// Squared distance of `n` channels over 16 units against pre-widened
// observation planes, saturated to 65535.
template <int kN>
MOANA_AVX2 inline __m256i SqSum16PreAvx2(const __m256i* o, const uint8_t* s, size_t ss) {
  __m256i sum = _mm256_setzero_si256();
  for (int c = 0; c < kN; ++c) {
    const __m256i d = _mm256_sub_epi16(o[c], Widen16Avx2(s + c * ss));
    sum = _mm256_adds_epu16(sum, _mm256_mullo_epi16(d, d));
  }
  return sum;
}

// 0xFF bytes for the 32 units whose saturated squared distance is <= tm1.
template <int kN>
MOANA_AVX2 inline __m256i BelowMask32PreAvx2(const __m256i* lo_o, const __m256i* hi_o,
                                             const uint8_t* s, size_t ss, __m256i tm1) {
  const __m256i lo = SqSum16PreAvx2<kN>(lo_o, s, ss);
  const __m256i hi = SqSum16PreAvx2<kN>(hi_o, s + 16, ss);
  const __m256i ok_lo = _mm256_cmpeq_epi16(_mm256_min_epu16(lo, tm1), lo);
  const __m256i ok_hi = _mm256_cmpeq_epi16(_mm256_min_epu16(hi, tm1), hi);
  return _mm256_permute4x64_epi64(_mm256_packs_epi16(ok_lo, ok_hi), 0xD8);
}

template <bool kColor, bool kLbp, bool kGrad>
MOANA_AVX2 uint64_t CountAvx2(const PlanarView& v, const MatchSpec& s) {
  const __m256i ct = _mm256_set1_epi16(static_cast<int16_t>(s.color_t - 1));
  const __m256i gt = _mm256_set1_epi16(static_cast<int16_t>(s.grad_t - 1));
  const __m256i lt = _mm256_set1_epi8(static_cast<char>(s.lbp_limit - 1));
  const size_t sample_stride = static_cast<size_t>(v.channels) * v.plane_stride;
  const auto [sc0, sl0, sg0, oc, ol, og] = GroupPlanesOf<kColor, kLbp, kGrad>(v, s, 0);
  uint64_t total = 0;
  for (int u = 0; u < v.padded_units; u += 32) {
    const __m256i cnt = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(v.counts + u));
    const __m256i msk = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(v.mask + u));
    __m256i oc_lo[3], oc_hi[3], og_lo[2], og_hi[2], ol_b;
    if (kColor) {
      for (int c = 0; c < 3; ++c) {
        oc_lo[c] = Widen16Avx2(oc + c * v.obs_stride + u);
        oc_hi[c] = Widen16Avx2(oc + c * v.obs_stride + u + 16);
      }
    }
    if (kGrad) {
      for (int c = 0; c < 2; ++c) {
        og_lo[c] = Widen16Avx2(og + c * v.obs_stride + u);
        og_hi[c] = Widen16Avx2(og + c * v.obs_stride + u + 16);
      }
    }
    if (kLbp) ol_b = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(ol + u));
    for (int k = 0; k < v.num_samples; ++k) {
      const __m256i kp1 = _mm256_set1_epi8(static_cast<char>(k + 1));
      __m256i ok = _mm256_and_si256(_mm256_cmpeq_epi8(_mm256_max_epu8(cnt, kp1), cnt), msk);
      // counts[u] > k fails for every later k once it fails for this one.
      if (_mm256_testz_si256(ok, ok)) break;
      const size_t at = k * sample_stride + u;
      if (kColor) ok = _mm256_and_si256(ok, BelowMask32PreAvx2<3>(oc_lo, oc_hi, sc0 + at, v.plane_stride, ct));
      if (kLbp) {
        const __m256i b = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(sl0 + at));
        const __m256i ad = _mm256_sub_epi8(_mm256_max_epu8(ol_b, b), _mm256_min_epu8(ol_b, b));
        ok = _mm256_and_si256(ok, _mm256_cmpeq_epi8(_mm256_min_epu8(ad, lt), ad));
      }
      if (kGrad) ok = _mm256_and_si256(ok, BelowMask32PreAvx2<2>(og_lo, og_hi, sg0 + at, v.plane_stride, gt));
      total += static_cast<uint64_t>(__builtin_popcount(static_cast<uint32_t>(_mm256_movemask_epi8(ok))));
    }
  }
  return total;
}

template <bool kColor, bool kLbp, bool kGrad>
MOANA_AVX2 void MinKeyAvx2(const PlanarView& v, const MatchSpec& s, uint16_t* key) {
  const size_t sample_stride = static_cast<size_t>(v.channels) * v.plane_stride;
  const auto [sc0, sl0, sg0, oc, ol, og] = GroupPlanesOf<kColor, kLbp, kGrad>(v, s, 0);
  for (int u = 0; u < v.padded_units; u += 16) {
    const __m256i cnt = Widen16Avx2(v.counts + u);
    __m256i oc_w[3], og_w[2], ol_w[1];
    if (kColor) for (int c = 0; c < 3; ++c) oc_w[c] = Widen16Avx2(oc + c * v.obs_stride + u);
    if (kGrad) for (int c = 0; c < 2; ++c) og_w[c] = Widen16Avx2(og + c * v.obs_stride + u);
    if (kLbp) ol_w[0] = Widen16Avx2(ol + u);
    __m256i best = _mm256_set1_epi16(-1);  // 0xFFFF
    for (int k = 0; k < v.num_samples; ++k) {
      const __m256i valid = _mm256_cmpgt_epi16(cnt, _mm256_set1_epi16(static_cast<int16_t>(k)));
      if (_mm256_testz_si256(valid, valid)) break;  // and for every later k
      const size_t at = k * sample_stride + u;
      __m256i m = _mm256_setzero_si256();
      if (kColor) m = _mm256_max_epu16(m, SqSum16PreAvx2<3>(oc_w, sc0 + at, v.plane_stride));
      if (kLbp) m = _mm256_max_epu16(m, SqSum16PreAvx2<1>(ol_w, sl0 + at, v.plane_stride));
      if (kGrad) m = _mm256_max_epu16(m, SqSum16PreAvx2<2>(og_w, sg0 + at, v.plane_stride));
      best = _mm256_blendv_epi8(best, _mm256_min_epu16(best, m), valid);
    }
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(key + u), best);
  }
}

MOANA_AVX2 void LearningRatesAvx2(const uint32_t* gx, const uint32_t* gy, int w, int h,
                                  const uint32_t* t, const uint8_t* mask, uint32_t* alpha) {
  const __m256i half = _mm256_set1_epi32(1 << 14);
  const __m256i zero = _mm256_setzero_si256();
  for (int y = 0; y < h; ++y) {
    const size_t row = static_cast<size_t>(y) * w;
    const __m256i gyv = _mm256_set1_epi32(static_cast<int>(gy[y]));
    int x = 0;
    for (; x + 8 <= w; x += 8) {
      const __m256i gxv = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(gx + x));
      const __m256i g = _mm256_srli_epi32(_mm256_add_epi32(_mm256_mullo_epi32(gxv, gyv), half), 15);
      const __m256i tv = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(t + row + x));
      uint64_t m8;
      std::memcpy(&m8, mask + row + x, 8);
      const __m256i mv = _mm256_cvtepu8_epi32(_mm_cvtsi64_si128(static_cast<int64_t>(m8)));
      const __m256i visible = _mm256_xor_si256(_mm256_cmpeq_epi32(mv, zero), _mm256_set1_epi32(-1));
      _mm256_storeu_si256(reinterpret_cast<__m256i*>(alpha + row + x),
                          _mm256_and_si256(_mm256_mullo_epi32(g, tv), visible));
    }
    for (; x < w; ++x) alpha[row + x] = RateScalar(gx[x], gy[y], t[row + x], mask[row + x]);
  }
}

// ---------------------------------------------------------------- AVX-512

MOANA_AVX512 inline __m512i Widen32Avx512(const uint8_t* p) {
  return _mm512_cvtepu8_epi16(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(p)));
}

// Squared distance of `n` channels over 32 units against pre-widened
// observation planes, saturated to 65535.
template <int kN>
MOANA_AVX512 inline __m512i SqSum32PreAvx512(const __m512i* o, const uint8_t* s, size_t ss) {
  __m512i sum = _mm512_setzero_si512();
  for (int c = 0; c < kN; ++c) {
    const __m512i d = _mm512_sub_epi16(o[c], Widen32Avx512(s + c * ss));
    sum = _mm512_adds_epu16(sum, _mm512_mullo_epi16(d, d));
  }
  return sum;
}

template <int kN>
MOANA_AVX512 inline __mmask64 BelowMask64PreAvx512(const __m512i* lo_o, const __m512i* hi_o,
                                                   const uint8_t* s, size_t ss, __m512i t) {
  const __mmask32 lo = _mm512_cmplt_epu16_mask(SqSum32PreAvx512<kN>(lo_o, s, ss), t);
  const __mmask32 hi = _mm512_cmplt_epu16_mask(SqSum32PreAvx512<kN>(hi_o, s + 32, ss), t);
  return static_cast<__mmask64>(lo) | (static_cast<__mmask64>(hi) << 32);
}

template <bool kColor, bool kLbp, bool kGrad>
MOANA_AVX512 uint64_t CountAvx512(const PlanarView& v, const MatchSpec& s) {
  const __m512i ct = _mm512_set1_epi16(static_cast<int16_t>(s.color_t));
  const __m512i gt = _mm512_set1_epi16(static_cast<int16_t>(s.grad_t));
  const __m512i lt = _mm512_set1_epi8(static_cast<char>(s.lbp_limit));
  const size_t sample_stride = static_cast<size_t>(v.channels) * v.plane_stride;
  const auto [sc0, sl0, sg0, oc, ol, og] = GroupPlanesOf<kColor, kLbp, kGrad>(v, s, 0);
  uint64_t total = 0;
  for (int u = 0; u < v.padded_units; u += 64) {
    const __m512i msk = _mm512_loadu_si512(v.mask + u);
    const __mmask64 visible = _mm512_test_epi8_mask(msk, msk);
    if (visible == 0) continue;
    const __m512i cnt = _mm512_loadu_si512(v.counts + u);
    __m512i oc_lo[3], oc_hi[3], og_lo[2], og_hi[2], ol_b;
    if (kColor) {
      for (int c = 0; c < 3; ++c) {
        oc_lo[c] = Widen32Avx512(oc + c * v.obs_stride + u);
        oc_hi[c] = Widen32Avx512(oc + c * v.obs_stride + u + 32);
      }
    }
    if (kGrad) {
      for (int c = 0; c < 2; ++c) {
        og_lo[c] = Widen32Avx512(og + c * v.obs_stride + u);
        og_hi[c] = Widen32Avx512(og + c * v.obs_stride + u + 32);
      }
    }
    if (kLbp) ol_b = _mm512_loadu_si512(ol + u);
    for (int k = 0; k < v.num_samples; ++k) {
      __mmask64 ok = visible & _mm512_cmpgt_epu8_mask(cnt, _mm512_set1_epi8(static_cast<char>(k)));
      if (ok == 0) break;  // and for every later k
      const size_t at = k * sample_stride + u;
      if (kColor) ok &= BelowMask64PreAvx512<3>(oc_lo, oc_hi, sc0 + at, v.plane_stride, ct);
      if (kLbp) {
        const __m512i b = _mm512_loadu_si512(sl0 + at);
        const __m512i ad = _mm512_sub_epi8(_mm512_max_epu8(ol_b, b), _mm512_min_epu8(ol_b, b));
        ok &= _mm512_cmplt_epu8_mask(ad, lt);
      }
      if (kGrad) ok &= BelowMask64PreAvx512<2>(og_lo, og_hi, sg0 + at, v.plane_stride, gt);
      total += static_cast<uint64_t>(__builtin_popcountll(ok));
    }
  }
  return total;
}

template <bool kColor, bool kLbp, bool kGrad>
MOANA_AVX512 void MinKeyAvx512(const PlanarView& v, const MatchSpec& s, uint16_t* key) {
  const size_t sample_stride = static_cast<size_t>(v.channels) * v.plane_stride;
  const auto [sc0, sl0, sg0, oc, ol, og] = GroupPlanesOf<kColor, kLbp, kGrad>(v, s, 0);
  for (int u = 0; u < v.padded_units; u += 32) {
    const __m256i cnt = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(v.counts + u));
    __m512i oc_w[3], og_w[2], ol_w[1];
    if (kColor) for (int c = 0; c < 3; ++c) oc_w[c] = Widen32Avx512(oc + c * v.obs_stride + u);
    if (kGrad) for (int c = 0; c < 2; ++c) og_w[c] = Widen32Avx512(og + c * v.obs_stride + u);
    if (kLbp) ol_w[0] = Widen32Avx512(ol + u);
    __m512i best = _mm512_set1_epi16(-1);  // 0xFFFF
    for (int k = 0; k < v.num_samples; ++k) {
      const __mmask32 valid = _mm256_cmpgt_epu8_mask(cnt, _mm256_set1_epi8(static_cast<char>(k)));
      if (valid == 0) break;  // and for every later k
      const size_t at = k * sample_stride + u;
      __m512i m = _mm512_setzero_si512();
      if (kColor) m = _mm512_max_epu16(m, SqSum32PreAvx512<3>(oc_w, sc0 + at, v.plane_stride));
      if (kLbp) m = _mm512_max_epu16(m, SqSum32PreAvx512<1>(ol_w, sl0 + at, v.plane_stride));
      if (kGrad) m = _mm512_max_epu16(m, SqSum32PreAvx512<2>(og_w, sg0 + at, v.plane_stride));
      best = _mm512_mask_min_epu16(best, valid, best, m);
    }
    _mm512_storeu_si512(key + u, best);
  }
}

// ---------------------------------------------------------------- dispatch

template <template <bool, bool, bool> class F, typename... Args>
auto DispatchGroups(const MatchSpec& s, Args&&... args) {
  const int code = (s.color >= 0 ? 1 : 0) | (s.lbp >= 0 ? 2 : 0) | (s.grad >= 0 ? 4 : 0);
  switch (code) {
    case 1: return F<true, false, false>::Run(args...);
    case 2: return F<false, true, false>::Run(args...);
    case 3: return F<true, true, false>::Run(args...);
    case 4: return F<false, false, true>::Run(args...);
    case 5: return F<true, false, true>::Run(args...);
    case 6: return F<false, true, true>::Run(args...);
    case 7: return F<true, true, true>::Run(args...);
    default: return F<false, false, false>::Run(args...);
  }
}

template <bool C, bool L, bool G>
struct CountFn {
  static uint64_t Run(Kernel kernel, const PlanarView& v, const MatchSpec& s) {
    switch (kernel) {
      case Kernel::kAvx512: return CountAvx512<C, L, G>(v, s);
      case Kernel::kAvx2: return CountAvx2<C, L, G>(v, s);
      case Kernel::kScalar: break;
    }
    return CountScalar<C, L, G>(v, s);
  }
};

template <bool C, bool L, bool G>
struct MinKeyFn {
  static int Run(Kernel kernel, const PlanarView& v, const MatchSpec& s, uint16_t* key) {
    switch (kernel) {
      case Kernel::kAvx512: MinKeyAvx512<C, L, G>(v, s, key); return 0;
      case Kernel::kAvx2: MinKeyAvx2<C, L, G>(v, s, key); return 0;
      case Kernel::kScalar: break;
    }
    MinKeyScalar<C, L, G>(v, s, key);
    return 0;
  }
};

Kernel BestSupported() {
  if (KernelSupported(Kernel::kAvx512)) return Kernel::kAvx512;
  if (KernelSupported(Kernel::kAvx2)) return Kernel::kAvx2;
  return Kernel::kScalar;
}

Kernel DefaultKernel() {
  static const Kernel kernel = [] {
    const Kernel best = BestSupported();
    const char* env = std::getenv("MOANA_APPEARANCE_KERNEL");
    if (env == nullptr) return best;
    Kernel want = best;
    if (std::strcmp(env, "scalar") == 0) want = Kernel::kScalar;
    if (std::strcmp(env, "avx2") == 0) want = Kernel::kAvx2;
    if (std::strcmp(env, "avx512") == 0) want = Kernel::kAvx512;
    // A kernel the CPU lacks falls back to the best one below it.
    while (!KernelSupported(want)) want = static_cast<Kernel>(static_cast<int>(want) - 1);
    return want;
  }();
  return kernel;
}

std::atomic<int> g_override{-1};

}  // namespace

const char* KernelName(Kernel kernel) {
  switch (kernel) {
    case Kernel::kScalar: return "scalar";
    case Kernel::kAvx2: return "avx2";
    case Kernel::kAvx512: return "avx512";
  }
  return "unknown";
}

bool KernelSupported(Kernel kernel) {
  switch (kernel) {
    case Kernel::kScalar: return true;
    case Kernel::kAvx2: return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("popcnt");
    case Kernel::kAvx512:
      return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
             __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx2") &&
             __builtin_cpu_supports("popcnt");
  }
  return false;
}

Kernel ActiveKernel() {
  const int o = g_override.load(std::memory_order_relaxed);
  return o >= 0 ? static_cast<Kernel>(o) : DefaultKernel();
}

void SetKernelForTesting(std::optional<Kernel> kernel) {
  g_override.store(kernel.has_value() && KernelSupported(*kernel) ? static_cast<int>(*kernel) : -1,
                   std::memory_order_relaxed);
}

uint64_t CountMatches(Kernel kernel, const PlanarView& view, const MatchSpec& spec) {
  if (view.num_samples <= 0 || view.units <= 0) return 0;
  return DispatchGroups<CountFn>(spec, kernel, view, spec);
}

void MinKey(Kernel kernel, const PlanarView& view, const MatchSpec& spec, uint16_t* key) {
  if (view.num_samples <= 0) {
    std::fill(key, key + view.padded_units, uint16_t{0xFFFF});
    return;
  }
  DispatchGroups<MinKeyFn>(spec, kernel, view, spec, key);
}

void LearningRates(Kernel kernel, const uint32_t* gx, const uint32_t* gy, int w, int h,
                   const uint32_t* t, const uint8_t* mask, uint32_t* alpha) {
  // AVX-512 adds nothing here over AVX2 (a few thousand units).
  if (kernel == Kernel::kScalar) {
    LearningRatesScalar(gx, gy, w, h, t, mask, alpha);
  } else {
    LearningRatesAvx2(gx, gy, w, h, t, mask, alpha);
  }
}

}  // namespace moana::core::appearance_internal
