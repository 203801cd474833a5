#pragma once
#include <cstdint>

namespace rinknav::fusion {

/// A loop or a curve's boundary crossed at t_us, a line across the track at s_m.
struct passing_input {
  std::int64_t t_us;
  double s_m, sigma_m;
  bool used = false;      ///< outcome of its last application in the EKF
  bool landmark = false;  ///< a curve's start or end seen in the yaw rate, not a loop
};

}  // namespace rinknav::fusion
