// NEON dotprod probe: 128-bit SDOT (ARMv8.2-A dotprod).
#include <arm_neon.h>

#include "bench/peak_probes.h"

namespace dvr::bench::probe {

namespace {
volatile int g_sink_i32;
}  // namespace

// 24 independent accumulators, each taking 16 s8 x s8 multiply-adds per instruction.
double int8_sdot_neon(int64_t iters) {
  constexpr int kChains = 24;
  const int8x16_t a = vdupq_n_s8(3);
  const int8x16_t b = vdupq_n_s8(-2);
  int32x4_t acc[kChains];
  for (int j = 0; j < kChains; ++j) acc[j] = vdupq_n_s32(j);
  for (int64_t i = 0; i < iters; ++i) {
#pragma GCC unroll 24
    for (int j = 0; j < kChains; ++j) acc[j] = vdotq_s32(acc[j], a, b);
  }
  int32x4_t s = acc[0];
  for (int j = 1; j < kChains; ++j) s = vaddq_s32(s, acc[j]);
  g_sink_i32 = vaddvq_s32(s);
  return static_cast<double>(iters) * kChains * 16 * 2;
}

}  // namespace dvr::bench::probe
