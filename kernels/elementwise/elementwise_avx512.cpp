// AVX-512 versions of the transcendental ops of elementwise.h (the residual add is memory bound
// and keeps its AVX2 version): elementwise_simd.h over 16-lane vectors, the tail through a masked
// vector.
#include <immintrin.h>

#include "kernels/elementwise/elementwise_simd.h"
#include "kernels/simd/vec_avx512_tail.h"

namespace dvr {

using simd::Avx512Tail;

void activation_avx512(const ActivationArgs& args, ThreadSlice ts) {
  elementwise_simd::activation<Avx512Tail>(args, ts);
}

void swiglu_avx512(const SwigluArgs& args, ThreadSlice ts) {
  elementwise_simd::swiglu<Avx512Tail>(args, ts);
}

}  // namespace dvr
