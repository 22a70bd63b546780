// cos/sin tables for rope (see rope.h). Built once per model at plan time. The double-precision
// log, exp, sin and cos below use only IEEE operations in a fixed order (no libm), so the tables
// are bit-identical on every machine; their error before the final rounding to float is around
// 1e-15, far below the float spacing.
#include <cmath>
#include <vector>

#include "kernels/elementwise/rope.h"

namespace dvr {

namespace {

constexpr double kLn2 = 0x1.62e42fefa39efp-1;
constexpr double kLn2Hi = 0x1.62e42fee00000p-1;  // 32 significant bits: k * kLn2Hi is exact
constexpr double kLn2Lo = 0x1.a39ef35793c76p-33;
constexpr double kTwoOverPi = 0x1.45f306dc9c883p-1;
// pi/2 as three parts; the first two have 33 significant bits, so k * part is exact for k < 2^20.
constexpr double kPiOver2A = 0x1.921fb54400000p+0;
constexpr double kPiOver2B = 0x1.0b4611a600000p-34;
constexpr double kPiOver2C = 0x1.3198a2e037073p-69;

// ln v for a normal v > 0: v = m 2^e with m in [sqrt(1/2), sqrt(2)), ln m = 2 atanh(t),
// t = (m - 1) / (m + 1), |t| < 0.172, summed from the smallest term up.
double log_positive(double v) {
  int e = 0;
  double m = std::frexp(v, &e);
  if (m < 0x1.6a09e667f3bcdp-1) {
    m = m * 2.0;
    e = e - 1;
  }
  const double t = (m - 1.0) / (m + 1.0);
  const double t2 = t * t;
  double sum = 0.0;
  for (int k = 30; k >= 0; --k) {
    double power = t;
    for (int j = 0; j < k; ++j) power = power * t2;
    sum = sum + power / (2 * k + 1);
  }
  return (2.0 * sum) + static_cast<double>(e) * kLn2;
}

// e^v for |v| < 700: v = k ln2 + r, |r| <= ln2/2, Taylor series to r^27 in Horner form.
double exp_double(double v) {
  const double k = std::nearbyint(v / kLn2);
  const double r = (v - k * kLn2Hi) - k * kLn2Lo;
  double p = 1.0;
  for (int j = 27; j >= 1; --j) p = 1.0 + (r / j) * p;
  return std::ldexp(p, static_cast<int>(k));
}

struct SinCos {
  double sin, cos;
};

// sin and cos of 0 <= a < 2^19: a = k pi/2 + r, |r| <= pi/4 (+ rounding), Taylor series of r.
SinCos sin_cos(double a) {
  const double k = std::nearbyint(a * kTwoOverPi);
  const double r = ((a - k * kPiOver2A) - k * kPiOver2B) - k * kPiOver2C;
  const double r2 = r * r;
  double s = 1.0, c = 1.0;
  for (int j = 13; j >= 1; --j) {
    s = 1.0 - (r2 / ((2.0 * j) * (2.0 * j + 1.0))) * s;
    c = 1.0 - (r2 / ((2.0 * j - 1.0) * (2.0 * j))) * c;
  }
  s = r * s;
  const int quadrant = static_cast<int>(static_cast<int64_t>(k) & 3);
  switch (quadrant) {
    case 0:
      return {s, c};
    case 1:
      return {c, -s};
    case 2:
      return {-s, -c};
    default:
      return {-c, s};
  }
}

}  // namespace

void rope_build_tables(int64_t max_positions, int64_t head_dim, double theta, float* cos_table,
                       float* sin_table) {
  const int64_t half = head_dim / 2;
  const double log_theta = log_positive(theta);
  std::vector<double> inv_freq(static_cast<size_t>(half));
  for (int64_t i = 0; i < half; ++i) {
    const double exponent = static_cast<double>(2 * i) / static_cast<double>(head_dim);
    inv_freq[static_cast<size_t>(i)] = exp_double(-exponent * log_theta);
  }
  for (int64_t p = 0; p < max_positions; ++p) {
    for (int64_t i = 0; i < half; ++i) {
      const SinCos sc = sin_cos(static_cast<double>(p) * inv_freq[static_cast<size_t>(i)]);
      cos_table[p * half + i] = static_cast<float>(sc.cos);
      sin_table[p * half + i] = static_cast<float>(sc.sin);
    }
  }
}

}  // namespace dvr
