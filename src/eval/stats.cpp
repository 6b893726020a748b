#include "codetalker/eval/stats.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "codetalker/io/error.h"

namespace codetalker::eval {

namespace {
void check(int64_t k, int64_t n) {
  if (n < 0 || k < 0 || k > n)
    throw Error("binomial statistics need 0 <= k <= n, got k = " + std::to_string(k) +
                ", n = " + std::to_string(n));
}
}  // namespace

Interval wilson_interval(int64_t k, int64_t n, double z) {
  check(k, n);
  if (n == 0) return {0.0, 1.0};
  const double nn = static_cast<double>(n), p = static_cast<double>(k) / nn, z2 = z * z;
  const double denom = 1.0 + z2 / nn;
  const double centre = (p + z2 / (2 * nn)) / denom;
  const double half = z / denom * std::sqrt(p * (1 - p) / nn + z2 / (4 * nn * nn));
  return {std::max(0.0, centre - half), std::min(1.0, centre + half)};
}

double binomial_test_two_sided(int64_t k, int64_t n) {
  check(k, n);
  if (n == 0) return 1.0;
  const int64_t m = std::min(k, n - k);
  if (2 * m == n) return 1.0;
  if (n <= 50) {  // exact: integer binomial coefficients (< 2^53), one power-of-two scaling
    double c = 1, sum = 1;
    for (int64_t i = 1; i <= m; ++i) {
      c = c * static_cast<double>(n - i + 1) / static_cast<double>(i);
      sum += c;
    }
    return std::min(1.0, std::ldexp(2 * sum, -static_cast<int>(n)));
  }
  // P(X <= m) = sum_i C(n, i) / 2^n, summed in log space from the largest
  // term (i = m) down so that large n neither overflows nor underflows early.
  const double nn = static_cast<double>(n);
  auto log_term = [&](int64_t i) {
    const double ii = static_cast<double>(i);
    return std::lgamma(nn + 1) - std::lgamma(ii + 1) - std::lgamma(nn - ii + 1) - nn * std::log(2.0);
  };
  const double top = log_term(m);
  double sum = 0;
  for (int64_t i = m; i >= 0; --i) {
    const double r = std::exp(log_term(i) - top);
    sum += r;
    if (r < 1e-18 * sum) break;
  }
  return std::min(1.0, 2.0 * std::exp(top) * sum);
}

}  // namespace codetalker::eval
