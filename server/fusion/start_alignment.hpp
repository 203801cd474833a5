#pragma once
/// Mounting from a standing start, before the EKF: the attitude in a levelled frame of
/// arbitrary yaw (gravity at rest, the gyro since), the gyro's bias at rest, and from the
/// first second of pushes the direction of travel and the speed and distance pushed. With a
/// passing behind it, that is where the EKF starts.
#include <cstdint>
#include <optional>

#include <Eigen/Dense>
#include <Eigen/Geometry>

#include "server/fusion/imu_history.hpp"
#include "server/fusion/params.hpp"
#include "server/fusion/passing_input.hpp"
#include "server/fusion/skater_ekf.hpp"
#include "server/fusion/track.hpp"
#include "server/fusion/track_filter.hpp"

namespace rinknav::fusion {

/// The rotation a gyro sample makes over dt (device frame before ← after).
Eigen::Quaterniond gyro_turn(const Eigen::Vector3d& w_rad_s, double dt_s);

class start_alignment {
 public:
  /// still: the still second a rest fix averages over, and its test. `level_carrier`: the phone
  /// rides something that stays level on the ice (a pushed box), so its tilt is the last rest's.
  start_alignment(const start_params& p, const still_params& still, bool level_carrier = false)
      : params_(p), still_(still), level_carrier_(level_carrier) {}

  /// A rest has just ended: the pushes begin.
  void begin_start(std::int64_t t_us);
  /// One sample before the EKF (the newest in h): levels at rest (`rest_fix` on a still
  /// second's 10 Hz tick), turns the frame with the gyro, integrates the pushes. Sets the
  /// entry's level_accel and station_m (the distance pushed).
  void add(imu_entry& e, double dt_s, bool rest_fix, const imu_history& h);

  /// A start is under way (its first second showed the direction).
  bool pushed() const noexcept { return push_speed_mps_.has_value(); }
  /// A standing start may be under way at t: pushed, or a rest ended within the time its first
  /// push is sought in.
  bool starting(std::int64_t t_us) const noexcept {
    return pushed() || (rest_ended_us_ && t_us - *rest_ended_us_ < params_.push_search_us);
  }
  /// The speed integrated since the standing start, once it is under way, and in its first
  /// second already once that has gathered min_push_dv_mps: the direction is not known yet,
  /// the speed is (a race starts at a loop: until the second was over she was shown standing
  /// at it, our seeds' false stops of 0.2–0.3 s).
  std::optional<double> push_speed_mps() const noexcept;
  /// The distance pushed since t (a passing), while the start is under way and t in the history.
  std::optional<double> pushed_since_m(std::int64_t t_us, const imu_history& h) const;
  /// The EKF's start at t from a standing start: the station from the loops (lf, predicted to
  /// t) or from the latest passing plus the distance pushed since it.
  std::optional<skater_ekf::start> standing_start(std::int64_t t_us, const track_filter& lf,
                                                  const std::optional<passing_input>& latest_passing,
                                                  const imu_history& h, const track& trk) const;

  const Eigen::Vector3d& gyro_bias() const noexcept { return gyro_bias_; }
  /// The bias's uncertainty: from a still second, or a phone's spread.
  double gyro_bias_sigma_rad_s() const noexcept {
    return gyro_bias_from_rest_ ? params_.gyro_bias_sigma_rest_rad_s : params_.gyro_bias_sigma_phone_rad_s;
  }

 private:
  start_params params_;
  still_params still_;
  Eigen::Quaterniond q_level_ = Eigen::Quaterniond::Identity();
  bool levelled_ = false;
  Eigen::Vector3d gyro_bias_ = Eigen::Vector3d::Zero();
  bool gyro_bias_from_rest_ = false;
  bool level_carrier_;
  /// The last rest's up in the device frame (its mean force's direction): a level carrier's up.
  std::optional<Eigen::Vector3d> rest_up_dev_;
  std::optional<double> forward_yaw_rad_;  ///< the direction of travel in the levelled frame, now
  /// The phone's heading in the levelled frame (integrated), and twice low-passed.
  double heading_rad_ = 0, heading_lp1_rad_ = 0, heading_lp2_rad_ = 0;
  std::optional<double> push_speed_mps_;  ///< speed integrated since a standing start
  double push_distance_m_ = 0;            ///< distance integrated since a standing start
  void begin_pushes(std::int64_t t_us);
  void give_up_start();                                ///< no standing start under way (a hole in its pushes)
  std::optional<std::int64_t> rest_ended_us_;          ///< when the rest before this start ended
  std::optional<std::int64_t> push_start_us_;          ///< when the second the pushes are sought in began
  bool push_done_ = false;                             ///< its first second is over
  Eigen::Vector3d push_dv_ = Eigen::Vector3d::Zero();  ///< velocity gained since the pushes began (levelled frame)
};

}  // namespace rinknav::fusion
