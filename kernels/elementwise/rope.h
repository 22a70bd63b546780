#pragma once
// Rotary position embedding, LLaMA / Hugging Face "rotate half" convention: within every head of
// d = head_dim values, element i pairs with element i + d/2 and the pair is rotated by
// angle(p, i) = p * theta^(-2i/d) for the token's position p:
//
//   y[i]       = x[i] cos - x[i + d/2] sin     computed as fma(x[i], cos, -(x[i + d/2] * sin))
//   y[i + d/2] = x[i + d/2] cos + x[i] sin     computed as fma(x[i + d/2], cos, x[i] * sin)
//
// (HF: q * cos + rotate_half(q) * sin with cos = cat(cos_i, cos_i).) No reduction, so every variant
// gives the scalar reference's bits.
//
// Layouts: x holds `tokens` rows with row stride ldx; head h of token t is
// x[t * ldx + h * head_dim .. + head_dim) (Q or K straight out of their projection). y likewise
// (ldy); y may be x (in place). positions[t] is token t's position (0 <= p < max_positions of the
// table). The tables are [max_positions][head_dim / 2] row-major: cos_table[p * (d/2) + i].
//
// Who builds the tables: the plan, once per model, with rope_build_tables() (theta and head_dim
// from the model file); it evaluates the angles and cos/sin in double precision with the
// project's own IEEE-only routines and rounds once to float, so the tables are the same bits on
// every machine. (HF computes the angles in float32; at position ~1000 that differs from the exact
// angle by up to ~6e-5 rad.)
//
// Threads split the tokens.
#include <cstdint>

#include "kernels/core/slice.h"

namespace dvr {

struct RopeArgs {
  int64_t tokens = 0, heads = 0, head_dim = 0;  // head_dim even
  const float* x = nullptr;
  int64_t ldx = 0;
  float* y = nullptr;
  int64_t ldy = 0;
  const int32_t* positions = nullptr;  // tokens
  const float* cos_table = nullptr;    // [max_positions][head_dim / 2]
  const float* sin_table = nullptr;
};

using RopeFn = void (*)(const RopeArgs& args, ThreadSlice ts);

// Fills cos_table and sin_table ([max_positions][head_dim / 2] each) for base theta.
void rope_build_tables(int64_t max_positions, int64_t head_dim, double theta, float* cos_table,
                       float* sin_table);

void rope_scalar(const RopeArgs& args, ThreadSlice ts);
void rope_avx2(const RopeArgs& args, ThreadSlice ts);
void rope_neon(const RopeArgs& args, ThreadSlice ts);

}  // namespace dvr
