// AVX2 rope: elementwise_simd.h's rope over 8-lane vectors (8 pairs at a time).
#include <immintrin.h>

#include "kernels/elementwise/elementwise_simd.h"
#include "kernels/simd/vec_avx2.h"

namespace dvr {

namespace {

struct Avx2 : simd::Avx2 {
  static V fmsub(V a, V b, V c) { return _mm256_fmsub_ps(a, b, c); }
};

}  // namespace

void rope_avx2(const RopeArgs& args, ThreadSlice ts) { elementwise_simd::rope<Avx2>(args, ts); }

}  // namespace dvr
