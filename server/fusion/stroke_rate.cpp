#include "server/fusion/stroke_rate.hpp"

#include <algorithm>
#include <array>
#include <cmath>

#include <Eigen/Eigenvalues>

namespace rinknav::fusion {

namespace {
constexpr std::size_t grid_n = stroke_rate::grid_n;
constexpr std::size_t max_lag = stroke_rate::max_lag;
constexpr std::size_t min_lag = 17;
constexpr std::int64_t grid_step_us = 20'000;
constexpr double grid_hz = 50.0;
constexpr std::size_t trend_half = 25;
}  // namespace

void stroke_rate::add_sample(std::int64_t t_us, const imu_history& h, std::optional<double> ekf_speed_mps) {
  if (updated_us_ && t_us - *updated_us_ < params_.update_us) return;
  updated_us_ = t_us;
  rate_hz_ = estimate(h, ekf_speed_mps);
}

double stroke_rate::cycle_s() const noexcept {
  return rate_hz_ ? std::clamp(2.0 / *rate_hz_, params_.min_cycle_s, params_.max_cycle_s) : params_.default_cycle_s;
}

std::int64_t stroke_rate::whole_strokes_us() const noexcept {
  // A stroke swings the force by ±2 m/s² (and the body's sway repeats every second stroke):
  // over one second the mean is off by up to 0.5 m/s², 3° of tilt. Over whole sway cycles it
  // is the mean motion.
  if (!rate_hz_) return params_.whole_strokes_default_us;
  const double cycle_s = 2.0 / *rate_hz_;
  const double cycles = std::max(1.0, std::floor(params_.whole_strokes_max_s / cycle_s));
  return static_cast<std::int64_t>(std::min(params_.whole_strokes_max_s, cycles * cycle_s) * 1e6);
}

std::optional<double> stroke_rate::estimate(const imu_history& h, std::optional<double> ekf_speed_mps) const {
  constexpr std::size_t n = grid_n;
  const std::int64_t newest_us = h.newest().t_us;
  if (h.size() < 2 || h.oldest().t_us > newest_us - static_cast<std::int64_t>(n - 1) * grid_step_us)
    return std::nullopt;
  if (ekf_speed_mps && *ekf_speed_mps < params_.min_speed_mps) return std::nullopt;
  // After the EKF starts: the along-track force. Before, the device-frame force as a vector,
  // with the mean over the second around each sample taken off (entering and leaving a curve
  // turns it by 6 m/s²), and at each lag the direction that repeats best (a generalised
  // eigenproblem): the lateral zig-zag of the strokes repeats every second stroke, and in a
  // sum over the axes it cancels the along-track swing.
  std::array<const imu_entry*, n> at{};
  for (std::uint64_t k = h.newest_seq(), i = n; i-- > 0;) {  // the sample at or before each step
    const std::int64_t t_us = newest_us - static_cast<std::int64_t>(n - i) * grid_step_us + grid_step_us / 2;
    k = h.at_or_before(k, t_us).value_or(h.first_seq());
    at[i] = &h.at(k);
  }
  std::array<double, max_lag + 2> r{};
  if (at[0]->after_init) {
    if (!along_track_correlation(at, r)) return std::nullopt;
    return best_lag_rate(r);
  }
  std::array<Eigen::Vector3d, n> x{};
  for (std::size_t i = 0; i < n; ++i) x[i] = at[i]->f;
  std::array<Eigen::Vector3d, n> trend{};
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t a = i >= trend_half ? i - trend_half : 0, b = std::min(n, i + trend_half + 1);
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    for (std::size_t j = a; j < b; ++j) sum += x[j];
    trend[i] = sum / static_cast<double>(b - a);
  }
  for (std::size_t i = 0; i < n; ++i) x[i] -= trend[i];
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& v : x) mean += v;
  mean /= n;
  Eigen::Matrix3d c0 = Eigen::Matrix3d::Zero();
  for (auto& v : x) {
    v -= mean;
    c0 += v * v.transpose();
  }
  const double var = c0.trace();
  if (var < n * (params_.min_rms_mps2 * params_.min_rms_mps2)) return std::nullopt;  // no strokes
  c0 += Eigen::Matrix3d::Identity() * (1e-3 * var);  // a direction without motion stays defined
  for (std::size_t lag = min_lag; lag < max_lag; ++lag) {
    Eigen::Matrix3d c = Eigen::Matrix3d::Zero();
    for (std::size_t i = lag; i < n; ++i) c += x[i] * x[i - lag].transpose();
    c = 0.5 * (c + c.transpose()) * (static_cast<double>(n) / static_cast<double>(n - lag));
    Eigen::GeneralizedSelfAdjointEigenSolver<Eigen::Matrix3d> solver(c, c0, Eigen::EigenvaluesOnly);
    r[lag] = solver.eigenvalues().maxCoeff();
  }
  return best_lag_rate(r);
}

bool stroke_rate::along_track_correlation(const std::array<const imu_entry*, grid_n>& at,
                                          std::array<double, max_lag + 2>& r) const {
  // One axis: the autocorrelation of a scalar, the same sums in the same order as the 3×3
  // products' one non-zero element, at a ninth of the work (the common case: the EKF runs).
  constexpr std::size_t n = grid_n;
  std::array<double, n> x{};
  for (std::size_t i = 0; i < n; ++i) x[i] = at[i]->view.along_mps2;
  double mean = 0;
  for (const double v : x) mean += v;
  mean /= n;
  double c0 = 0;
  for (double& v : x) {
    v -= mean;
    c0 += v * v;
  }
  const double var = c0;
  if (var < n * (params_.min_rms_mps2 * params_.min_rms_mps2)) return false;  // no strokes
  c0 += 1e-3 * var;
  for (std::size_t lag = min_lag; lag < max_lag; ++lag) {
    double c = 0;
    for (std::size_t i = lag; i < n; ++i) c += x[i] * x[i - lag];
    c = 0.5 * (c + c) * (static_cast<double>(n) / static_cast<double>(n - lag));
    r[lag] = c / c0;
  }
  return true;
}

std::optional<double> stroke_rate::best_lag_rate(const std::array<double, max_lag + 2>& r) const {
  std::size_t best = 0;
  for (std::size_t lag = min_lag + 1; lag < max_lag - 1; ++lag)
    if (r[lag] > r[lag - 1] && r[lag] >= r[lag + 1] && (best == 0 || r[lag] > r[best])) best = lag;
  if (best == 0 || r[best] < params_.min_correlation) return std::nullopt;
  const double denom = r[best - 1] - 2 * r[best] + r[best + 1];
  const double shift = denom < 0 ? 0.5 * (r[best - 1] - r[best + 1]) / denom : 0.0;
  return grid_hz / (static_cast<double>(best) + std::clamp(shift, -0.5, 0.5));
}

}  // namespace rinknav::fusion
