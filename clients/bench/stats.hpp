#pragma once
/// The benchmark's error statistics (accuracy and holdout alike).
#include <algorithm>
#include <cmath>
#include <vector>

namespace rinknav::bench {

/// Root mean square; NaN for none.
inline double rmse(const std::vector<double>& v) {
  double a = 0;
  for (double x : v) a += x * x;
  return v.empty() ? NAN : std::sqrt(a / static_cast<double>(v.size()));
}

/// The 95th percentile of |x|; NaN for none.
inline double p95(std::vector<double> v) {
  if (v.empty()) return NAN;
  for (auto& x : v) x = std::abs(x);
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(0.95 * static_cast<double>(v.size() - 1))];
}

}  // namespace rinknav::bench
