#include "server/fusion/track_filter.hpp"

#include <cmath>

namespace rinknav::fusion {

void track_filter::init(std::int64_t t_us, double s_m) noexcept {
  initialized_ = true;
  t_us_ = t_us;
  x_ << s_m, 0.0;
  last_passing_m_ = s_m;
  fused_passings_ = 1;
  P_ << params_.passing_sigma_m * params_.passing_sigma_m, 0, 0,
      params_.initial_speed_sigma_mps * params_.initial_speed_sigma_mps;
}

void track_filter::predict_to(std::int64_t t_us) noexcept {
  if (!initialized_ || t_us <= t_us_) return;
  const double dt = static_cast<double>(t_us - t_us_) / 1e6;
  Eigen::Matrix2d F;
  F << 1, dt, 0, 1;
  // Discrete white-acceleration noise: Q = q·[dt³/3 dt²/2; dt²/2 dt].
  const double q = params_.accel_noise_mps2 * params_.accel_noise_mps2;
  Eigen::Matrix2d Q;
  Q << dt * dt * dt / 3, dt * dt / 2, dt * dt / 2, dt;
  x_ = F * x_;
  P_ = F * P_ * F.transpose() + q * Q;
  t_us_ = t_us;
}

void track_filter::update(double innovation, const Eigen::RowVector2d& H, double r) noexcept {
  const double S = (H * P_ * H.transpose())(0, 0) + r;
  const Eigen::Vector2d K = P_ * H.transpose() / S;
  x_ += K * innovation;
  // Joseph form keeps P symmetric positive definite with tiny r.
  const Eigen::Matrix2d I_KH = Eigen::Matrix2d::Identity() - K * H;
  P_ = I_KH * P_ * I_KH.transpose() + K * r * K.transpose();
  if (x_(1) < 0) x_(1) = 0;  // skaters do not skate backwards
}

bool track_filter::fuse_passing(std::int64_t t_us, double s_m, double sigma_m) noexcept {
  predict_to(t_us);
  // A loop is at s modulo the lap: the nearest crossing of that line to the predicted state,
  // but never behind the last passing. After a standing start the speed is not known yet and
  // the prediction stands still: a loop 256 m ahead, 23 s later, is nearer half a lap back.
  double innovation = track_->circular_diff(s_m, track_->wrap(x_(0)));
  if (x_(0) + innovation < last_passing_m_ - 1.0) innovation += track_->lap_m();
  const Eigen::RowVector2d H(1, 0);
  const double r = sigma_m * sigma_m;
  const double S = P_(0, 0) + r;
  if (std::abs(innovation) > params_.gate_min_m && std::abs(innovation) > params_.gate_sigma * std::sqrt(S))
    return false;
  update(innovation, H, r);
  last_passing_m_ = std::max(last_passing_m_, x_(0));
  fused_passings_ = std::min(fused_passings_ + 1, 1000);
  return true;
}

}  // namespace rinknav::fusion
