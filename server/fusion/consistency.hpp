#pragma once
/// Truth-free consistency at the loops: each passing checks what each estimator predicted for
/// it, taken before it is fused (the residual `rinknav-bench holdout` reports). What is shown
/// is the two estimates mixed by the probability that each is the better model of the recent
/// passings, as an IMM filter mixes its models: a phone whose path persistently disagrees
/// with the loops gives way to them — a phone is extra information, and the estimate must
/// never be worse than the loops alone (#17).
#include <cstdint>
#include <deque>

#include "server/fusion/params.hpp"

namespace rinknav::fusion {

class prediction_monitor {
 public:
  explicit prediction_monitor(const consistency_params& p) : params_(p) {}

  /// At a passing: each estimator's along-track error predicting it, and how long the loops
  /// had gone without a passing then.
  void add(double ekf_error_m, double loops_error_m, double loops_gap_s) noexcept;
  /// The EKF's share of what is shown, `loops_gap_s` after the loops' last passing: the
  /// probability that it is the better model of the recent passings (each one's residuals
  /// Gaussian with its own mean square; prior odds ekf_prior_odds for it). 1 until
  /// min_passings (before, the loops have known the skater too short a time), and 1 beyond
  /// the longest gap the loops were checked over, times gap_margin (a skater stopping after
  /// the last loop: the loops run on).
  double ekf_weight(double loops_gap_s) const noexcept;
  std::uint64_t passings() const noexcept { return passings_; }
  /// Recent RMS errors at the passings.
  double ekf_rms_m() const noexcept { return rms(&errors::ekf_m2); }
  double loops_rms_m() const noexcept { return rms(&errors::loops_m2); }

 private:
  struct errors {
    double ekf_m2, loops_m2, loops_gap_s;
  };
  double rms(double errors::*field) const noexcept;
  consistency_params params_;
  std::uint64_t passings_ = 0;
  std::deque<errors> recent_;  ///< the last memory_passings
};

}  // namespace rinknav::fusion
