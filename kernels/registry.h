#pragma once
// Run-time kernel selection: one table of function pointers per (ISA level, profile), built from
// kernels/kernel_list.h. A session picks its table once; the compiled plan records the variant
// chosen for every node.
#include <string>
#include <vector>

#include "kernels/core/level.h"
#include "kernels/core/profile.h"
#include "kernels/kernel_list.h"

namespace dvr {

using AnyKernelFn = void (*)();

struct KernelVariant {
  const char* op;
  Level level;
  Profile profile;
  const char* name;  // function name, e.g. "gemm_f32_avx2"
  AnyKernelFn fn;
  template <class Fn>
  Fn as() const {
    return reinterpret_cast<Fn>(fn);
  }
};

// Every variant compiled into this binary, in list order.
const std::vector<KernelVariant>& all_kernel_variants();

// Exact variants of `op` that this machine can run, the scalar reference first.
std::vector<KernelVariant> host_exact_variants(const std::string& op);

// The variant a session at (level, profile) uses for `op`: the highest level the session level
// includes; at equal level a fast variant wins in the fast profile.
const KernelVariant* select_variant(const std::string& op, Level level, Profile profile);

struct KernelTable {
  Level level = Level::scalar;
  Profile profile = Profile::exact;
#define DVR_TABLE_ENTRY(op, Fn) \
  Fn op = nullptr;              \
  const char* op##_variant = nullptr;
  DVR_KERNEL_OPS(DVR_TABLE_ENTRY)
#undef DVR_TABLE_ENTRY
};

// The table for (level, profile), built once. Throws dvr::Error when this machine cannot run
// `level`.
const KernelTable& kernel_table(Level level, Profile profile);

}  // namespace dvr
