#pragma once
/// One skater's filter pipeline: the loops-only track filter (always, for skaters without a
/// phone and as the fallback), and for a skater with a phone the error-state EKF with what
/// feeds it: the alignment that learns the mounting from the data (gravity at rest and the
/// direction of the first pushes, or for a phone that joins a moving skater the mean rate and
/// force in a curve, placed by the curve's start or end seen in the gyro), still detection,
/// stroke-cycle means, the stroke rate, and a bounded history so that late passings are
/// applied at their own time (rewind to the last snapshot before them, replay the samples:
/// PX4's delayed horizon, robot_localization's smooth_lagged_data).
#include <array>
#include <cstdint>
#include <deque>
#include <optional>
#include <utility>

#include <Eigen/Dense>
#include <Eigen/Geometry>

#include "config/config.hpp"
#include "server/fusion/skater_ekf.hpp"
#include "server/fusion/track_filter.hpp"

namespace rinknav::core {

struct skater_state {
  std::int64_t t_us = 0;
  double station_m = 0;  ///< unwrapped along the measurement line
  double lateral_m = 0;  ///< outward from the measurement line
  double path_m = 0;     ///< along the skater's own path (plus the station at the start)
  double speed_mps = 0;  ///< along the skater's path
  double sigma_pos_m = 0;
  double sigma_speed_mps = 0;
  bool imu = false;      ///< from the EKF (else the loops-only filter)
};

class skater_pipeline {
 public:
  /// Passings arrive up to 1.5 s late: the loops filter keeps 5 s, the EKF 10 s of samples
  /// (a joining phone that first sees a curve's end starts its EKF early in that curve).
  static constexpr std::int64_t history_us = 5'000'000;
  static constexpr std::int64_t imu_history_us = 10'000'000;

  skater_pipeline(const fusion::track& t, std::optional<config::imu_calibration> cal,
                  config::carrier carrier = config::carrier::skater, fusion::ekf_params p = {});

  /// One IMU sample at server time t (specific force m/s², rate rad/s, device frame).
  void add_imu(std::int64_t t_us, const std::array<double, 3>& f_mps2, const std::array<double, 3>& w_rad_s);

  enum class passing_result { accepted, initialised, gated, too_old };
  passing_result add_passing(std::int64_t t_us, double s_m, double sigma_m);

  bool has_state() const noexcept { return loops_.initialized() || ekf_.initialized(); }
  bool imu_active() const noexcept { return ekf_.initialized(); }
  /// The state predicted to time t (≥ the filter time), without changing the filters.
  skater_state state_at(std::int64_t t_us) const;
  std::optional<std::int64_t> last_imu_us() const noexcept { return last_imu_us_; }
  std::optional<std::int64_t> last_passing_us() const noexcept { return last_passing_us_; }
  std::optional<double> stroke_rate_hz() const noexcept { return stroke_rate_hz_; }
  const fusion::skater_ekf& ekf() const noexcept { return ekf_; }
  /// Times the EKF disagreed with the loops and restarted from them (a metric).
  std::uint64_t ekf_restarts() const noexcept { return ekf_restarts_; }
  /// Curve starts and ends found in the yaw rate and fused as lines (a metric).
  std::uint64_t curve_landmarks() const noexcept { return curve_landmarks_; }

 private:
  struct imu_entry {
    std::int64_t t_us;
    Eigen::Vector3d f, w;                 ///< calibrated, device frame
    Eigen::Vector3d level_accel{0, 0, 0}; ///< before the EKF: acceleration in the levelled frame
    fusion::sample_view view{};           ///< after: the sample in the track frame of its time
    double station_m = 0;                 ///< EKF station after the sample (before: push distance)
    bool after_init = false;
    bool still_fix = false;               ///< the second up to here was still (decided on raw data)
  };
  struct passing_input {
    std::int64_t t_us;
    double s_m, sigma_m;
    bool used = false;      ///< outcome of its last application in the EKF
    bool landmark = false;  ///< a curve's start or end seen in the yaw rate, not a loop
  };
  struct snapshot {
    std::uint64_t seq;  ///< taken after the entry with this sequence number
    fusion::skater_ekf ekf;
    int gated_in_row;
  };

  // Loops-only filter (passings only), with its own rewind history.
  bool loops_insert(const passing_input& in);
  // EKF steps.
  void ekf_step(imu_entry& e, std::uint64_t seq, std::int64_t prev_t_us);
  void ekf_passing(passing_input& p);
  void stroke_cycle_fix(std::uint64_t seq);
  fusion::window_speed window_speed_terms(std::uint64_t first, std::uint64_t last);
  void still_fix(std::uint64_t seq);
  void pre_align(imu_entry& e, double dt, std::uint64_t seq);
  void try_init(std::int64_t t_us);
  void init_moving(const fusion::track_filter& lf);
  /// Starts the EKF at the sample at_seq (the newest if none) and replays the samples since.
  void start_ekf(const fusion::skater_ekf::start& st, std::optional<std::uint64_t> at_seq = std::nullopt);
  void update_stroke_rate();
  void guard_against_divergence(std::int64_t t_us);
  passing_result ekf_insert(const passing_input& in);
  void insert_passing(const passing_input& in);  ///< into passings_, in time order
  void replay_after(std::uint64_t seq);          ///< the EKF through the samples after seq
  struct turn_event {
    std::int64_t t_us;  ///< when the curve began or ended
    bool entry;         ///< began (else ended)
  };
  /// The yaw rate's mean over a stroke cycle stepping at a curve's start or end (every 10th sample).
  std::optional<turn_event> detect_turn(std::uint64_t seq);
  void detect_curve_landmarks(std::uint64_t seq);
  imu_entry& entry(std::uint64_t seq) { return imu_[static_cast<std::size_t>(seq - first_seq_)]; }

  const fusion::track* track_;
  std::optional<config::imu_calibration> calibration_;
  config::carrier carrier_;
  std::optional<Eigen::Vector3d> level_up_dev_;  ///< a box's up in the device frame, from its first start
  fusion::track_filter loops_;
  std::deque<passing_input> loops_inputs_;
  std::deque<fusion::track_filter> loops_after_;

  fusion::skater_ekf ekf_;
  std::deque<imu_entry> imu_;           ///< last imu_history_us of samples
  std::uint64_t first_seq_ = 0;         ///< sequence number of imu_.front()
  std::deque<snapshot> snapshots_;      ///< 10 Hz, within the sample history
  std::deque<passing_input> passings_;  ///< within the sample history, time-ordered
  int gated_in_row_ = 0;
  std::optional<std::int64_t> last_imu_us_, last_passing_us_;
  double path_offset_m_ = 0;            ///< loops-filter distance when the EKF started

  // Still detection (sequential in sample time; not rewound).
  std::optional<std::int64_t> still_since_us_;  ///< first sample of the current still run
  bool still_long(std::int64_t t_us) const noexcept { return still_since_us_ && t_us - *still_since_us_ >= 1'000'000; }
  /// A window of whole stroke cycles (the means of a moving skater), at most 2.5 s.
  std::int64_t whole_strokes_us() const;
  /// Index in imu_ of the oldest sample within span of the newest.
  std::size_t first_within(std::int64_t span_us) const;
  double vibration_mps2_ = 1.0;  ///< running mean of the sample-to-sample change of f
  // Pre-alignment before the EKF starts: attitude in a levelled frame of arbitrary yaw.
  Eigen::Quaterniond q_level_ = Eigen::Quaterniond::Identity();
  bool levelled_ = false;
  Eigen::Vector3d gyro_bias_ = Eigen::Vector3d::Zero();
  bool gyro_bias_from_rest_ = false;
  std::optional<double> forward_yaw_rad_;  ///< the direction of travel in the levelled frame, now
  /// The phone's heading in the levelled frame (integrated), and twice low-passed.
  double heading_rad_ = 0, heading_lp1_rad_ = 0, heading_lp2_rad_ = 0;
  std::optional<double> push_speed_mps_;   ///< speed integrated since a standing start
  double push_distance_m_ = 0;             ///< distance integrated since a standing start
  std::optional<passing_input> latest_passing_;
  std::optional<std::int64_t> push_start_us_;  ///< when the current start began
  bool push_done_ = false;                     ///< its first second is over
  Eigen::Vector3d push_dv_ = Eigen::Vector3d::Zero();
  std::optional<double> stroke_rate_hz_;
  std::optional<std::int64_t> stroke_rate_updated_us_;
  std::uint64_t seq_ = 0;  ///< next sample's sequence number
  std::uint64_t ekf_restarts_ = 0;
  std::optional<std::int64_t> ekf_standing_since_us_;  ///< the EKF's speed under 1 m/s, the phone moving
  std::uint64_t curve_landmarks_ = 0;
  std::optional<bool> turning_;
  std::optional<std::int64_t> turning_since_us_;  ///< when turning_ last changed
  std::optional<double> prev_turn_ratio_;
  // Before the EKF: the current curve's start, if seen; the last curve's end and its start.
  std::optional<std::int64_t> curve_entry_us_, curve_exit_us_, last_entry_us_;
  double turn_rate_rad_s_ = 0;                  ///< the turn detector's last mean rate
  std::optional<std::int64_t> last_tick_us_;    ///< its last 10 Hz tick
  /// Before the EKF: (time, metres) the gyro's station rate in curves adds to the loops',
  /// all after the latest passing, and their sum.
  std::deque<std::pair<std::int64_t, double>> gyro_station_steps_;
  double gyro_station_m_ = 0;
  void add_gyro_station_step(std::int64_t t_us, double m);
  void drop_gyro_station_steps(std::int64_t before_us);
};

}  // namespace rinknav::core
