#include "kernels/core/level.h"

namespace dvr {

namespace {
constexpr const char* kNames[kLevelCount] = {"scalar", "avx2", "avx2_vnni", "avx512",
                                             "neon", "neon_dotprod", "neon_i8mm"};
}

const char* level_name(Level level) { return kNames[static_cast<int>(level)]; }

bool parse_level(const std::string& name, Level* out) {
  for (int i = 0; i < kLevelCount; ++i) {
    if (name == kNames[i]) {
      *out = static_cast<Level>(i);
      return true;
    }
  }
  return false;
}

int level_rank(Level level) {
  switch (level) {
    case Level::scalar: return 0;
    case Level::avx2: return 1;
    case Level::avx2_vnni: return 2;
    case Level::avx512: return 3;
    case Level::neon: return 1;
    case Level::neon_dotprod: return 2;
    case Level::neon_i8mm: return 3;
  }
  return 0;
}

bool level_is_scalar(Level level) { return level == Level::scalar; }

Arch level_arch(Level level) {
  switch (level) {
    case Level::neon:
    case Level::neon_dotprod:
    case Level::neon_i8mm: return Arch::aarch64;
    default: return Arch::x86_64;
  }
}

bool level_includes(Level session, Level variant) {
  if (level_is_scalar(variant)) return true;
  if (level_is_scalar(session)) return false;
  return level_arch(session) == level_arch(variant) && level_rank(variant) <= level_rank(session);
}

std::string host_level_names() {
  std::string out = "scalar";
  for (int i = 1; i < kLevelCount; ++i) {
    const Level l = static_cast<Level>(i);
    if (level_arch(l) == kHostArch) {
      out += ", ";
      out += kNames[i];
    }
  }
  return out;
}

}  // namespace dvr
