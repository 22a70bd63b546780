// Weight quantiser + packer (q8_0_x16, q4_0_x16), their dequantisers, the activation dequantiser
// and the fp16 conversion. Layouts and rounding rules: kernels/qgemm/qgemm.h.
#include <cmath>
#include <cstring>

#include "kernels/qgemm/qgemm.h"
#include "kernels/qgemm/qgemm_tiles.h"

namespace dvr {

uint16_t fp16_from_fp32(float f) {
  uint32_t u;
  std::memcpy(&u, &f, sizeof u);
  const uint16_t sign = static_cast<uint16_t>((u >> 16) & 0x8000u);
  u &= 0x7fffffffu;
  if (u > 0x7f800000u) return static_cast<uint16_t>(sign | 0x7e00u | ((u >> 13) & 0x3ffu));
  if (u >= 0x47800000u) return static_cast<uint16_t>(sign | 0x7c00u);  // >= 65536: infinity
  if (u >= 0x38800000u) {
    // Normal range: rebias the exponent, round the 13 dropped mantissa bits; a carry out of the
    // mantissa correctly bumps the exponent (up to infinity for [65520, 65536)).
    uint32_t h = ((u >> 23) - 112) << 10 | ((u >> 13) & 0x3ffu);
    const uint32_t rest = u & 0x1fffu;
    if (rest > 0x1000u || (rest == 0x1000u && (h & 1u))) ++h;
    return static_cast<uint16_t>(sign | h);
  }
  // Subnormal result: value / 2^-24 rounded to an integer (may round up to the smallest normal).
  const uint32_t exp = u >> 23;
  const uint32_t shift = 126 - exp;  // >= 14 here
  if (shift > 24) return sign;       // below 2^-25 (or exactly 2^-25, a tie to even): zero
  const uint32_t mant = (u & 0x7fffffu) | 0x800000u;
  uint32_t h = mant >> shift;
  const uint32_t rest = mant & ((1u << shift) - 1);
  const uint32_t half = 1u << (shift - 1);
  if (rest > half || (rest == half && (h & 1u))) ++h;
  return static_cast<uint16_t>(sign | h);
}

namespace {

using qgemm_detail::round_half_even_small;

float clampf(float v, float lo, float hi) { return v < lo ? lo : (v > hi ? hi : v); }

// Code of w for the stored scale d (> 0 or < 0), clamped to [lo, hi].
int quantize_value(float w, float d, float lo, float hi) {
  return round_half_even_small(clampf(w / d, lo, hi));
}

void put_scale(uint8_t* panel, int64_t scales_offset, int64_t b, int64_t j, uint16_t d16) {
  uint8_t* p = panel + scales_offset + 32 * b + 2 * j;
  p[0] = static_cast<uint8_t>(d16 & 0xff);
  p[1] = static_cast<uint8_t>(d16 >> 8);
}

uint16_t get_scale(const uint8_t* panel, int64_t scales_offset, int64_t b, int64_t j) {
  const uint8_t* p = panel + scales_offset + 32 * b + 2 * j;
  return static_cast<uint16_t>(p[0] | (p[1] << 8));
}

}  // namespace

void qgemm_pack_q8_0(const float* W_nk, int64_t N, int64_t K, uint8_t* out) {
  const QWeightType t = QWeightType::q8_0;
  const int64_t nb = K / kQBlock, panel_bytes = qgemm_panel_bytes(t, K);
  const int64_t so = qgemm_panel_scales_offset(t, K);
  std::memset(out, 0, static_cast<size_t>(qgemm_packed_bytes(t, N, K)));
  for (int64_t n = 0; n < N; ++n) {
    uint8_t* panel = out + (n / kQPanelCols) * panel_bytes;
    const int64_t j = n % kQPanelCols;
    for (int64_t b = 0; b < nb; ++b) {
      const float* w = W_nk + n * K + b * kQBlock;
      float amax = 0.0f;
      for (int i = 0; i < kQBlock; ++i) amax = std::fmax(amax, std::fabs(w[i]));
      const uint16_t d16 = fp16_from_fp32(std::fmin(amax / 127.0f, 65504.0f));
      const float d = fp32_from_fp16(d16);
      put_scale(panel, so, b, j, d16);
      for (int k = 0; k < kQBlock; ++k) {
        const int q = d == 0.0f ? 0 : quantize_value(w[k], d, -127.0f, 127.0f);
        panel[512 * b + 64 * (k / 4) + 4 * j + k % 4] =
            static_cast<uint8_t>(static_cast<int8_t>(q));
      }
    }
  }
}

void qgemm_pack_q4_0(const float* W_nk, int64_t N, int64_t K, uint8_t* out) {
  const QWeightType t = QWeightType::q4_0;
  const int64_t nb = K / kQBlock, panel_bytes = qgemm_panel_bytes(t, K);
  const int64_t so = qgemm_panel_scales_offset(t, K);
  std::memset(out, 0, static_cast<size_t>(qgemm_packed_bytes(t, N, K)));
  // Padding columns hold code 0, stored as nibble 8.
  for (int64_t p = 0; p < qgemm_panel_count(N); ++p)
    std::memset(out + p * panel_bytes, 0x88, static_cast<size_t>(so));
  for (int64_t n = 0; n < N; ++n) {
    uint8_t* panel = out + (n / kQPanelCols) * panel_bytes;
    const int64_t j = n % kQPanelCols;
    for (int64_t b = 0; b < nb; ++b) {
      const float* w = W_nk + n * K + b * kQBlock;
      float extreme = 0.0f;
      for (int i = 0; i < kQBlock; ++i)
        if (std::fabs(w[i]) > std::fabs(extreme)) extreme = w[i];
      uint16_t d16 = fp16_from_fp32(clampf(extreme / -8.0f, -65504.0f, 65504.0f));
      if ((d16 & 0x7fffu) == 0) d16 = 0;  // a zero scale is stored as +0
      const float d = fp32_from_fp16(d16);
      put_scale(panel, so, b, j, d16);
      for (int k = 0; k < 16; ++k) {
        const int lo = d == 0.0f ? 0 : quantize_value(w[k], d, -8.0f, 7.0f);
        const int hi = d == 0.0f ? 0 : quantize_value(w[k + 16], d, -8.0f, 7.0f);
        panel[256 * b + 64 * (k / 4) + 4 * j + k % 4] =
            static_cast<uint8_t>((lo + 8) | ((hi + 8) << 4));
      }
    }
  }
}

void qgemm_dequantize_weights(QWeightType t, const uint8_t* packed, int64_t N, int64_t K,
                              float* W_nk) {
  const int64_t nb = K / kQBlock, panel_bytes = qgemm_panel_bytes(t, K);
  const int64_t so = qgemm_panel_scales_offset(t, K);
  for (int64_t n = 0; n < N; ++n) {
    const uint8_t* panel = packed + (n / kQPanelCols) * panel_bytes;
    const int64_t j = n % kQPanelCols;
    for (int64_t b = 0; b < nb; ++b) {
      const float d = fp32_from_fp16(get_scale(panel, so, b, j));
      for (int k = 0; k < kQBlock; ++k) {
        int q;
        if (t == QWeightType::q8_0) {
          q = static_cast<int8_t>(panel[512 * b + 64 * (k / 4) + 4 * j + k % 4]);
        } else {
          const int kk = k % 16;
          const uint8_t byte = panel[256 * b + 64 * (kk / 4) + 4 * j + kk % 4];
          q = (k < 16 ? byte & 0x0f : byte >> 4) - 8;
        }
        W_nk[n * K + b * kQBlock + k] = static_cast<float>(q) * d;
      }
    }
  }
}

void dequantize_q8_rows(const uint8_t* rows, int64_t M, int64_t K, float* x, int64_t ldx) {
  for (int64_t m = 0; m < M; ++m) {
    const int8_t* q = q8_row_codes(rows, K, m);
    for (int64_t k = 0; k < K; ++k)
      x[m * ldx + k] = static_cast<float>(q[k]) * q8_row_scale(rows, K, m, k / kQBlock);
  }
}

}  // namespace dvr
