// NEON probe: 128-bit FMLA (ARMv8-A baseline).
#include <arm_neon.h>

#include "bench/peak_probes.h"

namespace dvr::bench::probe {

namespace {
volatile float g_sink_f32;
}  // namespace

// 24 chains of acc = 1e-7 + acc * 0.999999 in q registers (32 available).
double fp32_fmla_neon(int64_t iters) {
  constexpr int kChains = 24;
  const float32x4_t mul = vdupq_n_f32(0.999999f);
  const float32x4_t add = vdupq_n_f32(1e-7f);
  float32x4_t acc[kChains];
  for (int j = 0; j < kChains; ++j) acc[j] = vdupq_n_f32(0.01f * static_cast<float>(j + 1));
  for (int64_t i = 0; i < iters; ++i) {
#pragma GCC unroll 24
    for (int j = 0; j < kChains; ++j) acc[j] = vfmaq_f32(add, acc[j], mul);
  }
  float32x4_t s = acc[0];
  for (int j = 1; j < kChains; ++j) s = vaddq_f32(s, acc[j]);
  g_sink_f32 = vaddvq_f32(s);
  return static_cast<double>(iters) * kChains * 4 * 2;
}

}  // namespace dvr::bench::probe
