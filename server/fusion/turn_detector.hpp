#pragma once
/// Curve entry and exit in the gyro. Where a curve begins and ends the yaw rate steps between
/// 0 and v/(R+l): over a stroke cycle its mean crosses the middle 0.6 window after the step.
/// With the EKF running that is the rate about the vertical; before it, the size of the mean
/// rate in the device frame (over whole cycles the sway cancels and only the turn is left),
/// against the loops' speed. Before the EKF it also keeps the times of the current curve's
/// start and the last curve's end (the moving alignment's anchors).
#include <cstdint>
#include <deque>
#include <optional>
#include <utility>

#include <Eigen/Dense>

#include "server/fusion/imu_history.hpp"
#include "server/fusion/params.hpp"
#include "server/fusion/track.hpp"

namespace rinknav::fusion {

class turn_detector {
 public:
  turn_detector(const track& t, const turn_params& p, const stroke_params& stroke)
      : track_(&t), params_(p), stroke_(stroke) {}

  struct event {
    std::int64_t t_us;  ///< when the curve began or ended
    bool entry;         ///< began (else ended)
  };
  /// What the detector is told of the skater's speed: the EKF's (with its lane), or the loops'.
  struct motion {
    bool with_ekf = false;
    double ekf_speed_mps = 0, ekf_lateral_m = 0;
    std::optional<double> loops_speed_mps;
    Eigen::Vector3d gyro_bias = Eigen::Vector3d::Zero();  ///< before the EKF
  };

  /// At a 10 Hz tick (sample `seq`, a window of `cycle_s`): a curve's start or end, if one
  /// was crossed.
  std::optional<event> tick(const imu_history& h, std::uint64_t seq, double cycle_s, const motion& m);
  /// Before the EKF: tick, and keep the curve times.
  void tick_before_ekf(const imu_history& h, std::uint64_t seq, double cycle_s, const motion& m);

  /// In a curve now (none while too slow or too few samples to say).
  std::optional<bool> turning() const noexcept { return turning_; }
  bool in_curve() const noexcept { return turning_.value_or(false); }
  double rate_rad_s() const noexcept { return rate_rad_s_; }  ///< the last window's mean turn rate
  std::optional<std::int64_t> curve_entry_us() const noexcept { return curve_entry_us_; }
  std::optional<std::int64_t> curve_exit_us() const noexcept { return curve_exit_us_; }
  std::optional<std::int64_t> last_entry_us() const noexcept { return last_entry_us_; }

 private:
  const track* track_;
  turn_params params_;
  stroke_params stroke_;
  std::optional<bool> turning_;
  std::optional<std::int64_t> turning_since_us_;  ///< when turning_ last changed
  std::optional<double> prev_ratio_;
  double rate_rad_s_ = 0;
  // Before the EKF: the current curve's start, if seen; the last curve's end and its start.
  std::optional<std::int64_t> curve_entry_us_, curve_exit_us_, last_entry_us_;
};

/// The speed over the window of `span_us` up to `seq` from the turn alone, whatever the
/// station or the attitude: in the device frame, over whole stroke cycles, the mean force is
/// gravity and the centripetal force v·ω (for any turn, of any radius), and the mean rate about
/// it is the turn, shown by the lean's cosine (as the detector does before the EKF). None
/// unless it turns and pulls enough to tell (on a straight both are zero) on a radius near the
/// track's line, steadily: the window before it must agree.
std::optional<double> turn_speed_mps(const imu_history& h, std::uint64_t seq, std::int64_t span_us,
                                     const Eigen::Vector3d& gyro_bias, const track& trk, const turn_params& p);

/// Before the EKF: in a curve the station rate is the turn rate times the line's radius,
/// whatever the lane; the loops filter's rate comes from the last segments (14 % fast in the
/// outer lane's curves). The difference is added to the loops' station until the next passing:
/// (time, metres) steps, all after the latest passing, and their sum.
class gyro_station {
 public:
  void add(std::int64_t t_us, double m);
  void drop_before(std::int64_t t_us);
  void clear() noexcept;
  double m() const noexcept { return sum_m_; }

 private:
  std::deque<std::pair<std::int64_t, double>> steps_;
  double sum_m_ = 0;
};

}  // namespace rinknav::fusion
