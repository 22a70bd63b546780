#pragma once
// sin and cos in double precision from IEEE operations only, in a fixed order (no libm), so the
// results are bit-identical on every machine: plan-time tables (rope) and the planner's ego-motion
// re-expression. |a| < 2^19: a = k pi/2 + r with pi/2 in three parts (the first two with 33
// significant bits, so k * part is exact for |k| < 2^20), |r| <= pi/4 (+ rounding), then Taylor
// series of r to r^27 in nested form. Error before any final rounding to float: around 1e-16.
#include <cmath>
#include <cstdint>

namespace dvr::math {

struct SinCos {
  double sin, cos;
};

inline SinCos sin_cos_f64(double a) {
  constexpr double kTwoOverPi = 0x1.45f306dc9c883p-1;
  constexpr double kPiOver2A = 0x1.921fb54400000p+0;
  constexpr double kPiOver2B = 0x1.0b4611a600000p-34;
  constexpr double kPiOver2C = 0x1.3198a2e037073p-69;
  const double k = std::nearbyint(a * kTwoOverPi);
  const double r = ((a - k * kPiOver2A) - k * kPiOver2B) - k * kPiOver2C;
  const double r2 = r * r;
  double s = 1.0, c = 1.0;
  for (int j = 13; j >= 1; --j) {
    s = 1.0 - (r2 / ((2.0 * j) * (2.0 * j + 1.0))) * s;
    c = 1.0 - (r2 / ((2.0 * j - 1.0) * (2.0 * j))) * c;
  }
  s = r * s;
  switch (static_cast<int>(static_cast<int64_t>(k) & 3)) {
    case 0: return {s, c};
    case 1: return {c, -s};
    case 2: return {-s, -c};
    default: return {-c, s};
  }
}

}  // namespace dvr::math
