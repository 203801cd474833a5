#pragma once
/// The loops-only filter: state = [distance along the measurement line d (m, unwrapped),
/// station rate v (m/s)], constant-velocity model with white acceleration noise. Loops are
/// lines across the track at a station (passings fuse d modulo the lap). The estimate for a
/// skater without a phone, and the EKF's fallback and check. Driven only by the times it is
/// given; copyable for rewind.
#include <Eigen/Dense>
#include <cstdint>

#include "server/fusion/params.hpp"
#include "server/fusion/track.hpp"

namespace rinknav::fusion {

class track_filter {
 public:
  track_filter(const track& t, track_filter_params p = {}) : track_(&t), params_(p) {}
  bool initialized() const noexcept { return initialized_; }
  /// Starts the state at a passing of a loop at station s.
  void init(std::int64_t t_us, double s_m) noexcept;
  /// Moves the state to time t (no-op for t before the state time).
  void predict_to(std::int64_t t_us) noexcept;
  /// Fuses "crossed the line at station s at time t". Returns false if gated out.
  bool fuse_passing(std::int64_t t_us, double s_m, double sigma_m) noexcept;

  std::int64_t time_us() const noexcept { return t_us_; }
  double distance_m() const noexcept { return x_(0); }
  double speed_mps() const noexcept { return x_(1); }
  double sigma_pos_m() const noexcept { return std::sqrt(std::max(0.0, P_(0, 0))); }
  double sigma_speed_mps() const noexcept { return std::sqrt(std::max(0.0, P_(1, 1))); }
  /// The passings it has fused (the first one included), counted up to 1000.
  int fused_passings() const noexcept { return fused_passings_; }
  /// Two passings fused: the speed is measured, not the first passing's prior.
  bool speed_measured() const noexcept { return fused_passings_ >= 2; }

 private:
  void update(double innovation, const Eigen::RowVector2d& H, double r) noexcept;
  const track* track_;
  track_filter_params params_;
  bool initialized_ = false;
  std::int64_t t_us_ = 0;
  Eigen::Vector2d x_ = Eigen::Vector2d::Zero();
  Eigen::Matrix2d P_ = Eigen::Matrix2d::Identity();
  double last_passing_m_ = 0;  ///< distance at the last fused passing: the next one is ahead
  int fused_passings_ = 0;
};

}  // namespace rinknav::fusion
