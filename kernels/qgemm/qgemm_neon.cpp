// aarch64 NEON (ARMv8-A baseline) qgemm for q8_0 and q4_0 weights (vmull / vpadal tiles:
// kernels/qgemm/qgemm_neon_tiles.h), and the aarch64 activation quantiser (serves every aarch64
// level: it is memory bound and already exact).
#include <arm_neon.h>

#include <cstring>

#include "kernels/qgemm/qgemm.h"
#include "kernels/qgemm/qgemm_neon_tiles.h"
#include "kernels/qgemm/qgemm_tiles.h"

namespace dvr {

void quantize_q8_rows_neon(const QuantizeQ8RowsArgs& a, ThreadSlice ts) {
  const int64_t nb = a.K / kQBlock, stride = q8_rows_stride(a.K);
  const Range rows = split_range(a.M, ts);
  const float32x4_t lo = vdupq_n_f32(-127.0f), hi = vdupq_n_f32(127.0f);
  for (int64_t m = rows.begin; m < rows.end; ++m) {
    const float* x = a.x + m * a.ldx;
    uint8_t* rec = a.out + m * stride;
    for (int64_t b = 0; b < nb; ++b) {
      float32x4_t v[8];
      for (int i = 0; i < 8; ++i) v[i] = vld1q_f32(x + b * kQBlock + 4 * i);
      float32x4_t mx = vabsq_f32(v[0]);
      for (int i = 1; i < 8; ++i) mx = vmaxq_f32(mx, vabsq_f32(v[i]));
      const float d = vmaxvq_f32(mx) / 127.0f;
      int32_t sum = 0;
      int8x16_t codes[2] = {vdupq_n_s8(0), vdupq_n_s8(0)};
      if (d != 0.0f) {
        const float32x4_t dv = vdupq_n_f32(d);
        int32x4_t q[8];
        int32x4_t s = vdupq_n_s32(0);
        for (int i = 0; i < 8; ++i) {
          const float32x4_t y = vminq_f32(vmaxq_f32(vdivq_f32(v[i], dv), lo), hi);
          q[i] = vcvtnq_s32_f32(y);  // round to nearest, ties to even
          s = vaddq_s32(s, q[i]);
        }
        sum = vaddvq_s32(s);
        for (int h = 0; h < 2; ++h) {
          const int16x8_t q01 = vcombine_s16(vqmovn_s32(q[4 * h]), vqmovn_s32(q[4 * h + 1]));
          const int16x8_t q23 = vcombine_s16(vqmovn_s32(q[4 * h + 2]), vqmovn_s32(q[4 * h + 3]));
          codes[h] = vcombine_s8(vqmovn_s16(q01), vqmovn_s16(q23));
        }
      }
      vst1q_s8(reinterpret_cast<int8_t*>(rec + b * kQBlock), codes[0]);
      vst1q_s8(reinterpret_cast<int8_t*>(rec + b * kQBlock + 16), codes[1]);
      std::memcpy(rec + a.K + 4 * b, &d, sizeof d);
      std::memcpy(rec + a.K + 4 * nb + 4 * b, &sum, sizeof sum);
    }
    std::memset(rec + a.K + 8 * nb, 0, static_cast<size_t>(stride - (a.K + 8 * nb)));
  }
}

void qgemm_q8_0_neon(const QGemmArgs& a, ThreadSlice ts) {
  qgemm_detail::run_tiles<qgemm_detail::NeonTiles<QWeightType::q8_0, false>>(a, ts);
}

void qgemm_q4_0_neon(const QGemmArgs& a, ThreadSlice ts) {
  qgemm_detail::run_tiles<qgemm_detail::NeonTiles<QWeightType::q4_0, false>>(a, ts);
}

}  // namespace dvr
