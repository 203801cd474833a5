#pragma once
/// One skater's filter pipeline: IMU preprocessing (gyro bias at rest, gravity direction,
/// mean rotation rate), the track filter, and a bounded history so that late passings are
/// applied at their own time (rewind to the last state before them, apply, replay the rest;
/// the idea of robot_localization's smooth_lagged_data and PX4's delayed horizon).
#include <array>
#include <cstdint>
#include <deque>
#include <optional>

#include "config/config.hpp"
#include "server/fusion/track_filter.hpp"

namespace rinknav::core {

struct skater_state {
  std::int64_t t_us = 0;
  double distance_m = 0;  ///< unwrapped along the measurement line
  double speed_mps = 0;
  double sigma_pos_m = 0;
  double sigma_speed_mps = 0;
};

class skater_pipeline {
 public:
  /// History kept for late data: passings arrive up to 1.5 s late; 5 s leaves margin.
  static constexpr std::int64_t history_us = 5'000'000;

  skater_pipeline(const fusion::track& t, std::optional<config::imu_calibration> cal);

  /// One IMU sample at server time t (specific force m/s², rate rad/s, device frame).
  void add_imu(std::int64_t t_us, const std::array<double, 3>& f_mps2, const std::array<double, 3>& w_rad_s);

  enum class passing_result { accepted, initialised, gated, too_old };
  passing_result add_passing(std::int64_t t_us, double s_m, double sigma_m);

  bool has_state() const noexcept { return filter_.initialized(); }
  /// The state predicted to time t (t ≥ the filter time), without changing the filter.
  skater_state state_at(std::int64_t t_us) const;
  std::int64_t filter_time_us() const noexcept { return filter_.time_us(); }
  std::optional<std::int64_t> last_imu_us() const noexcept { return last_imu_us_; }
  std::optional<std::int64_t> last_speed_fix_us() const noexcept { return last_speed_fix_us_; }
  std::optional<std::int64_t> last_passing_us() const noexcept { return last_passing_us_; }

 private:
  /// A filter input kept for replay: a passing (value = station) or a mean-rate sample
  /// (value = |ω̄| rad/s, signed by the vertical).
  struct input {
    std::int64_t t_us;
    bool is_passing;
    double value;
    double sigma;
  };
  bool apply(const input& in);   ///< false if the input was gated or not applicable
  bool insert(const input& in);  ///< true if the inserted input itself was used

  const fusion::track* track_;
  std::optional<config::imu_calibration> calibration_;
  fusion::track_filter filter_;
  std::deque<input> inputs_;               ///< time-ordered, last history_us
  std::deque<fusion::track_filter> after_; ///< filter state after each input
  std::optional<std::int64_t> last_imu_us_, last_speed_fix_us_, last_passing_us_;

  // IMU preprocessing (sequential in IMU time, independent of passings: not rewound).
  std::array<double, 3> gravity_lp_{0, 0, 0};  ///< low-passed specific force (≈ up when still)
  std::array<double, 3> gyro_bias_{0, 0, 0};
  std::array<double, 3> still_sum_{0, 0, 0};
  int still_count_ = 0;
  static constexpr int rate_window = 50;  ///< 0.5 s at 100 Hz: spans a stroke half-cycle
  std::array<std::array<double, 3>, rate_window> rate_ring_{};
  std::array<double, 3> rate_sum_{0, 0, 0};
  int rate_count_ = 0, rate_pos_ = 0, since_rate_fix_ = 0;
};

}  // namespace rinknav::core
