#pragma once
// The float vector traits of the NEON level (4 lanes; aarch64 Advanced SIMD). Same contract as
// vec_avx2.h; masks are uint32x4_t here.
//
// The struct lives in an anonymous namespace: a template instantiated with it has internal
// linkage, so copies compiled with other ISA flags in other translation units never merge.
#include <arm_neon.h>

#include <cstdint>

namespace dvr::simd {

namespace {

struct Neon {
  using V = float32x4_t;
  using M = uint32x4_t;
  using I = int32x4_t;
  static constexpr int W = 4;

  static V load(const float* p) { return vld1q_f32(p); }
  static void store(float* p, V v) { vst1q_f32(p, v); }
  static V zero() { return vdupq_n_f32(0.0f); }
  static V splat(float f) { return vdupq_n_f32(f); }

  static V add(V a, V b) { return vaddq_f32(a, b); }
  static V sub(V a, V b) { return vsubq_f32(a, b); }
  static V mul(V a, V b) { return vmulq_f32(a, b); }
  static V div(V a, V b) { return vdivq_f32(a, b); }
  static V sqrt(V a) { return vsqrtq_f32(a); }
  static V fmadd(V a, V b, V c) { return vfmaq_f32(c, a, b); }
  // NEON max/min return NaN where either is NaN and order the zeros; callers use them only where
  // the scalar reference's compare-and-select gives the same lanes on every ISA.
  static V max(V a, V b) { return vmaxq_f32(a, b); }
  static V min(V a, V b) { return vminq_f32(a, b); }

  static M less(V a, V b) { return vcltq_f32(a, b); }
  static M greater(V a, V b) { return vcgtq_f32(a, b); }
  static M ordered(V a) { return vceqq_f32(a, a); }
  static V select(M m, V t, V f) { return vbslq_f32(m, t, f); }
  static V zero_where(M m, V v) {
    return vreinterpretq_f32_u32(vbicq_u32(vreinterpretq_u32_f32(v), m));
  }

  static V abs(V x) {
    return vreinterpretq_f32_u32(vandq_u32(vreinterpretq_u32_f32(x), vdupq_n_u32(0x7fffffffu)));
  }
  static V negate(V x) {
    return vreinterpretq_f32_u32(veorq_u32(vreinterpretq_u32_f32(x), vdupq_n_u32(0x80000000u)));
  }
  static V with_sign_of(V magnitude, V sign_source) {
    const uint32x4_t sign = vandq_u32(vreinterpretq_u32_f32(sign_source), vdupq_n_u32(0x80000000u));
    return vreinterpretq_f32_u32(vorrq_u32(vreinterpretq_u32_f32(magnitude), sign));
  }

  static I bits(V v) { return vreinterpretq_s32_f32(v); }
  static V from_bits(I i) { return vreinterpretq_f32_s32(i); }
  static I isplat(int32_t v) { return vdupq_n_s32(v); }
  static I iadd(I a, I b) { return vaddq_s32(a, b); }
  static I isub(I a, I b) { return vsubq_s32(a, b); }
  template <int N>
  static I shift_right_arith(I a) {
    return vshrq_n_s32(a, N);
  }
  template <int N>
  static I shift_left(I a) {
    return vshlq_n_s32(a, N);
  }

  static float lane_halving_sum(V v) {
    const float32x2_t s2 = vadd_f32(vget_low_f32(v), vget_high_f32(v));  // lanes j + j + 2
    return vget_lane_f32(s2, 0) + vget_lane_f32(s2, 1);
  }
  static float lane_max(V v) { return vmaxvq_f32(v); }
};

}  // namespace

}  // namespace dvr::simd
