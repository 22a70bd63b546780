// conv2d_f32, AVX2 + FMA: the general case as im2col GEMMs on gemm_f32_blocked_avx2, depthwise
// directly with 8 channels per ymm (conv2d_f32_depthwise.h). Both keep the reference order.
#include <immintrin.h>

#include "kernels/conv/conv2d_f32_depthwise.h"
#include "kernels/conv/conv2d_f32_gemm.h"

namespace dvr {

namespace {

struct Ymm {
  static constexpr int64_t kLanes = 8;
  using T = __m256;
  static __m256i mask(int64_t n) {
    return _mm256_cmpgt_epi32(_mm256_set1_epi32(static_cast<int>(n)),
                              _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
  }
  static T zero() { return _mm256_setzero_ps(); }
  static T load(const float* p, int64_t n) {
    return n >= 8 ? _mm256_loadu_ps(p) : _mm256_maskload_ps(p, mask(n));
  }
  static void store(float* p, T v, int64_t n) {
    if (n >= 8) {
      _mm256_storeu_ps(p, v);
    } else {
      _mm256_maskstore_ps(p, mask(n), v);
    }
  }
  static T fma(T x, T w, T acc) { return _mm256_fmadd_ps(x, w, acc); }
  static T add(T x, T y) { return _mm256_add_ps(x, y); }
  // max_ps returns its second operand unless x > 0: NaN and -0 give +0.
  static T relu(T x) { return _mm256_max_ps(x, _mm256_setzero_ps()); }
};

}  // namespace

void conv2d_f32_avx2(const Conv2dF32Args& args, ThreadSlice ts) {
  if (conv2d_f32_is_depthwise(args.C_in, args.C_out, args.groups)) {
    conv2d_f32_depthwise<Ymm>(args, ts);
  } else {
    conv2d_f32_im2col_gemm(args, ts, gemm_f32_blocked_avx2);
  }
}

}  // namespace dvr
