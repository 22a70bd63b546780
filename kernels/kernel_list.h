#pragma once
// The one list of kernel ops and their variants. Adding a variant is one function plus one line in
// DVR_KERNEL_VARIANTS; the dispatch table (kernels/registry.h), the exactness tests and the
// benchmarks all iterate this list.
#include "kernels/gemm/gemm_f32.h"

#if defined(__x86_64__)
#define DVR_ON_X86(...) __VA_ARGS__
#define DVR_ON_ARM(...)
#else
#define DVR_ON_X86(...)
#define DVR_ON_ARM(...) __VA_ARGS__
#endif

// X(op, function type)
#define DVR_KERNEL_OPS(X) \
  X(gemm_f32, GemmF32Fn)

// V(op, level, profile, function). profile `exact` variants are bit-identical to the op's scalar
// variant and serve both profiles; `fast` variants are only chosen in the fast profile.
#define DVR_KERNEL_VARIANTS(V) \
  V(gemm_f32, scalar, exact, gemm_f32_scalar)
