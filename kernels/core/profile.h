#pragma once
// Numeric profiles (ARCHITECTURE §4). exact: one canonical arithmetic, bit-identical across ISA
// levels and thread counts. fast: may use other reduction orders or oneDNN; checked against exact
// within stated tolerances.
#include <string>

namespace dvr {

enum class Profile : unsigned char { exact, fast };

inline const char* profile_name(Profile p) { return p == Profile::exact ? "exact" : "fast"; }

inline bool parse_profile(const std::string& s, Profile* out) {
  if (s == "exact") {
    *out = Profile::exact;
    return true;
  }
  if (s == "fast") {
    *out = Profile::fast;
    return true;
  }
  return false;
}

}  // namespace dvr
