// conv2d_f32, AVX-512: the general case as im2col GEMMs on gemm_f32_blocked_avx512, depthwise
// directly with 16 channels per zmm (conv2d_f32_depthwise.h). Both keep the reference order.
#include <immintrin.h>

#include "kernels/conv/conv2d_f32_depthwise.h"
#include "kernels/conv/conv2d_f32_gemm.h"

namespace dvr {

namespace {

struct Zmm {
  static constexpr int64_t kLanes = 16;
  using T = __m512;
  static __mmask16 mask(int64_t n) {
    return n >= 16 ? static_cast<__mmask16>(0xffff) : static_cast<__mmask16>((1u << n) - 1u);
  }
  static T zero() { return _mm512_setzero_ps(); }
  static T load(const float* p, int64_t n) {
    return n >= 16 ? _mm512_loadu_ps(p) : _mm512_maskz_loadu_ps(mask(n), p);
  }
  static void store(float* p, T v, int64_t n) {
    if (n >= 16) {
      _mm512_storeu_ps(p, v);
    } else {
      _mm512_mask_storeu_ps(p, mask(n), v);
    }
  }
  static T fma(T x, T w, T acc) { return _mm512_fmadd_ps(x, w, acc); }
  static T add(T x, T y) { return _mm512_add_ps(x, y); }
  // max_ps returns its second operand unless x > 0: NaN and -0 give +0 (zero-masked form: see
  // gemm_f32_avx512.cpp).
  static T relu(T x) { return _mm512_maskz_max_ps(0xffff, x, _mm512_setzero_ps()); }
};

}  // namespace

void conv2d_f32_avx512(const Conv2dF32Args& args, ThreadSlice ts) {
  if (conv2d_f32_is_depthwise(args.C_in, args.C_out, args.groups)) {
    conv2d_f32_depthwise<Zmm>(args, ts);
  } else {
    conv2d_f32_im2col_gemm(args, ts, gemm_f32_blocked_avx512);
  }
}

}  // namespace dvr
