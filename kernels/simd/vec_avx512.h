#pragma once
// The float vector traits of the AVX-512 level (16 lanes; -mavx512f -mavx512dq and the rest of
// the level's flags). Same contract as vec_avx2.h; masks are __mmask16 here.
//
// The struct lives in an anonymous namespace: a template instantiated with it has internal
// linkage, so copies compiled with other ISA flags in other translation units never merge.
#include <immintrin.h>

#include <cstdint>

// GCC 12 reports the self-initialised _mm512_undefined_ps() inside its own intrinsics (sqrt,
// conversions) as maybe-uninitialized wherever they are inlined; the warning is spurious.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

namespace dvr::simd {

namespace {

struct Avx512 {
  using V = __m512;
  using M = __mmask16;
  using I = __m512i;
  static constexpr int W = 16;

  static V load(const float* p) { return _mm512_loadu_ps(p); }
  static void store(float* p, V v) { _mm512_storeu_ps(p, v); }
  static V zero() { return _mm512_setzero_ps(); }
  static V splat(float f) { return _mm512_set1_ps(f); }

  static V add(V a, V b) { return _mm512_add_ps(a, b); }
  static V sub(V a, V b) { return _mm512_sub_ps(a, b); }
  static V mul(V a, V b) { return _mm512_mul_ps(a, b); }
  static V div(V a, V b) { return _mm512_div_ps(a, b); }
  static V sqrt(V a) { return _mm512_sqrt_ps(a); }
  static V fmadd(V a, V b, V c) { return _mm512_fmadd_ps(a, b, c); }
  static V max(V a, V b) { return _mm512_max_ps(a, b); }
  static V min(V a, V b) { return _mm512_min_ps(a, b); }

  static M less(V a, V b) { return _mm512_cmp_ps_mask(a, b, _CMP_LT_OQ); }
  static M greater(V a, V b) { return _mm512_cmp_ps_mask(a, b, _CMP_GT_OQ); }
  static M ordered(V a) { return _mm512_cmp_ps_mask(a, a, _CMP_ORD_Q); }
  static V select(M m, V t, V f) { return _mm512_mask_blend_ps(m, f, t); }
  static V zero_where(M m, V v) { return _mm512_maskz_mov_ps(static_cast<M>(~m), v); }

  static V abs(V x) { return _mm512_and_ps(x, _mm512_castsi512_ps(_mm512_set1_epi32(0x7fffffff))); }
  static V negate(V x) { return _mm512_xor_ps(x, splat(-0.0f)); }
  static V with_sign_of(V magnitude, V sign_source) {
    return _mm512_or_ps(magnitude, _mm512_and_ps(sign_source, splat(-0.0f)));
  }

  static I bits(V v) { return _mm512_castps_si512(v); }
  static V from_bits(I i) { return _mm512_castsi512_ps(i); }
  static I isplat(int32_t v) { return _mm512_set1_epi32(v); }
  static I iadd(I a, I b) { return _mm512_add_epi32(a, b); }
  static I isub(I a, I b) { return _mm512_sub_epi32(a, b); }
  template <int N>
  static I shift_right_arith(I a) {
    return _mm512_srai_epi32(a, N);
  }
  template <int N>
  static I shift_left(I a) {
    return _mm512_slli_epi32(a, N);
  }

  static float lane_halving_sum(V v) {
    const __m256 s8 = _mm256_add_ps(_mm512_castps512_ps256(v), _mm512_extractf32x8_ps(v, 1));
    __m128 s4 = _mm_add_ps(_mm256_castps256_ps128(s8), _mm256_extractf128_ps(s8, 1));
    s4 = _mm_add_ps(s4, _mm_movehl_ps(s4, s4));
    return _mm_cvtss_f32(_mm_add_ss(s4, _mm_shuffle_ps(s4, s4, 1)));
  }
  static float lane_max(V v) {
    const __m256 m8 = _mm256_max_ps(_mm512_castps512_ps256(v), _mm512_extractf32x8_ps(v, 1));
    __m128 m4 = _mm_max_ps(_mm256_castps256_ps128(m8), _mm256_extractf128_ps(m8, 1));
    m4 = _mm_max_ps(m4, _mm_movehl_ps(m4, m4));
    return _mm_cvtss_f32(_mm_max_ss(m4, _mm_shuffle_ps(m4, m4, 1)));
  }
};

}  // namespace

}  // namespace dvr::simd
