#include "server/fusion/consistency.hpp"

#include <algorithm>
#include <cmath>

namespace rinknav::fusion {

void prediction_monitor::add(double ekf_error_m, double loops_error_m, double loops_gap_s) noexcept {
  ++passings_;
  recent_.push_back({ekf_error_m * ekf_error_m, loops_error_m * loops_error_m, loops_gap_s});
  // A window, not a running mean: a standing start's 50 m of the loops must not outweigh
  // the laps after it.
  while (recent_.size() > static_cast<std::size_t>(params_.memory_passings)) recent_.pop_front();
}

double prediction_monitor::rms(double errors::*field) const noexcept {
  double sum = 0;
  for (const auto& e : recent_) sum += e.*field;
  return recent_.empty() ? 0.0 : std::sqrt(sum / static_cast<double>(recent_.size()));
}

double prediction_monitor::ekf_weight(double loops_gap_s) const noexcept {
  if (passings_ < static_cast<std::uint64_t>(params_.min_passings)) return 1.0;
  double longest_gap_s = 0;
  for (const auto& e : recent_) longest_gap_s = std::max(longest_gap_s, e.loops_gap_s);
  if (loops_gap_s > params_.gap_margin * longest_gap_s) return 1.0;
  const double floor_m = params_.floor_m;
  const double ekf_m = std::max(ekf_rms_m(), floor_m), loops_m = std::max(loops_rms_m(), floor_m);
  // The likelihood ratio of the two models is the ratio of their mean squares to the n/2;
  // the prior odds favour the EKF (it has the loops and the phone).
  const double n = static_cast<double>(recent_.size());
  return 1.0 / (1.0 + std::pow(ekf_m / loops_m, n) / params_.ekf_prior_odds);
}

}  // namespace rinknav::fusion
