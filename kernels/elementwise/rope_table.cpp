// cos/sin tables for rope (see rope.h). Built once per model at plan time. The double-precision
// log, exp, sin and cos below use only IEEE operations in a fixed order (no libm), so the tables
// are bit-identical on every machine; their error before the final rounding to float is around
// 1e-15, far below the float spacing.
#include <cmath>
#include <vector>

#include "kernels/elementwise/rope.h"
#include "kernels/math/sincos_f64.h"

namespace dvr {

namespace {

constexpr double kLn2 = 0x1.62e42fefa39efp-1;
constexpr double kLn2Hi = 0x1.62e42fee00000p-1;  // 32 significant bits: k * kLn2Hi is exact
constexpr double kLn2Lo = 0x1.a39ef35793c76p-33;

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
      const math::SinCos sc =
          math::sin_cos_f64(static_cast<double>(p) * inv_freq[static_cast<size_t>(i)]);
      cos_table[p * half + i] = static_cast<float>(sc.cos);
      sin_table[p * half + i] = static_cast<float>(sc.sin);
    }
  }
}

}  // namespace dvr
