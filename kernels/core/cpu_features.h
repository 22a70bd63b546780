#pragma once
// Run-time CPU feature detection (cpuid + xgetbv on x86, HWCAP on aarch64).
#include <string>

#include "kernels/core/level.h"

namespace dvr {

struct CpuFeatures {
  // x86-64
  bool avx2 = false, fma = false, f16c = false, avx_vnni = false;
  bool avx512f = false, avx512bw = false, avx512vl = false, avx512dq = false;
  bool avx512_vnni = false, avx512_bf16 = false;
  // aarch64
  bool neon = false, dotprod = false, i8mm = false;
};

// Features of the machine this process runs on (detected once, cached).
const CpuFeatures& host_cpu_features();
// The highest level the given features support.
Level best_level(const CpuFeatures& f);
// True when the features are enough to run code written for `level`.
bool supports_level(const CpuFeatures& f, Level level);
// One line such as "x86_64: avx2 fma f16c avx_vnni avx512f ... -> best level avx512".
std::string describe_cpu(const CpuFeatures& f);

}  // namespace dvr
