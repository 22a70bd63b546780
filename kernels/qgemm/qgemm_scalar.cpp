// Scalar references: the activation quantiser and both qgemm ops, one element at a time in the
// canonical order of kernels/qgemm/qgemm.h.
#include <cmath>
#include <cstring>

#include "kernels/qgemm/qgemm.h"
#include "kernels/qgemm/qgemm_tiles.h"  // round_half_even_small

namespace dvr {

using qgemm_detail::round_half_even_small;

void quantize_q8_rows_scalar(const QuantizeQ8RowsArgs& a, ThreadSlice ts) {
  const int64_t nb = a.K / kQBlock, stride = q8_rows_stride(a.K);
  const Range rows = split_range(a.M, ts);
  for (int64_t m = rows.begin; m < rows.end; ++m) {
    const float* x = a.x + m * a.ldx;
    uint8_t* rec = a.out + m * stride;
    std::memset(rec, 0, static_cast<size_t>(stride));
    for (int64_t b = 0; b < nb; ++b) {
      const float* xb = x + b * kQBlock;
      float amax = 0.0f;
      for (int i = 0; i < kQBlock; ++i) {
        const float v = std::fabs(xb[i]);
        amax = v > amax ? v : amax;
      }
      const float d = amax / 127.0f;
      int32_t sum = 0;
      for (int i = 0; i < kQBlock; ++i) {
        int32_t q = 0;
        if (d != 0.0f) {
          float y = xb[i] / d;
          y = y < -127.0f ? -127.0f : (y > 127.0f ? 127.0f : y);
          q = round_half_even_small(y);
          q = q < -127 ? -127 : (q > 127 ? 127 : q);  // only reachable for non-finite input
        }
        rec[b * kQBlock + i] = static_cast<uint8_t>(static_cast<int8_t>(q));
        sum += q;
      }
      std::memcpy(rec + a.K + 4 * b, &d, sizeof d);
      std::memcpy(rec + a.K + 4 * nb + 4 * b, &sum, sizeof sum);
    }
  }
}

namespace {

// isum(m, n, b) from the packed layout, one code at a time.
int32_t block_dot(QWeightType t, const int8_t* xq, const uint8_t* panel, int64_t j, int64_t b) {
  int32_t isum = 0;
  for (int k = 0; k < kQBlock; ++k) {
    int32_t w;
    if (t == QWeightType::q8_0) {
      w = static_cast<int8_t>(panel[512 * b + 64 * (k / 4) + 4 * j + k % 4]);
    } else {
      const int kk = k % 16;
      const uint8_t byte = panel[256 * b + 64 * (kk / 4) + 4 * j + kk % 4];
      w = (k < 16 ? byte & 0x0f : byte >> 4) - 8;
    }
    isum += static_cast<int32_t>(xq[b * kQBlock + k]) * w;
  }
  return isum;
}

void qgemm_scalar(QWeightType t, const QGemmArgs& a, ThreadSlice ts) {
  const int64_t nb = a.K / kQBlock, panel_bytes = qgemm_panel_bytes(t, a.K);
  const int64_t so = qgemm_panel_scales_offset(t, a.K);
  const Range mine = qgemm_unit_range(a.M, a.N, ts);
  for (int64_t u = mine.begin; u < mine.end; ++u) {
    const QGemmUnit unit = qgemm_unit(a.M, a.N, u);
    for (int64_t m = unit.r0; m < unit.r1; ++m) {
      const int8_t* xq = q8_row_codes(a.x, a.K, m);
      for (int64_t n = unit.c0; n < unit.c1; ++n) {
        const uint8_t* panel = a.w + (n / kQPanelCols) * panel_bytes;
        const int64_t j = n % kQPanelCols;
        float acc = 0.0f;
        for (int64_t b = 0; b < nb; ++b) {
          const uint8_t* s = panel + so + 32 * b + 2 * j;
          const float dw = fp32_from_fp16(static_cast<uint16_t>(s[0] | (s[1] << 8)));
          const float dx = q8_row_scale(a.x, a.K, m, b);
          acc = std::fma(static_cast<float>(block_dot(t, xq, panel, j, b)), dx * dw, acc);
        }
        a.y[m * a.ldy + n] = a.bias ? acc + a.bias[n] : acc;
      }
    }
  }
}

}  // namespace

void qgemm_q8_0_scalar(const QGemmArgs& a, ThreadSlice ts) {
  qgemm_scalar(QWeightType::q8_0, a, ts);
}
void qgemm_q4_0_scalar(const QGemmArgs& a, ThreadSlice ts) {
  qgemm_scalar(QWeightType::q4_0, a, ts);
}

}  // namespace dvr
