#include "server/fusion/still_detector.hpp"

#include <cmath>

#include "protocol/units.hpp"

namespace rinknav::fusion {

bool still_detector::add(std::int64_t t_us, const Eigen::Vector3d& f, const Eigen::Vector3d& w) {
  if (previous_f_) {
    const double change = (f - *previous_f_).norm();
    vibration_mps2_ = changes_seen_ ? vibration_mps2_ + params_.vibration_gain * (change - vibration_mps2_) : change;
    changes_seen_ = true;
  }
  previous_f_ = f;
  const bool still = std::abs(f.norm() - standard_gravity_mps2) < params_.max_gravity_error_mps2 &&
                     w.norm() < params_.max_rate_rad_s && vibration_mps2_ < params_.max_vibration_mps2;
  if (still) {
    if (!still_since_us_) still_since_us_ = t_us;
    return false;
  }
  const bool rest_ended = resting(t_us);
  still_since_us_.reset();
  return rest_ended;
}

}  // namespace rinknav::fusion
