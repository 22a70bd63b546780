#include "kernels/core/cpu_features.h"

#if defined(__x86_64__)
#include <cpuid.h>
#elif defined(__aarch64__)
#include <asm/hwcap.h>
#include <sys/auxv.h>
#endif

namespace dvr {

namespace {

CpuFeatures detect() {
  CpuFeatures f;
#if defined(__x86_64__)
  unsigned a = 0, b = 0, c = 0, d = 0;
  if (!__get_cpuid(1, &a, &b, &c, &d)) return f;
  const bool osxsave = (c >> 27) & 1;
  const bool fma = (c >> 12) & 1;
  const bool f16c = (c >> 29) & 1;
  const bool avx = (c >> 28) & 1;
  unsigned long long xcr0 = 0;
  if (osxsave) {
    unsigned lo = 0, hi = 0;
    __asm__ volatile("xgetbv" : "=a"(lo), "=d"(hi) : "c"(0));
    xcr0 = (static_cast<unsigned long long>(hi) << 32) | lo;
  }
  const bool os_ymm = (xcr0 & 0x6) == 0x6;      // SSE and AVX state
  const bool os_zmm = (xcr0 & 0xe6) == 0xe6;    // + opmask, ZMM_Hi256, Hi16_ZMM
  if (!avx || !os_ymm) return f;
  f.fma = fma;
  f.f16c = f16c;
  if (__get_cpuid_count(7, 0, &a, &b, &c, &d)) {
    f.avx2 = (b >> 5) & 1;
    if (os_zmm) {
      f.avx512f = (b >> 16) & 1;
      f.avx512dq = (b >> 17) & 1;
      f.avx512bw = (b >> 30) & 1;
      f.avx512vl = (b >> 31) & 1;
      f.avx512_vnni = (c >> 11) & 1;
    }
  }
  if (__get_cpuid_count(7, 1, &a, &b, &c, &d)) {
    f.avx_vnni = (a >> 4) & 1;
    if (os_zmm) f.avx512_bf16 = (a >> 5) & 1;
  }
#elif defined(__aarch64__)
  const unsigned long hw = getauxval(AT_HWCAP);
  const unsigned long hw2 = getauxval(AT_HWCAP2);
  f.neon = (hw & HWCAP_ASIMD) != 0;
  f.dotprod = (hw & HWCAP_ASIMDDP) != 0;
#ifdef HWCAP2_I8MM
  f.i8mm = (hw2 & HWCAP2_I8MM) != 0;
#else
  f.i8mm = (hw2 & (1UL << 13)) != 0;
#endif
#endif
  return f;
}

}  // namespace

const CpuFeatures& host_cpu_features() {
  static const CpuFeatures features = detect();
  return features;
}

bool supports_level(const CpuFeatures& f, Level level) {
  switch (level) {
    case Level::scalar: return true;
    case Level::avx2: return kHostArch == Arch::x86_64 && f.avx2 && f.fma && f.f16c;
    case Level::avx2_vnni: return supports_level(f, Level::avx2) && f.avx_vnni;
    case Level::avx512:
      return supports_level(f, Level::avx2) && f.avx512f && f.avx512bw && f.avx512vl &&
             f.avx512dq && f.avx512_vnni;
    case Level::neon: return kHostArch == Arch::aarch64 && f.neon;
    case Level::neon_dotprod: return supports_level(f, Level::neon) && f.dotprod;
    case Level::neon_i8mm: return supports_level(f, Level::neon_dotprod) && f.i8mm;
  }
  return false;
}

Level best_level(const CpuFeatures& f) {
  Level best = Level::scalar;
  for (int i = 0; i < kLevelCount; ++i) {
    const Level l = static_cast<Level>(i);
    if (supports_level(f, l) && level_includes(l, best)) best = l;
  }
  return best;
}

std::string describe_cpu(const CpuFeatures& f) {
  std::string s = kHostArch == Arch::x86_64 ? "x86_64:" : "aarch64:";
  auto add = [&](bool on, const char* name) {
    if (on) {
      s += ' ';
      s += name;
    }
  };
  add(f.avx2, "avx2");
  add(f.fma, "fma");
  add(f.f16c, "f16c");
  add(f.avx_vnni, "avx_vnni");
  add(f.avx512f, "avx512f");
  add(f.avx512bw, "avx512bw");
  add(f.avx512vl, "avx512vl");
  add(f.avx512dq, "avx512dq");
  add(f.avx512_vnni, "avx512_vnni");
  add(f.avx512_bf16, "avx512_bf16");
  add(f.neon, "neon");
  add(f.dotprod, "dotprod");
  add(f.i8mm, "i8mm");
  s += " -> best level ";
  s += level_name(best_level(f));
  return s;
}

}  // namespace dvr
