// Statistics for preference judgements (the user study report): Wilson score
// intervals and the exact two-sided binomial test against p = 0.5.
#pragma once

#include <cstdint>

namespace codetalker::eval {

struct Interval {
  double lo = 0, hi = 1;
};

// Wilson score interval for `k` successes in `n` trials at the two-sided
// confidence level of the normal quantile `z` (1.959963984540054 = 95%).
// n == 0 gives [0, 1]. Throws codetalker::Error unless 0 <= k <= n.
Interval wilson_interval(int64_t k, int64_t n, double z = 1.959963984540054);

// Exact two-sided binomial test of k successes in n trials against p = 0.5
// (scipy.stats.binomtest(k, n).pvalue): the probability of an outcome at
// least as far from n/2 as k, i.e. min(1, 2 * P(X <= min(k, n-k))).
// n == 0 gives 1. Throws codetalker::Error unless 0 <= k <= n.
double binomial_test_two_sided(int64_t k, int64_t n);

}  // namespace codetalker::eval
