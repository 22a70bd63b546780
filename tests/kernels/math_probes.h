#pragma once
// Array drivers for the kernels/math functions, one per ISA version, so that tests can compare the
// versions bit for bit. Each ISA's driver lives in its own file compiled with that ISA's flags.
#include <cstdint>

namespace dvr::test {

enum class MathFn { exp, sigmoid, silu, quick_gelu, tanh, erf, gelu, rsqrt };

constexpr MathFn kAllMathFns[] = {MathFn::exp,  MathFn::sigmoid, MathFn::silu, MathFn::quick_gelu,
                                  MathFn::tanh, MathFn::erf,     MathFn::gelu, MathFn::rsqrt};

inline const char* math_fn_name(MathFn f) {
  switch (f) {
    case MathFn::exp:
      return "exp";
    case MathFn::sigmoid:
      return "sigmoid";
    case MathFn::silu:
      return "silu";
    case MathFn::quick_gelu:
      return "quick_gelu";
    case MathFn::tanh:
      return "tanh";
    case MathFn::erf:
      return "erf";
    case MathFn::gelu:
      return "gelu";
    case MathFn::rsqrt:
      return "rsqrt";
  }
  return "?";
}

// y[i] = f(x[i]) for i < n with one ISA's version (a short tail goes through a padded vector).
using MathApplyFn = void (*)(MathFn f, const float* x, float* y, int64_t n);

#if defined(__x86_64__)
void math_apply_avx2(MathFn f, const float* x, float* y, int64_t n);
void math_apply_avx512(MathFn f, const float* x, float* y, int64_t n);
#else
void math_apply_neon(MathFn f, const float* x, float* y, int64_t n);
#endif

}  // namespace dvr::test
