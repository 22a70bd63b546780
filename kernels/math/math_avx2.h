#pragma once
// The project's float transcendentals on 8 lanes (AVX2 + FMA): math_simd.h instantiated over
// simd::Avx2 (kernels/simd/vec_avx2.h). Bit-identical to math_scalar.h lane by lane; see there for
// the algorithms and error bounds. The functions are `static` and simd::Avx2 has internal linkage,
// so copies compiled with other ISA flags never merge across translation units.
#include "kernels/math/math_simd.h"
#include "kernels/simd/vec_avx2.h"

namespace dvr::math {

static inline __m256 exp_f32x8(__m256 x) { return math_simd::exp<simd::Avx2>(x); }
static inline __m256 sigmoid_f32x8(__m256 x) { return math_simd::sigmoid<simd::Avx2>(x); }
static inline __m256 silu_f32x8(__m256 x) { return math_simd::silu<simd::Avx2>(x); }
static inline __m256 quick_gelu_f32x8(__m256 x) { return math_simd::quick_gelu<simd::Avx2>(x); }
static inline __m256 tanh_f32x8(__m256 x) { return math_simd::tanh<simd::Avx2>(x); }
static inline __m256 erf_f32x8(__m256 x) { return math_simd::erf<simd::Avx2>(x); }
static inline __m256 gelu_f32x8(__m256 x) { return math_simd::gelu<simd::Avx2>(x); }
static inline __m256 rsqrt_f32x8(__m256 x) { return math_simd::rsqrt<simd::Avx2>(x); }

}  // namespace dvr::math
