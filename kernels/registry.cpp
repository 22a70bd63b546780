#include "kernels/registry.h"

#include <mutex>
#include <type_traits>

#include "kernels/core/cpu_features.h"
#include "kernels/core/error.h"

namespace dvr {

namespace {

#define DVR_OP_TYPE(op, Fn) using op##_fn_type = Fn;
DVR_KERNEL_OPS(DVR_OP_TYPE)
#undef DVR_OP_TYPE

// Every listed function must have its op's exact type.
#define DVR_CHECK_TYPE(op, level, profile, fn)                                       \
  static_assert(std::is_same_v<decltype(&fn), op##_fn_type>, #fn " has the wrong type");
DVR_KERNEL_VARIANTS(DVR_CHECK_TYPE)
#undef DVR_CHECK_TYPE

std::vector<KernelVariant> make_variants() {
  std::vector<KernelVariant> v;
#define DVR_VARIANT(op, level, profile, fn) \
  v.push_back({#op, Level::level, Profile::profile, #fn, reinterpret_cast<AnyKernelFn>(&fn)});
  DVR_KERNEL_VARIANTS(DVR_VARIANT)
#undef DVR_VARIANT
  return v;
}

bool better(const KernelVariant& cand, const KernelVariant* best, Profile profile) {
  if (!best) return true;
  if (level_rank(cand.level) != level_rank(best->level))
    return level_rank(cand.level) > level_rank(best->level);
  return profile == Profile::fast && cand.profile == Profile::fast &&
         best->profile == Profile::exact;
}

}  // namespace

const std::vector<KernelVariant>& all_kernel_variants() {
  static const std::vector<KernelVariant> variants = make_variants();
  return variants;
}

std::vector<KernelVariant> host_exact_variants(const std::string& op) {
  std::vector<KernelVariant> out;
  const CpuFeatures& cpu = host_cpu_features();
  for (const KernelVariant& kv : all_kernel_variants()) {
    if (op != kv.op || kv.profile != Profile::exact || !supports_level(cpu, kv.level)) continue;
    if (level_is_scalar(kv.level))
      out.insert(out.begin(), kv);
    else
      out.push_back(kv);
  }
  return out;
}

const KernelVariant* select_variant(const std::string& op, Level level, Profile profile) {
  const KernelVariant* best = nullptr;
  for (const KernelVariant& kv : all_kernel_variants()) {
    if (op != kv.op || !level_includes(level, kv.level)) continue;
    if (kv.profile == Profile::fast && profile != Profile::fast) continue;
    if (better(kv, best, profile)) best = &kv;
  }
  return best;
}

const KernelTable& kernel_table(Level level, Profile profile) {
  if (!supports_level(host_cpu_features(), level)) {
    throw Error(std::string("ISA level '") + level_name(level) +
                "' is not supported by this CPU (" + describe_cpu(host_cpu_features()) + ")");
  }
  static std::mutex mu;
  static KernelTable tables[kLevelCount][2];
  static bool built[kLevelCount][2] = {};
  const int li = static_cast<int>(level), pi = static_cast<int>(profile);
  std::lock_guard<std::mutex> lock(mu);
  if (!built[li][pi]) {
    KernelTable& t = tables[li][pi];
    t.level = level;
    t.profile = profile;
#define DVR_FILL(op, Fn)                                              \
  if (const KernelVariant* kv = select_variant(#op, level, profile)) { \
    t.op = kv->as<Fn>();                                              \
    t.op##_variant = kv->name;                                        \
  }
    DVR_KERNEL_OPS(DVR_FILL)
#undef DVR_FILL
    built[li][pi] = true;
  }
  return tables[li][pi];
}

}  // namespace dvr
