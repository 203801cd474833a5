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
  // A gap in the window: its mean rate lies in the samples before it. (Its state follows the
  // window with a gap too; only no start or end is placed from it.)
  if (turning_ && now != was && prev_ratio_ && held && h.longest_step_us(first, seq) <= params_.max_gap_us) {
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

namespace {

/// The turn's speed over samples [first, last], as turn_speed_mps says.
std::optional<double> window_turn_speed(const imu_history& h, std::uint64_t first, std::uint64_t last,
                                        const Eigen::Vector3d& gyro_bias, const track& trk, const turn_params& p) {
  if (first >= last || h.longest_step_us(first, last) > p.max_gap_us) return std::nullopt;
  Eigen::Vector3d w_sum = Eigen::Vector3d::Zero(), f_sum = Eigen::Vector3d::Zero();
  for (std::uint64_t i = first; i <= last; ++i) {
    w_sum += h.at(i).w;
    f_sum += h.at(i).f;
  }
  const double n = static_cast<double>(last + 1 - first);
  const Eigen::Vector3d f_mean = f_sum / n, w_mean = w_sum / n - gyro_bias;
  const double f_norm = f_mean.norm();
  if (!(f_norm > standard_gravity_mps2)) return std::nullopt;
  const double centripetal_mps2 = std::sqrt(f_norm * f_norm - standard_gravity_mps2 * standard_gravity_mps2);
  const double lean_cos = standard_gravity_mps2 / f_norm;
  const double rate_rad_s = std::abs(w_mean.dot(f_mean / f_norm)) / lean_cos;
  if (rate_rad_s < p.turn_speed_min_rate_rad_s || centripetal_mps2 < p.turn_speed_min_centripetal_mps2)
    return std::nullopt;
  const double v_mps = centripetal_mps2 / rate_rad_s, radius_m = v_mps / rate_rad_s;
  if (radius_m < trk.line_radius_m() - p.turn_speed_inner_m || radius_m > trk.line_radius_m() + p.turn_speed_outer_m)
    return std::nullopt;
  return v_mps;
}

}  // namespace

std::optional<double> turn_speed_mps(const imu_history& h, std::uint64_t seq, std::int64_t span_us,
                                     const Eigen::Vector3d& gyro_bias, const track& trk, const turn_params& p) {
  // This window and the one before it, both whole cycles, must agree: a window across a
  // curve's start or end (the lean and the turn come and go at their own pace) came out 0.5–2
  // times the speed on one simulator or the other; the middle of a curve within a few per cent.
  const std::uint64_t first = h.window_back(seq, span_us);
  if (first <= h.first_seq()) return std::nullopt;
  const auto now = window_turn_speed(h, first, seq, gyro_bias, trk, p);
  if (!now) return std::nullopt;
  const auto before = window_turn_speed(h, h.window_back(first - 1, span_us), first - 1, gyro_bias, trk, p);
  if (!before || std::abs(*now - *before) > p.turn_speed_steady * *now) return std::nullopt;
  return (*now + *before) / 2;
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
