#pragma once
// Element-wise ops: activations, the gated SwiGLU product and the residual add.
//
//   activation    y[i] = act(x[i])         act: gelu (erf form, PyTorch's default), quick_gelu
//                                         x sigmoid(1.702 x) (CLIP), silu, sigmoid, tanh
//   swiglu        y[r, j] = silu(gate[r, j]) * up[r, j]                (LLaMA FFN)
//   residual_add  y[i] = fma(alpha, b[i], a[i])   (alpha = 1 gives a + b exactly rounded)
//
// Activations are the kernels/math functions (see math_scalar.h for their error bounds), so every
// variant gives the scalar reference's bits. There is no reduction.
//
// Layouts: activation and residual_add work on n contiguous floats; y may be x (or a). swiglu
// works on `rows` rows of n floats with separate strides, so it reads either two tensors (gate
// [rows, n], up [rows, n]) or one fused projection whose rows are [gate | up]: gate = p,
// up = p + n, ldg = ldu = 2n (the layout of a gate/up GEMM with concatenated weights). y may alias
// gate when ldy == ldg.
//
// Threads: activation and residual_add split the n elements in blocks of 64; swiglu splits rows.
#include <cstdint>

#include "kernels/core/slice.h"

namespace dvr {

enum class Activation : uint8_t { gelu, quick_gelu, silu, sigmoid, tanh };

const char* activation_name(Activation a);

struct ActivationArgs {
  int64_t n = 0;
  const float* x = nullptr;
  float* y = nullptr;
  Activation act = Activation::gelu;
};

struct SwigluArgs {
  int64_t rows = 0, n = 0;
  const float* gate = nullptr;
  int64_t ldg = 0;
  const float* up = nullptr;
  int64_t ldu = 0;
  float* y = nullptr;
  int64_t ldy = 0;
};

struct ResidualAddArgs {
  int64_t n = 0;
  const float* a = nullptr;
  const float* b = nullptr;
  float alpha = 1.0f;
  float* y = nullptr;
};

using ActivationFn = void (*)(const ActivationArgs& args, ThreadSlice ts);
using SwigluFn = void (*)(const SwigluArgs& args, ThreadSlice ts);
using ResidualAddFn = void (*)(const ResidualAddArgs& args, ThreadSlice ts);

constexpr int64_t kElementwiseGrain = 64;

void activation_scalar(const ActivationArgs& args, ThreadSlice ts);
void activation_avx2(const ActivationArgs& args, ThreadSlice ts);
void activation_avx512(const ActivationArgs& args, ThreadSlice ts);
void activation_neon(const ActivationArgs& args, ThreadSlice ts);

void swiglu_scalar(const SwigluArgs& args, ThreadSlice ts);
void swiglu_avx2(const SwigluArgs& args, ThreadSlice ts);
void swiglu_avx512(const SwigluArgs& args, ThreadSlice ts);
void swiglu_neon(const SwigluArgs& args, ThreadSlice ts);

void residual_add_scalar(const ResidualAddArgs& args, ThreadSlice ts);
void residual_add_avx2(const ResidualAddArgs& args, ThreadSlice ts);
void residual_add_neon(const ResidualAddArgs& args, ThreadSlice ts);

}  // namespace dvr
