#pragma once
// The float vector traits of the AVX2 level (8 lanes; -mavx2 -mfma -mf16c): the primitives every
// kernels/<family>/<family>_simd.h template is written over. See kernels/README.md ("SIMD
// templates") for the contract each primitive keeps; in short, each one performs, lane by lane,
// one IEEE operation (or a bit operation) whose result does not depend on the lane count.
//
// The struct lives in an anonymous namespace: a template instantiated with it has internal
// linkage, so copies compiled with other ISA flags in other translation units never merge.
#include <immintrin.h>

#include <cstdint>

namespace dvr::simd {

namespace {

struct Avx2 {
  using V = __m256;   // 8 floats
  using M = __m256;   // a lane mask: all ones or all zeros per lane
  using I = __m256i;  // 8 int32
  static constexpr int W = 8;

  static V load(const float* p) { return _mm256_loadu_ps(p); }
  static void store(float* p, V v) { _mm256_storeu_ps(p, v); }
  static V zero() { return _mm256_setzero_ps(); }
  static V splat(float f) { return _mm256_set1_ps(f); }

  static V add(V a, V b) { return _mm256_add_ps(a, b); }
  static V sub(V a, V b) { return _mm256_sub_ps(a, b); }
  static V mul(V a, V b) { return _mm256_mul_ps(a, b); }
  static V div(V a, V b) { return _mm256_div_ps(a, b); }
  static V sqrt(V a) { return _mm256_sqrt_ps(a); }
  // a b + c, one rounding.
  static V fmadd(V a, V b, V c) { return _mm256_fmadd_ps(a, b, c); }
  // max/min: b where either is NaN or both are zeros (the x86 rule); callers use them only where
  // the scalar reference's compare-and-select gives the same lanes.
  static V max(V a, V b) { return _mm256_max_ps(a, b); }
  static V min(V a, V b) { return _mm256_min_ps(a, b); }

  static M less(V a, V b) { return _mm256_cmp_ps(a, b, _CMP_LT_OQ); }
  static M greater(V a, V b) { return _mm256_cmp_ps(a, b, _CMP_GT_OQ); }
  static M ordered(V a) { return _mm256_cmp_ps(a, a, _CMP_ORD_Q); }  // not NaN
  // m ? t : f, bit for bit.
  static V select(M m, V t, V f) { return _mm256_blendv_ps(f, t, m); }
  // m ? +0 : v.
  static V zero_where(M m, V v) { return _mm256_andnot_ps(m, v); }

  static V abs(V x) { return _mm256_and_ps(x, _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff))); }
  static V negate(V x) { return _mm256_xor_ps(x, splat(-0.0f)); }
  // |magnitude| with the sign bit of sign_source (magnitude's own sign bit must be clear).
  static V with_sign_of(V magnitude, V sign_source) {
    return _mm256_or_ps(magnitude, _mm256_and_ps(sign_source, splat(-0.0f)));
  }

  static I bits(V v) { return _mm256_castps_si256(v); }
  static V from_bits(I i) { return _mm256_castsi256_ps(i); }
  static I isplat(int32_t v) { return _mm256_set1_epi32(v); }
  static I iadd(I a, I b) { return _mm256_add_epi32(a, b); }
  static I isub(I a, I b) { return _mm256_sub_epi32(a, b); }
  template <int N>
  static I shift_right_arith(I a) {
    return _mm256_srai_epi32(a, N);
  }
  template <int N>
  static I shift_left(I a) {
    return _mm256_slli_epi32(a, N);
  }

  // Horizontal steps. lane_halving_sum: lanes[j] += lanes[j + h] for h = W/2 .. 1 (j < h), then
  // lane 0; the order norm.h and attention.h write down. lane_max: any order (max is exact).
  static float lane_halving_sum(V v) {
    __m128 s4 = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
    s4 = _mm_add_ps(s4, _mm_movehl_ps(s4, s4));
    return _mm_cvtss_f32(_mm_add_ss(s4, _mm_shuffle_ps(s4, s4, 1)));
  }
  static float lane_max(V v) {
    __m128 m4 = _mm_max_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
    m4 = _mm_max_ps(m4, _mm_movehl_ps(m4, m4));
    return _mm_cvtss_f32(_mm_max_ss(m4, _mm_shuffle_ps(m4, m4, 1)));
  }
};

}  // namespace

}  // namespace dvr::simd
