// AVX-512 msda: msda_simd.h over 16-lane vectors with PointerTaps (no branch in the accumulation:
// a corner outside the map points at kZeros with the weight -0.0f), a head of D % 16 = 8 channels
// ending in a half vector under a mask, up to 8 heads' sums interleaved in at most 28 of the 32
// registers.
#include <immintrin.h>

#include "kernels/msda/msda_simd.h"
#include "kernels/simd/vec_avx512.h"

namespace dvr {

namespace {

struct MsdaAvx512 : simd::Avx512 {
  static constexpr bool kBranchFree = true, kOutOfLineItems = false;
  static constexpr int kMaxGroup = 8, kAccumulators = 28;

  using IM = __mmask16;
  static I iload(const int32_t* p) { return _mm512_load_si512(p); }
  static I imul(I a, I b) { return _mm512_mullo_epi32(a, b); }
  static IM igreater(I a, I b) { return _mm512_cmpgt_epi32_mask(a, b); }
  static IM iand(IM a, IM b) { return static_cast<IM>(a & b); }

  static V floor(V v) { return _mm512_roundscale_ps(v, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC); }
  static I to_int(V v) { return _mm512_cvttps_epi32(v); }
  // (a > b) ? a : b and (a < b) ? a : b exactly (msda_simd.h).
  static V select_greater(V a, V b) { return _mm512_max_ps(a, b); }
  static V select_less(V a, V b) { return _mm512_min_ps(a, b); }

  static __mmask16 lanes_below(int count) {
    return static_cast<__mmask16>(count >= 16 ? 0xFFFF : (1u << count) - 1);
  }
  static V load_first(const float* p, int count) {
    return count >= 16 ? _mm512_loadu_ps(p) : _mm512_maskz_loadu_ps(lanes_below(count), p);
  }
  static void store_first(float* p, int count, V v) {
    _mm512_mask_storeu_ps(p, lanes_below(count), v);
  }
  static void load_uv(const float* loc, int count, V* u, V* v) {
    V lo, hi;
    if (count >= 16) {
      lo = _mm512_loadu_ps(loc);
      hi = _mm512_loadu_ps(loc + 16);
    } else {
      // Lanes below count (pairs: 2 * count floats) are read, the others are zero.
      const __mmask32 pairs = static_cast<__mmask32>((uint64_t{1} << (2 * count)) - 1);
      lo = _mm512_maskz_loadu_ps(static_cast<__mmask16>(pairs), loc);
      hi = _mm512_maskz_loadu_ps(static_cast<__mmask16>(pairs >> 16), loc + 16);
    }
    const I even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    *u = _mm512_permutex2var_ps(lo, even, hi);
    *v = _mm512_permutex2var_ps(lo, _mm512_add_epi32(even, isplat(1)), hi);
  }
  static void add_ref(const float* ref, int anchors, const int32_t* anchor2, V* u, V* v) {
    const I a2 = iload(anchor2);
    if (anchors <= 8) {
      // The pair's anchors fit one register: permutes instead of gathers.
      const V r = _mm512_maskz_loadu_ps(lanes_below(2 * anchors), ref);
      *u = _mm512_add_ps(_mm512_permutexvar_ps(a2, r), *u);
      *v = _mm512_add_ps(_mm512_permutexvar_ps(_mm512_add_epi32(a2, isplat(1)), r), *v);
    } else {
      *u = _mm512_add_ps(_mm512_i32gather_ps(a2, ref, 4), *u);
      *v = _mm512_add_ps(_mm512_i32gather_ps(a2, ref + 1, 4), *v);
    }
  }

  // base + off (in floats) where inside, kZeros elsewhere: 16 pointers, widened to 64 bits.
  static void store_pointers(const float** p, IM inside, I off, const float* base) {
    const __m512i zero = _mm512_set1_epi64(reinterpret_cast<intptr_t>(kZeros));
    const __m512i b = _mm512_set1_epi64(reinterpret_cast<intptr_t>(base));
    const __m512i lo = _mm512_cvtepi32_epi64(_mm512_castsi512_si256(off));
    const __m512i hi = _mm512_cvtepi32_epi64(_mm512_extracti64x4_epi64(off, 1));
    __m512i* q = reinterpret_cast<__m512i*>(p);
    _mm512_store_si512(q, _mm512_mask_blend_epi64(static_cast<__mmask8>(inside), zero,
                                                  _mm512_add_epi64(b, _mm512_slli_epi64(lo, 2))));
    _mm512_store_si512(q + 1,
                       _mm512_mask_blend_epi64(static_cast<__mmask8>(inside >> 8), zero,
                                               _mm512_add_epi64(b, _mm512_slli_epi64(hi, 2))));
  }
};

}  // namespace

void msda_avx512(const MsdaArgs& a, ThreadSlice ts) { msda_simd::msda<MsdaAvx512>(a, ts); }

void msda_cameras_avx512(const MsdaCamerasArgs& a, ThreadSlice ts) {
  msda_simd::msda_cameras<MsdaAvx512>(a, ts);
}

}  // namespace dvr
