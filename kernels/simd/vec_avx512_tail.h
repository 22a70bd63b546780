#pragma once
// simd::Avx512 with masked loads and stores, for the masked last step of a row
// (kernels/simd/map_simd.h). Only AVX-512 has these at full speed, so they are not part of the
// shared float traits.
#include <immintrin.h>

#include <cstdint>

#include "kernels/simd/vec_avx512.h"

namespace dvr::simd {

namespace {

struct Avx512Tail : Avx512 {
  // Lanes 0 .. min(count, 16) - 1 (count >= 1).
  static M tail_mask(int64_t count) {
    return count >= W ? static_cast<M>(0xffff) : static_cast<M>((1u << count) - 1u);
  }
  // Lanes outside k read as +0 (first form) or as pad; the memory behind them is not touched.
  static V load_masked(M k, const float* p) { return _mm512_maskz_loadu_ps(k, p); }
  static V load_masked(M k, const float* p, V pad) { return _mm512_mask_loadu_ps(pad, k, p); }
  static void store_masked(float* p, M k, V v) { _mm512_mask_storeu_ps(p, k, v); }
};

}  // namespace

}  // namespace dvr::simd
