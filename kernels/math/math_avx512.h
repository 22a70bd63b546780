#pragma once
// The project's float transcendentals on 16 lanes (AVX-512 F + DQ): math_simd.h instantiated over
// simd::Avx512 (kernels/simd/vec_avx512.h). Bit-identical to math_scalar.h lane by lane; see there
// for the algorithms and error bounds. The functions are `static` and simd::Avx512 has internal
// linkage, so copies compiled with other ISA flags never merge across translation units.
#include "kernels/math/math_simd.h"
#include "kernels/simd/vec_avx512.h"

namespace dvr::math {

static inline __m512 exp_f32x16(__m512 x) { return math_simd::exp<simd::Avx512>(x); }
static inline __m512 sigmoid_f32x16(__m512 x) { return math_simd::sigmoid<simd::Avx512>(x); }
static inline __m512 silu_f32x16(__m512 x) { return math_simd::silu<simd::Avx512>(x); }
static inline __m512 quick_gelu_f32x16(__m512 x) { return math_simd::quick_gelu<simd::Avx512>(x); }
static inline __m512 tanh_f32x16(__m512 x) { return math_simd::tanh<simd::Avx512>(x); }
static inline __m512 erf_f32x16(__m512 x) { return math_simd::erf<simd::Avx512>(x); }
static inline __m512 gelu_f32x16(__m512 x) { return math_simd::gelu<simd::Avx512>(x); }
static inline __m512 rsqrt_f32x16(__m512 x) { return math_simd::rsqrt<simd::Avx512>(x); }

}  // namespace dvr::math
