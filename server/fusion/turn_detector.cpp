#include "server/fusion/turn_detector.hpp"

#include <algorithm>
#include <cmath>
#include <utility>

#include "protocol/units.hpp"
#include "server/fusion/stroke_cycle.hpp"

namespace rinknav::fusion {

std::optional<turn_detector::event> turn_detector::tick(const imu_history& h, std::uint64_t seq, double cycle_s,
                                                        const motion& m) {
  const imu_entry& last = h.at(seq);
  const std::int64_t from_us = last.t_us - static_cast<std::int64_t>(cycle_s * 1e6);
  const std::uint64_t first =
      h.run_back(seq, [&](const imu_entry& e) { return e.t_us > from_us && (!m.with_ekf || e.after_init); });
  double sum = 0;
  Eigen::Vector3d w_device = Eigen::Vector3d::Zero(), f_device = Eigen::Vector3d::Zero();
  for (std::uint64_t i = seq + 1; i-- > first;) {
    const imu_entry& e = h.at(i);
    sum += e.view.yaw_rate_rad_s;
    w_device += e.w - m.gyro_bias;
    f_device += e.f;
  }
  const std::size_t n = seq + 1 - first;
  // The window's mean speed (the EKF's current one has the stroke swing in it).
  const double swing = m.with_ekf && n >= 2 ? window_speed_terms(h, first, seq).swing_now_mps : 0.0;
  const double v = m.with_ekf ? m.ekf_speed_mps - swing : m.loops_speed_mps.value_or(0.0);
  if (static_cast<double>(n) < stroke_.min_samples_per_s * cycle_s || v < params_.min_speed_mps ||
      f_device.norm() < 1e-6) {
    turning_.reset();
    return std::nullopt;
  }
  const double curve_rate =
      v / (track_->line_radius_m() + (m.with_ekf ? m.ekf_lateral_m : params_.lateral_before_ekf_m));
  // Before the EKF the vertical is not known, but the mean force is the resultant through the
  // blade, leaned by atan(v²/(R g)) from it in a curve: the turn about the vertical shows on it
  // by the lean's cosine, and the roll of leaning in and out does not show at all.
  const double lean_cos = standard_gravity_mps2 / std::hypot(standard_gravity_mps2, v * curve_rate);
  const double mean = m.with_ekf ? sum / static_cast<double>(n)
                                 : w_device.dot(f_device.normalized()) / static_cast<double>(n) / lean_cos;
  rate_rad_s_ = mean;
  const double ratio = mean / curve_rate;
  const bool was = turning_.value_or(ratio > params_.initial_ratio);
  const bool now = was ? ratio > params_.leave_ratio : ratio > params_.enter_ratio;
  // A curve lasts 6 s and a straight 8 s: a state held for less is the sway of the strokes
  // (at a start the window is short and the yaw rate small), not a curve's end.
  if (!turning_ && !turning_since_us_) turning_since_us_ = last.t_us;  // kept through gaps
  const bool held = last.t_us - *turning_since_us_ >= params_.min_hold_us;
  if (now != was) turning_since_us_ = last.t_us;
  std::optional<event> crossed;
  if (turning_ && now != was && prev_ratio_ && held) {
    // Between this tick and the last (0.1 s before), where the ratio crossed the threshold.
    const double threshold = was ? params_.leave_ratio : params_.enter_ratio;
    const double frac = std::clamp((threshold - *prev_ratio_) / (ratio - *prev_ratio_), 0.0, 1.0);
    const double t_cross_s = seconds(last.t_us) - 0.1 * (1 - frac);
    crossed = event{static_cast<std::int64_t>((t_cross_s - params_.crossing_lag_cycles * cycle_s) * 1e6), now};
  }
  turning_ = now;
  prev_ratio_ = ratio;
  return crossed;
}

void turn_detector::tick_before_ekf(const imu_history& h, std::uint64_t seq, double cycle_s, const motion& m) {
  if (const auto turn = tick(h, seq, cycle_s, m)) {
    (turn->entry ? curve_entry_us_ : curve_exit_us_) = turn->t_us;
    if (turn->entry) curve_exit_us_.reset();
    if (!turn->entry) last_entry_us_ = std::exchange(curve_entry_us_, std::nullopt);
  }
  if (!turning_) curve_entry_us_.reset();
}

void gyro_station::add(std::int64_t t_us, double m) {
  steps_.push_back({t_us, m});
  sum_m_ += m;
}

void gyro_station::drop_before(std::int64_t t_us) {
  while (!steps_.empty() && steps_.front().first < t_us) {
    sum_m_ -= steps_.front().second;
    steps_.pop_front();
  }
  if (steps_.empty()) sum_m_ = 0;  // no rounding left over
}

void gyro_station::clear() noexcept {
  steps_.clear();
  sum_m_ = 0;
}

}  // namespace rinknav::fusion
