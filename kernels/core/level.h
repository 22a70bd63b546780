#pragma once
// Instruction-set levels. A kernel variant is written for one level; a session runs at one level.
// Levels are ordered within an architecture: a session at level S may use any variant whose level
// is scalar or belongs to the same architecture with a rank no higher than S.
#include <cstdint>
#include <string>

namespace dvr {

enum class Arch : uint8_t { x86_64, aarch64 };

enum class Level : uint8_t {
  scalar,
  avx2,          // AVX2 + FMA + F16C (x86 baseline)
  avx2_vnni,     // + AVX-VNNI (256-bit vpdpbusd)
  avx512,        // + AVX-512 F/BW/VL/DQ/VNNI
  neon,          // ARMv8-A Advanced SIMD (aarch64 baseline)
  neon_dotprod,  // + SDOT/UDOT (ARMv8.2-A dotprod, Cortex-A76/A78 class)
  neon_i8mm,     // + SMMLA/USDOT (ARMv8.6-A i8mm)
};

constexpr int kLevelCount = 7;

#if defined(__x86_64__)
constexpr Arch kHostArch = Arch::x86_64;
#elif defined(__aarch64__)
constexpr Arch kHostArch = Arch::aarch64;
#else
#error "DiffVLA++ Runtime targets x86_64 and aarch64"
#endif

const char* level_name(Level level);
// Parses a level name ("scalar", "avx2", ...); returns false for an unknown name.
bool parse_level(const std::string& name, Level* out);
// Rank within its architecture: scalar 0, then 1, 2, 3.
int level_rank(Level level);
bool level_is_scalar(Level level);
// The architecture a non-scalar level belongs to.
Arch level_arch(Level level);
// True when a session at `session` may run a variant written for `variant`.
bool level_includes(Level session, Level variant);
// The comma-separated list of level names valid on the host architecture, lowest first.
std::string host_level_names();

}  // namespace dvr
