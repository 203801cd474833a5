#include "server/fusion/still_detector.hpp"

#include <cmath>

#include "protocol/units.hpp"

namespace rinknav::fusion {

bool still_detector::add(std::int64_t t_us, const Eigen::Vector3d& f, const Eigen::Vector3d& w) {
  if (previous_f_) {  // (w's comes with it)
    const double gain = changes_seen_ ? params_.vibration_gain : 1.0;
    vibration_mps2_ += gain * ((f - *previous_f_).norm() - vibration_mps2_);
    gyro_vibration_rad_s_ += gain * ((w - *previous_w_).norm() - gyro_vibration_rad_s_);
    changes_seen_ = true;
  }
  previous_f_ = f;
  previous_w_ = w;
  if (still_now(f, w)) {
    if (!still_since_us_) {
      still_since_us_ = t_us;
      run_f_sum_mps2_.setZero();
      run_samples_ = 0;
    }
    run_f_sum_mps2_ += f;
    ++run_samples_;
    return false;
  }
  const bool rest_ended = resting(t_us);
  still_since_us_.reset();
  return rest_ended;
}

bool still_detector::still_now(const Eigen::Vector3d& f, const Eigen::Vector3d& w) const {
  const bool quiet = std::abs(f.norm() - standard_gravity_mps2) < params_.max_gravity_error_mps2 &&
                     w.norm() < params_.max_rate_rad_s && vibration_mps2_ < params_.max_vibration_mps2 &&
                     gyro_vibration_rad_s_ < params_.max_gyro_vibration_rad_s;
  if (!quiet || !still_since_us_) return quiet;  // (a run has its first sample)
  return (f - run_f_sum_mps2_ / static_cast<double>(run_samples_)).norm() < params_.max_force_change_mps2;
}

namespace {

/// Per axis of f and w over [first, end): mean and variance.
struct half_stats {
  Eigen::Matrix<double, 6, 1> mean = Eigen::Matrix<double, 6, 1>::Zero(), var = Eigen::Matrix<double, 6, 1>::Zero();
  double n = 0;
};

half_stats stats(const imu_history& h, std::uint64_t first, std::uint64_t end) {
  half_stats s;
  Eigen::Matrix<double, 6, 1> sum_sq = Eigen::Matrix<double, 6, 1>::Zero();
  for (std::uint64_t i = first; i < end; ++i) {
    Eigen::Matrix<double, 6, 1> x;
    x << h.at(i).f, h.at(i).w;
    s.mean += x;
    sum_sq += x.cwiseProduct(x);
    ++s.n;
  }
  if (s.n == 0) return s;
  s.mean /= s.n;
  s.var = (sum_sq / s.n - s.mean.cwiseProduct(s.mean)).cwiseMax(0.0);
  return s;
}

}  // namespace

std::optional<rest_means> rest_window(const imu_history& h, std::uint64_t seq, const still_params& p) {
  if (p.fix_lag_us > 0) {
    const auto last = h.at_or_before(seq, h.at(seq).t_us - p.fix_lag_us);
    if (!last) return std::nullopt;
    seq = *last;
  }
  const std::uint64_t first = h.window_back(seq, p.rest_us);
  const std::uint64_t end = seq + 1, n = end - first;
  if (n < 2 || static_cast<std::int64_t>(n) < p.min_samples) return std::nullopt;  // two halves at least
  const std::uint64_t middle = first + n / 2;
  const half_stats a = stats(h, first, middle), b = stats(h, middle, end);
  for (int i = 0; i < 6; ++i) {
    const double standard_error = std::sqrt(a.var(i) / a.n + b.var(i) / b.n);
    const double floor = i < 3 ? p.halves_floor_mps2 : p.halves_floor_rad_s;
    if (std::abs(a.mean(i) - b.mean(i)) > std::max(p.halves_sigmas * standard_error, floor)) return std::nullopt;
  }
  const Eigen::Matrix<double, 6, 1> mean = (a.mean * a.n + b.mean * b.n) / static_cast<double>(n);
  return rest_means{mean.head<3>(), mean.tail<3>()};
}

}  // namespace rinknav::fusion
