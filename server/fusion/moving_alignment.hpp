#pragma once
/// Mounting a phone that joins a skater already under way. In the middle of a curve the body
/// turns about the vertical at a steady rate and leans steadily, so over whole stroke cycles
/// the rotation from a window's start to its end is the turn about the vertical, and the mean
/// force less its vertical part points to the centre. That is the attitude (the heading from
/// the track at the station); the speed is force / rate, the radius speed / rate. No
/// levelling on the move needed. The station comes from the surest anchor: the curve's end
/// just seen in the gyro, its start, or the loops when they are sure.
#include <cstdint>
#include <optional>

#include <Eigen/Dense>

#include "server/fusion/imu_history.hpp"
#include "server/fusion/params.hpp"
#include "server/fusion/skater_ekf.hpp"
#include "server/fusion/track.hpp"
#include "server/fusion/track_filter.hpp"
#include "server/fusion/turn_detector.hpp"

namespace rinknav::fusion {

/// What the moving alignment is handed.
struct moving_input {
  const imu_history* history;
  const track_filter* loops;  ///< predicted to the newest sample
  const turn_detector* turns;
  std::optional<double> stroke_rate_hz;
  std::int64_t whole_strokes_us;  ///< the window: whole sway cycles
  Eigen::Vector3d gyro_bias = Eigen::Vector3d::Zero();
  double gyro_bias_sigma_rad_s = 0;
};

struct moving_start {
  skater_ekf::start start;
  std::uint64_t seq;  ///< the sample it is at (the window's last): the samples since are replayed
};

/// The EKF's start for a phone joining a moving skater, or none while nothing anchors it.
std::optional<moving_start> align_moving(const moving_input& in, const track& trk, const moving_params& p);

}  // namespace rinknav::fusion
