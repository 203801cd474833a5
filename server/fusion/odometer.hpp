#pragma once
// The distance skated as shown: it never steps.

#include <cstdint>
#include <optional>

namespace rinknav::fusion {

/// Follows the estimator's path skated, but takes a correction of it (a loop or a late
/// passing moving where she is, the loops handing over to the EKF) spread over time: what
/// is left of it decays with the time constant `catch_up_s` (a 14 m correction is 7 cm an
/// estimate at 100 Hz, 0.7 m a 10 Hz tick). Where the path moves at her speed it is the path
/// itself. A correction back is taken the same way (a counter that never ran back would keep
/// the last one, 2 m, in the session's distance of a skater stopping). PX4's EKF2 spreads
/// its corrections over its outputs the same way (the output predictor), for the same
/// reason: what is shown is driven on, it must not step. A coach's distance counter does not
/// jump.
class odometer {
 public:
  explicit odometer(double catch_up_s) noexcept : catch_up_s_(catch_up_s) {}

  /// What to show at t_us for a skater shown at speed_mps whose path skated is path_m.
  double show(std::int64_t t_us, double speed_mps, double path_m) noexcept;

 private:
  double catch_up_s_;
  std::optional<std::int64_t> t_us_;  ///< of the latest estimate shown
  double shown_m_ = 0;
};

}  // namespace rinknav::fusion
