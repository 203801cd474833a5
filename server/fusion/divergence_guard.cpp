#include "server/fusion/divergence_guard.hpp"

#include <algorithm>
#include <cmath>

namespace rinknav::fusion {

std::optional<divergence_guard::restart> divergence_guard::check(std::int64_t t_us, const skater_ekf& ekf,
                                                                 const track_filter& lf, bool phone_still,
                                                                 bool loops_overdue, const track& trk) {
  const guard_params& p = params_;
  // A skater gliding to a stop after her last lap: the loops run on at her speed.
  if (loops_overdue) {
    standing_since_us_.reset();
    return std::nullopt;
  }
  const double ds = trk.circular_diff(trk.wrap(ekf.station_m()), trk.wrap(lf.distance_m()));
  const double dv = ekf.speed_mps() - lf.speed_mps();
  // Two passings give the mean speed over one segment, short of an accelerating skater's.
  const bool loops_sure = lf.fused_passings() >= p.loops_sure_passings && lf.sigma_pos_m() < p.loops_sure_pos_m &&
                          lf.sigma_speed_mps() < p.loops_sure_speed_mps;
  // Far apart beyond both uncertainties (long stretches without a loop): the EKF stopped or
  // raced off while the loops keep seeing the skater go round.
  const bool apart =
      std::abs(dv) > p.apart_sigmas * std::hypot(lf.sigma_speed_mps(), ekf.sigma(skater_ekf::V)) + p.apart_speed_mps ||
      std::abs(ds) > p.apart_sigmas * std::hypot(lf.sigma_pos_m(), ekf.sigma(skater_ekf::S)) + p.apart_station_m;
  // An EKF that has the skater standing for 2 s while the phone does not rest and the loops
  // see her going round has lost her, however wide its own sigmas have grown meanwhile (a
  // pushed box ran down to 0 m/s over 12 s, its sigmas with it, and stayed there).
  const bool standing = ekf.speed_mps() < p.standing_speed_mps && !phone_still && lf.speed_measured() &&
                        lf.speed_mps() > p.loops_moving_mps;
  if (!standing)
    standing_since_us_.reset();
  else if (!standing_since_us_)
    standing_since_us_ = t_us;
  const bool lost_standing = standing_since_us_ && t_us - *standing_since_us_ >= p.standing_us;
  if (!(loops_sure && (std::abs(ds) > p.max_station_error_m || std::abs(dv) > p.max_speed_error_mps)) && !apart &&
      !lost_standing)
    return std::nullopt;
  standing_since_us_.reset();
  restart r{{}, ds};
  skater_ekf::start& st = r.start;
  st.t_us = ekf.time_us();
  st.s_m = ekf.station_m() - ds;
  st.sigma_s_m = std::max(p.min_station_sigma_m, lf.sigma_pos_m());
  st.v_mps = lf.speed_mps();
  st.sigma_v_mps = lf.sigma_speed_mps();
  st.l_m = ekf.lateral_m();
  st.q_world_phone = ekf.attitude();
  st.sigma_yaw_rad = p.restart_yaw_sigma_rad;
  st.sigma_tilt_rad = p.restart_tilt_sigma_rad;
  st.gyro_bias = ekf.gyro_bias();
  st.sigma_gyro_bias = p.restart_gyro_bias_sigma_rad_s;
  return r;
}

}  // namespace rinknav::fusion
