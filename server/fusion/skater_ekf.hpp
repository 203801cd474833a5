#pragma once
/// The per-skater estimator: one error-state EKF over the motion along the track and the
/// phone's attitude and sensor biases, so that every passing and every curve also corrects
/// the tilt and the biases (a separate attitude filter feeding a speed integrator drifts:
/// 1° of tilt is 0.17 m/s² of false acceleration).
///
/// Nominal state: station s along the measurement line (unwrapped), path speed v, lateral
/// offset l outward from the measurement line, attitude q (world ← phone, a quaternion; no
/// Euler angles anywhere), gyro bias b_g, accelerometer bias b_a, and the distance d along
/// the skater's own path. Error state (13): [δs δv δl δθ(3) δb_g(3) δb_a(3) δd], attitude
/// error global: R_true = Exp(δθ)·R̂ (PX4 EKF2, Solà's "Quaternion kinematics for the
/// error-state Kalman filter" §7). Nothing measures d; it is a state so that a lane found
/// later corrects the path already skated on the wrong one (its error is the speed's, which
/// in a curve is the lane's).
///
/// Measurements: a passing (the loop is a line across the track at station s_loop), the
/// means over one stroke cycle of the world-frame rate and specific force (curve: yaw rate
/// v/(R+l) and centripetal v²/(R+l) toward the centre; straight: zero, and the along-track
/// acceleration zero too: the skater holds her pace), still periods (zero
/// speed, rate = bias, force = gravity) and, for a phone on a box, the box's level tilt.
/// Driven only by the times it is given; a plain copyable value, so the pipeline snapshots it
/// for rewind and replay.
#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <optional>

#include "protocol/units.hpp"
#include "server/fusion/params.hpp"
#include "server/fusion/track.hpp"

namespace rinknav::fusion {

/// What the EKF fuses, each with its gate's results counted (ECL's innovation-test status).
enum class measurement : std::uint8_t {
  passing,         ///< a loop
  landmark,        ///< a curve's start or end seen in the yaw rate
  curve_rate,      ///< stroke-cycle mean yaw rate in a curve (not gated)
  straight_rate,   ///< … on a straight
  curve_force,     ///< stroke-cycle mean cross-track force in a curve (not gated)
  straight_force,  ///< … on a straight
  straight_along,  ///< stroke-cycle mean along-track acceleration on a straight
  vertical_force,  ///< stroke-cycle mean vertical force
  still,           ///< a still second (not gated)
  level,           ///< a box's level tilt
  turn_speed,      ///< the speed a turn shows (accepted: within its band; rejected: moved to it)
};
inline constexpr std::array<const char*, 11> measurement_names{
    "passing",        "landmark",       "curve_rate", "straight_rate", "curve_force", "straight_force",
    "straight_along", "vertical_force", "still",      "level",         "turn_speed"};

/// Per measurement kind: fused, and refused by its innovation gate (a passing fused anyway
/// after a run of refusals, or a landmark fused softly, counts as refused: the gate said no).
struct gate_counts {
  std::array<std::uint64_t, measurement_names.size()> accepted{}, rejected{};
  void count(measurement m, bool passed) noexcept { ++(passed ? accepted : rejected)[static_cast<std::size_t>(m)]; }
};

/// The speed over a stroke window, from its along-track accelerations.
struct window_speed {
  /// The current speed less the window's mean, from the stroke swing alone: the accelerations
  /// less their mean, integrated (a tilt error adds a constant, which drops out).
  double swing_now_mps = 0;
  double mean_along_mps2 = 0;  ///< mean along-track acceleration
  /// How far the window's samples lie behind its last, on average: a real speed-up or
  /// slow-down leaves the window's mean that far behind.
  double lag_s = 0;
};

/// One sample as the filter saw it, in the track frame (for the stroke-cycle means).
struct sample_view {
  double along_mps2 = 0, cross_mps2 = 0, vertical_mps2 = 0, yaw_rate_rad_s = 0;
  Eigen::Vector3d along_th = Eigen::Vector3d::Zero();
  Eigen::Vector3d cross_th = Eigen::Vector3d::Zero(), cross_ba = Eigen::Vector3d::Zero();
  Eigen::Vector3d vertical_th = Eigen::Vector3d::Zero(), vertical_ba = Eigen::Vector3d::Zero();
  Eigen::Vector3d tangent_dev = Eigen::Vector3d::Zero();
};

/// Means over the last stroke cycle of what each sample showed in the track frame of its own
/// time (the heading turns ~40° in a curve during one cycle, so world-frame means would lose
/// the centripetal force), with the Jacobian rows averaged the same way.
struct stroke_means {
  double cross_mps2 = 0;                               ///< toward the curve centre (left of the skating direction)
  double vertical_mps2 = 0;                            ///< up, gravity removed
  double yaw_rate_rad_s = 0;                           ///< about the vertical, gyro bias removed
  Eigen::Vector3d along_th = Eigen::Vector3d::Zero();  ///< the along-track acceleration's tilt row
  Eigen::Vector3d cross_th = Eigen::Vector3d::Zero(), cross_ba = Eigen::Vector3d::Zero();
  Eigen::Vector3d vertical_th = Eigen::Vector3d::Zero(), vertical_ba = Eigen::Vector3d::Zero();
  Eigen::Vector3d tangent_dev = Eigen::Vector3d::Zero();  ///< the track tangent in the device frame
  double station_start_m = 0;                             ///< station at the window start
  window_speed speed;                                     ///< the window's mean speed against the current one

  /// Sums a sample's view into the means (then `scale` by 1/n). Inline: a window sums up to
  /// 250 samples ten times a second a skater, and a call each kept the sums in memory.
  void add(const sample_view& v) {
    cross_mps2 += v.cross_mps2;
    vertical_mps2 += v.vertical_mps2;
    yaw_rate_rad_s += v.yaw_rate_rad_s;
    along_th += v.along_th;
    cross_th += v.cross_th;
    cross_ba += v.cross_ba;
    vertical_th += v.vertical_th;
    vertical_ba += v.vertical_ba;
    tangent_dev += v.tangent_dev;
  }
  void scale(double k);
};

class skater_ekf {
 public:
  static constexpr int N = 13;
  static constexpr int S = 0, V = 1, L = 2, TH = 3, BG = 6, BA = 9, D = 12;
  using vec = Eigen::Matrix<double, N, 1>;
  using mat = Eigen::Matrix<double, N, N>;
  /// F·P·Fᵀ for the transition predict() builds (identity but for its few moved rows).
  static mat propagate_covariance(const mat& F, const mat& P);

  struct start {
    std::int64_t t_us = 0;
    double s_m = 0, sigma_s_m = 1;
    double v_mps = 0, sigma_v_mps = 1;
    double l_m = 1.0, sigma_l_m = 1.5;
    Eigen::Quaterniond q_world_phone = Eigen::Quaterniond::Identity();
    double sigma_tilt_rad = 0.03, sigma_yaw_rad = 0.15;
    Eigen::Vector3d gyro_bias = Eigen::Vector3d::Zero();
    double sigma_gyro_bias = 0.01;
    double sigma_acc_bias = 0.25;
    /// A level carrier levelled at rest: its up in the device frame (the rest's mean force),
    /// which holds the accelerometer's bias across it, so that part of the bias is within
    /// sigma_acc_bias_level (along the up, sigma_acc_bias still).
    std::optional<Eigen::Vector3d> level_up_dev{};
    double sigma_acc_bias_level = 0.01;
    /// Under way at her pace (a phone joining a moving skater), not a standing start: her
    /// straights' pace holds from the first, before a curve has shown the direction of travel.
    bool under_way = false;
  };

  explicit skater_ekf(const track& t, ekf_params p = {}) : track_(&t), params_(p) {}
  void init(const start& st);
  bool initialized() const noexcept { return initialized_; }

  /// One IMU sample at t (device frame, calibrated): strapdown attitude, speed along the
  /// track from the along-track acceleration, station from the speed, covariance.
  void predict(std::int64_t t_us, const Eigen::Vector3d& f_mps2, const Eigen::Vector3d& w_rad_s);
  /// Beyond the passing gate: refuse, restart the station from the line (the filter lost
  /// the skater, not the loop), or fuse with a variance as large as the innovation.
  enum class outlier { refuse, restart, soften };
  /// "Crossed the line at station s_loop at time t_pass" (t_pass ≤ the filter time). False
  /// if the gate refused it.
  bool fuse_passing(std::int64_t t_pass_us, double s_loop_m, double sigma_m, outlier beyond_gate = outlier::refuse,
                    measurement kind = measurement::passing);
  /// Stroke-cycle means: the track model predicts the mean of what strokes swing.
  void fuse_stroke_means(const stroke_means& m);
  /// A still period: zero speed; the device-frame means are the gyro bias and gravity.
  /// False if the zero speed was refused by its gate (then nothing is fused).
  bool fuse_still(const Eigen::Vector3d& mean_f_device, const Eigen::Vector3d& mean_w_device);
  /// The phone rides a carrier that stays level on the ice (a pushed box): its up in the
  /// device frame is still `up_dev`, within sigma_rad per tilt axis. False if the gate
  /// refused it: whatever carries the phone then is not level (a skater configured as a box).
  bool fuse_level(const Eigen::Vector3d& up_dev, double sigma_rad);
  /// The speed a turn shows (turn_speed_mps): a speed beyond turn_speed_band of it is moved to
  /// the band's edge (an inequality constraint, taken only where it binds: the turn's speed is
  /// a few per cent off the path's, which the curve's own model knows better). True if it bound.
  bool fuse_turn_speed(double turn_speed_mps);
  const track& on_track() const noexcept { return *track_; }

  std::int64_t time_us() const noexcept { return t_us_; }
  double station_m() const noexcept { return s_; }
  double speed_mps() const noexcept { return v_; }
  double lateral_m() const noexcept { return l_; }
  double path_m() const noexcept { return path_m_; }
  /// Station rate: the path speed mapped onto the measurement line.
  double station_rate_mps() const noexcept { return v_ * station_factor(); }
  const Eigen::Quaterniond& attitude() const noexcept { return q_; }
  const Eigen::Vector3d& gyro_bias() const noexcept { return bg_; }
  const Eigen::Vector3d& acc_bias() const noexcept { return ba_; }
  double sigma(int i) const noexcept { return std::sqrt(std::max(0.0, P_(i, i))); }
  /// Gate results since the filter was made (restarts keep them; a rewind takes them back
  /// with the state, and the replay counts again: they follow the estimate as it stands).
  const gate_counts& gates() const noexcept { return gates_; }
  /// The direction of travel in the device frame, once curves have shown it (the skater
  /// follows the tangent there): away from it, the heading moves the skater across the lanes.
  bool travel_axis_known() const noexcept { return travel_axis_windows_ >= params_.travel_axis_min_windows; }
  /// A sample in the track frame under the current estimate (for the pipeline's windows).
  sample_view view(const Eigen::Vector3d& f, const Eigen::Vector3d& w) const;
  static Eigen::Vector3d gravity() { return {0, 0, -standard_gravity_mps2}; }
  const ekf_params& params() const noexcept { return params_; }

 private:
  /// On a straight, heading across the lanes: clearly off the heading the straight began with.
  bool crossing_lanes(bool curve) const noexcept;
  /// A stroke window wholly on the segment the filter is on now, clear of its ends.
  bool window_on_one_segment(const stroke_means& m) const;
  /// On a straight, the heading against the one the straight began with (a lane change).
  void follow_heading_on_straight(const stroke_means& m, bool curve);
  /// The window's mean speed: the current one less the stroke swing and any real trend.
  double window_mean_speed(const stroke_means& m) const;
  /// The window's mean acceleration is beyond what the tilt's uncertainty could put there.
  bool real_trend(const stroke_means& m) const;
  /// On a straight, the window's mean along-track acceleration against holding the pace.
  void fuse_straight_along(const stroke_means& m);
  /// The window's mean yaw rate and cross-track force against the track model.
  void fuse_turn(const stroke_means& m, bool curve, double v_mean);
  double station_factor() const noexcept;  ///< here: R/(R+l) in curves, 1 on straights
  double station_factor(bool curve) const noexcept;
  /// The station path_m back along the skater's path from the current one (lateral held).
  double station_back(double path_m) const noexcept;
  /// Scalar update with innovation y, Jacobian row h and variance r; with gate_sigma > 0 an
  /// innovation beyond that many σ is refused (returns false). With a kind, the gate's
  /// result is counted.
  bool update(double y, const Eigen::Matrix<double, 1, N>& h, double r, double gate_sigma = 0,
              std::optional<measurement> kind = std::nullopt);
  void inject(const vec& dx);
  /// The phone's turn (world frame) as the skater goes from one station to another without
  /// a gyro sample: the track's heading and a curve's lean at the current speed.
  Eigen::Quaterniond turn_along_track(double from_s_m, double to_s_m) const;
  /// Over T seconds, of which `coast` without an accelerometer sample.
  void add_process_noise(double T, double coast, bool curve);

  const track* track_;
  ekf_params params_;
  gate_counts gates_;
  Eigen::Vector3d travel_axis_dev_ = Eigen::Vector3d::Zero();
  int travel_axis_windows_ = 0;
  bool curve_behind_ = false;  ///< it has run out of a curve since it started
  bool under_way_ = false;     ///< started under way (start::under_way)
  /// Heading of the direction of travel against the one the straight began with (left
  /// positive), rad: the mean over the last stroke cycle on a straight (the body's yaw sways
  /// ±3–4° every second stroke; a whole cycle's mean has none of it).
  double heading_deviation_rad_ = 0;
  /// The heading the straight began with (its first cycle's, against the tangent).
  struct straight_reference {
    double heading_rad;
    double yaw_variance_rad2;  ///< the yaw's then: what it wanders after is the growth
  };
  std::optional<straight_reference> straight_reference_;
  bool initialized_ = false;
  std::int64_t t_us_ = 0;
  double s_ = 0;                                           ///< station, m (unwrapped)
  double v_ = 0;                                           ///< path speed, m/s
  double l_ = 1.0;                                         ///< lateral offset outward, m
  double path_m_ = 0;                                      ///< distance along the skater's path since the start
  Eigen::Quaterniond q_ = Eigen::Quaterniond::Identity();  ///< world ← phone
  Eigen::Vector3d bg_ = Eigen::Vector3d::Zero();           ///< gyro bias, rad/s
  Eigen::Vector3d ba_ = Eigen::Vector3d::Zero();           ///< accelerometer bias, m/s²
  mat P_ = mat::Identity();
};

}  // namespace rinknav::fusion
