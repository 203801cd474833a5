#include "server/core/skater_pipeline.hpp"

#include <algorithm>
#include <cmath>

namespace rinknav::core {

namespace {
double norm(const std::array<double, 3>& v) { return std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]); }
constexpr double gravity_mps2 = 9.80665;
}  // namespace

skater_pipeline::skater_pipeline(const fusion::track& t, std::optional<config::imu_calibration> cal)
    : track_(&t), calibration_(cal), filter_(t) {}

void skater_pipeline::add_imu(std::int64_t t_us, const std::array<double, 3>& f_raw, const std::array<double, 3>& w_raw) {
  std::array<double, 3> f = f_raw, w = w_raw;
  if (calibration_) {
    for (int i = 0; i < 3; ++i) {
      f[i] = (f[i] - calibration_->acc_offset_mps2[i]) * calibration_->acc_scale[i];
      w[i] -= calibration_->gyro_offset_rad_s[i];
    }
  }
  if (last_imu_us_ && t_us <= *last_imu_us_) return;  // reordered or repeated after alignment
  const bool first = !last_imu_us_;
  last_imu_us_ = t_us;
  // Gravity direction: 1 s low-pass of specific force (100 Hz ⇒ α = 0.01).
  for (int i = 0; i < 3; ++i) gravity_lp_[i] = first ? f[i] : gravity_lp_[i] + 0.01 * (f[i] - gravity_lp_[i]);
  // Gyro bias from still periods (|f| ≈ g and small rate for ≥ 1 s): the study's eq. 2.7 online.
  const bool still = std::abs(norm(f) - gravity_mps2) < 0.3 && norm(w) < 0.1;
  if (still) {
    for (int i = 0; i < 3; ++i) still_sum_[i] += w[i];
    if (++still_count_ >= 100) {
      for (int i = 0; i < 3; ++i) gyro_bias_[i] = still_sum_[i] / still_count_;
      still_sum_ = {0, 0, 0};
      still_count_ = 0;
    }
  } else {
    still_sum_ = {0, 0, 0};
    still_count_ = 0;
  }
  // Mean rotation rate over the window: in a curve it is the yaw rate about the vertical,
  // whatever the mounting and lean, so |ω̄| · R_line is the station rate.
  std::array<double, 3> wc{w[0] - gyro_bias_[0], w[1] - gyro_bias_[1], w[2] - gyro_bias_[2]};
  for (int i = 0; i < 3; ++i) {
    rate_sum_[i] += wc[i] - (rate_count_ == rate_window ? rate_ring_[rate_pos_][i] : 0.0);
  }
  rate_ring_[rate_pos_] = wc;
  rate_pos_ = (rate_pos_ + 1) % rate_window;
  rate_count_ = std::min(rate_count_ + 1, rate_window);
  if (++since_rate_fix_ >= 10 && rate_count_ == rate_window) {  // 10 Hz speed fixes
    since_rate_fix_ = 0;
    std::array<double, 3> mean{rate_sum_[0] / rate_window, rate_sum_[1] / rate_window, rate_sum_[2] / rate_window};
    const double up_dot = mean[0] * gravity_lp_[0] + mean[1] * gravity_lp_[1] + mean[2] * gravity_lp_[2];
    const double signed_rate = up_dot >= 0 ? norm(mean) : -norm(mean);
    insert({t_us, false, signed_rate, 0.0});
  }
  filter_.predict_to(t_us);
}

bool skater_pipeline::apply(const input& in) {
  if (in.is_passing) {
    if (!filter_.initialized()) {
      filter_.init(in.t_us, in.value);
      return true;
    }
    return filter_.fuse_passing(in.t_us, in.value, in.sigma);
  }
  if (!filter_.initialized()) return false;
  filter_.predict_to(in.t_us);
  // Only in a curve (8 m clear of its ends, where the rate ramps) does yaw rate mean speed.
  if (!track_->in_curve(filter_.distance_m(), 8.0) || in.value <= 0) return false;
  const double v = in.value * track_->line_radius_m();
  filter_.fuse_speed(in.t_us, v, 0.4 + 0.05 * v);
  last_speed_fix_us_ = std::max(last_speed_fix_us_.value_or(in.t_us), in.t_us);
  return true;
}

bool skater_pipeline::insert(const input& in) {
  // Where the input belongs in time; the state before it is restored and the rest replayed.
  auto pos = std::upper_bound(inputs_.begin(), inputs_.end(), in.t_us, [](std::int64_t t, const input& x) { return t < x.t_us; });
  const auto index = static_cast<std::size_t>(pos - inputs_.begin());
  const std::int64_t resume_us = filter_.time_us();
  // Rewind whenever the filter is already past the input: it may sit between stored inputs
  // (predicted forward by IMU samples) even when the input goes at the end of the list.
  if (index < inputs_.size() || resume_us > in.t_us)
    filter_ = index == 0 ? fusion::track_filter(*track_) : after_[index - 1];
  inputs_.insert(pos, in);
  after_.erase(after_.begin() + static_cast<std::ptrdiff_t>(index), after_.end());
  bool used = false;
  for (std::size_t i = index; i < inputs_.size(); ++i) {
    const bool ok = apply(inputs_[i]);
    if (i == index) used = ok;
    after_.push_back(filter_);
  }
  filter_.predict_to(resume_us);  // back to where the IMU had brought it
  const std::int64_t newest = inputs_.back().t_us;
  while (inputs_.size() > 1 && inputs_.front().t_us < newest - history_us) {
    inputs_.pop_front();
    after_.pop_front();
  }
  return used;
}

skater_pipeline::passing_result skater_pipeline::add_passing(std::int64_t t_us, double s_m, double sigma_m) {
  // Older than the history: the states it should have changed are gone (counted by the caller).
  if (filter_.initialized() && !inputs_.empty() && t_us < inputs_.front().t_us) return passing_result::too_old;
  const bool was_initialised = filter_.initialized();
  const bool used = insert({t_us, true, s_m, sigma_m});
  last_passing_us_ = std::max(last_passing_us_.value_or(t_us), t_us);
  if (!was_initialised) return passing_result::initialised;
  return used ? passing_result::accepted : passing_result::gated;
}

skater_state skater_pipeline::state_at(std::int64_t t_us) const {
  fusion::track_filter f = filter_;
  f.predict_to(t_us);
  return {std::max(t_us, f.time_us()), f.distance_m(), f.speed_mps(), f.sigma_pos_m(), f.sigma_speed_mps()};
}

}  // namespace rinknav::core
