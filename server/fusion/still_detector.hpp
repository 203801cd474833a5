#pragma once
/// Still detection on the raw samples: |f| ≈ g, hardly any rotation, and no vibration. A box
/// gliding on the ice shows gravity and no rotation too; its blades' vibration (the running
/// means of the sample-to-sample changes of f and w) tells it apart. A still run ends too when
/// the force leaves its mean (a push). Sequential in sample time: a late passing does not
/// rewind it.
#include <cstdint>
#include <optional>

#include <Eigen/Dense>

#include "server/fusion/imu_history.hpp"
#include "server/fusion/params.hpp"

namespace rinknav::fusion {

class still_detector {
 public:
  explicit still_detector(const still_params& p) : params_(p) {}

  /// One sample (w with the gyro bias removed). True when it ends a rest (a still run of at
  /// least rest_us): a standing start begins.
  bool add(std::int64_t t_us, const Eigen::Vector3d& f_mps2, const Eigen::Vector3d& w_rad_s);
  /// The last sample was still.
  bool still() const noexcept { return still_since_us_.has_value(); }
  /// Still for at least rest_us up to t.
  bool resting(std::int64_t t_us) const noexcept {
    return still_since_us_ && t_us - *still_since_us_ >= params_.rest_us;
  }
  double vibration_mps2() const noexcept { return vibration_mps2_; }
  double gyro_vibration_rad_s() const noexcept { return gyro_vibration_rad_s_; }

 private:
  bool still_now(const Eigen::Vector3d& f, const Eigen::Vector3d& w) const;

  still_params params_;
  std::optional<Eigen::Vector3d> previous_f_, previous_w_;
  bool changes_seen_ = false;
  double vibration_mps2_ = 1.0, gyro_vibration_rad_s_ = 1.0;
  std::optional<std::int64_t> still_since_us_;                ///< first sample of the current still run
  Eigen::Vector3d run_f_sum_mps2_ = Eigen::Vector3d::Zero();  ///< its force, summed
  std::int64_t run_samples_ = 0;
};

/// The means over a still second, for a rest fix (the gyro's bias, gravity's direction).
struct rest_means {
  Eigen::Vector3d f_mps2, w_rad_s;  ///< device frame
};
/// The still second ending fix_lag_us before seq, if it was a rest: at least min_samples, and its two halves'
/// means agree per axis within halves_sigmas standard errors of the second's own noise. The
/// detector's rate limit lets a slow motion through: on an independent arena a skater bending
/// into her stance turned the phone at 0.01 → 0.14 rad/s over the last 0.7 s of its still run;
/// that second's mean took the gyro's bias 0.031 rad/s off, the tilt then drifted 0.6 °/s on
/// the straights, and the speed sagged 12.4 → 8.3 m/s along one.
std::optional<rest_means> rest_window(const imu_history& h, std::uint64_t seq, const still_params& p);

}  // namespace rinknav::fusion
