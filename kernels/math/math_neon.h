#pragma once
// The project's float transcendentals on 4 lanes (aarch64 Advanced SIMD): math_simd.h instantiated
// over simd::Neon (kernels/simd/vec_neon.h). Bit-identical to math_scalar.h lane by lane; see there
// for the algorithms and error bounds. The functions are `static` and simd::Neon has internal
// linkage, so copies compiled with other ISA flags never merge across translation units.
#include "kernels/math/math_simd.h"
#include "kernels/simd/vec_neon.h"

namespace dvr::math {

static inline float32x4_t exp_f32x4(float32x4_t x) { return math_simd::exp<simd::Neon>(x); }
static inline float32x4_t sigmoid_f32x4(float32x4_t x) { return math_simd::sigmoid<simd::Neon>(x); }
static inline float32x4_t silu_f32x4(float32x4_t x) { return math_simd::silu<simd::Neon>(x); }
static inline float32x4_t quick_gelu_f32x4(float32x4_t x) {
  return math_simd::quick_gelu<simd::Neon>(x);
}
static inline float32x4_t tanh_f32x4(float32x4_t x) { return math_simd::tanh<simd::Neon>(x); }
static inline float32x4_t erf_f32x4(float32x4_t x) { return math_simd::erf<simd::Neon>(x); }
static inline float32x4_t gelu_f32x4(float32x4_t x) { return math_simd::gelu<simd::Neon>(x); }
static inline float32x4_t rsqrt_f32x4(float32x4_t x) { return math_simd::rsqrt<simd::Neon>(x); }

}  // namespace dvr::math
