#pragma once
/// One skater's filter pipeline, the orchestrator over the estimator's parts ("what to fuse
/// when", as PX4's control.cpp): the loops-only filter (always: for skaters without a phone,
/// and as the EKF's fallback and check), and for a skater with a phone the EKF and what feeds
/// it. Each sample goes into the history and the still detector; before the EKF runs it
/// aligns the phone (a standing start, or a phone joining a moving skater in a curve) and,
/// in curves, corrects the loops' station by the gyro; once it runs, the delayed EKF steps,
/// curve boundaries become landmarks and the guard checks it against the loops.
#include <array>
#include <cstdint>
#include <optional>
#include <vector>

#include "config/config.hpp"
#include "server/fusion/consistency.hpp"
#include "server/fusion/delayed_ekf.hpp"
#include "server/fusion/delayed_loops.hpp"
#include "server/fusion/divergence_guard.hpp"
#include "server/fusion/imu_history.hpp"
#include "server/fusion/params.hpp"
#include "server/fusion/start_alignment.hpp"
#include "server/fusion/still_detector.hpp"
#include "server/fusion/stroke_rate.hpp"
#include "server/fusion/turn_detector.hpp"

namespace rinknav::fusion {

struct skater_state {
  std::int64_t t_us = 0;
  double station_m = 0;  ///< unwrapped along the measurement line
  double lateral_m = 0;  ///< outward from the measurement line
  double path_m = 0;     ///< along the skater's own path (plus the station at the start)
  double speed_mps = 0;  ///< along the skater's path
  double sigma_pos_m = 0;
  double sigma_speed_mps = 0;
  bool imu = false;  ///< from the EKF (else the loops-only filter)
};

/// What the pipeline has done, for /metrics.
struct pipeline_metrics {
  std::uint64_t ekf_restarts = 0;     ///< the EKF disagreed with the loops and restarted from them
  std::uint64_t curve_landmarks = 0;  ///< curve starts and ends found in the yaw rate and fused as lines
  gate_counts gates;                  ///< the EKF's gate results per measurement kind
  /// At the loops, before each was fused: how many were checked, and the EKF's and the loops'
  /// recent RMS errors.
  std::uint64_t checked_passings = 0;
  double ekf_rms_m = 0, loops_rms_m = 0;
};

class skater_pipeline {
 public:
  skater_pipeline(const track& t, std::optional<config::imu_calibration> cal,
                  config::carrier carrier = config::carrier::skater, const params& p = {});

  /// One IMU sample at server time t (specific force m/s², rate rad/s, device frame).
  void add_imu(std::int64_t t_us, const std::array<double, 3>& f_mps2, const std::array<double, 3>& w_rad_s);

  enum class passing_result { accepted, initialised, gated, too_old };
  passing_result add_passing(std::int64_t t_us, double s_m, double sigma_m);

  bool has_state() const noexcept { return loops_.initialized() || ekf_.initialized(); }
  bool imu_active() const noexcept { return ekf_.initialized(); }
  /// The slots of her sample history and of the EKF's snapshots: sized at the start for a
  /// 100 Hz phone, never grown by one (her memory stays what it was at the start).
  std::size_t history_slots() const noexcept { return history_.capacity(); }
  std::size_t snapshot_slots() const noexcept { return ekf_.snapshot_slots(); }
  /// The state predicted to time t (≥ the filter time), without changing the filters: the
  /// EKF's, moved toward the loops' by their share (prediction_monitor), or the loops'.
  skater_state state_at(std::int64_t t_us) const;
  std::optional<std::int64_t> last_imu_us() const noexcept { return last_imu_us_; }
  std::optional<std::int64_t> last_passing_us() const noexcept { return last_passing_us_; }
  std::optional<double> stroke_rate_hz() const noexcept { return stroke_rate_.rate_hz(); }
  const skater_ekf& ekf() const noexcept { return ekf_.ekf(); }
  /// How long a late passing may be: older than this, the loops' states it should have
  /// changed are gone.
  std::int64_t loops_history_us() const noexcept { return params_.history.loops_us; }
  pipeline_metrics metrics() const noexcept;

 private:
  /// Within the sensors' range and calibrated, or none (a corrupt value: the sample counts as lost).
  std::optional<std::pair<Eigen::Vector3d, Eigen::Vector3d>> calibrated(const std::array<double, 3>& f,
                                                                        const std::array<double, 3>& w) const;
  void before_ekf(imu_entry& e, std::uint64_t seq, std::int64_t prev_t_us);
  void try_start(std::int64_t t_us);
  /// In a curve, turn.gyro_station_inside_m or more from its ends.
  bool inside_curve(double s_m) const;
  void start_ekf(const skater_ekf::start& st, std::uint64_t seq);
  void add_curve_landmark(std::uint64_t seq);
  void guard(std::int64_t t_us);
  turn_detector::motion motion() const;
  track_filter loops_at(std::int64_t t_us) const;
  /// How long after the loops' speed at the latest passing would have her cross the next loop
  /// that has seen her (negative: before), with no passing there yet.
  double loops_late_s(std::int64_t t_us) const;
  /// Each estimator's prediction of a passing, before it is fused, into the monitor.
  void check_predictions(const passing_input& in);
  /// The EKF's station at t (from the history before its time), if it ran then.
  std::optional<double> ekf_station_at(std::int64_t t_us) const;
  skater_state ekf_state_at(std::int64_t t_us) const;
  skater_state loops_state_at(std::int64_t t_us) const;

  const track* track_;
  std::optional<config::imu_calibration> calibration_;
  params params_;
  imu_history history_;
  still_detector still_;
  stroke_rate stroke_rate_;
  turn_detector turns_;
  gyro_station gyro_station_;
  start_alignment start_;
  delayed_loops loops_;
  delayed_ekf ekf_;
  divergence_guard guard_;
  prediction_monitor monitor_;
  std::optional<std::int64_t> last_imu_us_, last_passing_us_;
  std::optional<passing_input> latest_passing_;
  std::vector<double> seen_loops_m_;                 ///< the stations of the loops that have seen her
  double next_loop_ahead_m_ = 0;                     ///< from the latest passing to the next of them
  static constexpr double seen_loop_within_m = 1.0;  ///< one loop (loops are metres apart)
  static constexpr std::size_t max_seen_loops = 32;  ///< a rink's loops, with room
  static constexpr std::int64_t phone_streams_within_us = 1'000'000;
  std::optional<std::int64_t> last_tick_us_;  ///< the turn detector's last 10 Hz tick before the EKF
  std::uint64_t curve_landmarks_ = 0;
};

}  // namespace rinknav::fusion
