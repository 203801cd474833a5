#include "server/fusion/start_alignment.hpp"

#include <algorithm>
#include <cmath>

#include "server/fusion/still_detector.hpp"

namespace rinknav::fusion {

Eigen::Quaterniond gyro_turn(const Eigen::Vector3d& w_rad_s, double dt) {
  const Eigen::Vector3d turn = w_rad_s * dt;
  return turn.norm() > 0 ? Eigen::Quaterniond(Eigen::AngleAxisd(turn.norm(), turn.normalized()))
                         : Eigen::Quaterniond::Identity();
}

void start_alignment::begin_start(std::int64_t t_us) {
  rest_ended_us_ = t_us;
  begin_pushes(t_us);
}

void start_alignment::begin_pushes(std::int64_t t_us) {
  push_start_us_ = t_us;
  push_done_ = false;
  push_dv_.setZero();
  push_speed_mps_.reset();
  push_distance_m_ = 0;
  forward_yaw_rad_.reset();
}

void start_alignment::give_up_start() {
  rest_ended_us_.reset();
  push_start_us_.reset();
  push_done_ = false;
  push_dv_.setZero();
  push_speed_mps_.reset();
  push_distance_m_ = 0;
  forward_yaw_rad_.reset();
}

void start_alignment::add(imu_entry& e, double dt, bool rest_fix, const imu_history& h) {
  // Her pushes over a hole in the samples are unknown, and the start's speed and distance with
  // them: she is then a phone that joins a skater under way (its EKF starts in a curve).
  if (push_start_us_ && dt > params_.max_push_hole_s) give_up_start();
  dt = std::clamp(dt, 0.0, params_.max_dt_s);
  if (!levelled_) {
    q_level_ = Eigen::Quaterniond::FromTwoVectors(e.f, Eigen::Vector3d::UnitZ());
    levelled_ = true;
  }
  const Eigen::Vector3d w = e.w - gyro_bias_;
  q_level_ = (q_level_ * gyro_turn(w, dt)).normalized();
  if (rest_fix) {
    // At rest: the gyro shows its bias and the accelerometer shows up (level the frame).
    if (const auto rest = rest_window(h, h.newest_seq(), still_)) {
      gyro_bias_ = rest->w_rad_s;
      gyro_bias_from_rest_ = true;
      q_level_ = (Eigen::Quaterniond::FromTwoVectors(q_level_ * rest->f_mps2, Eigen::Vector3d::UnitZ()) * q_level_)
                     .normalized();
      rest_up_dev_ = rest->f_mps2.normalized();
    }
  }
  // A box does not tilt on the ice: the gyro's turn is taken for its heading only. Carried on
  // the gyro from the rest, an arena box's pitch was 0.32° off 17 s later at its first loop
  // (0.055 m/s² along the track), and its EKF's level was taken from there.
  if (level_carrier_ && rest_up_dev_)
    q_level_ = (Eigen::Quaterniond::FromTwoVectors(q_level_ * *rest_up_dev_, Eigen::Vector3d::UnitZ()) * q_level_)
                   .normalized();
  e.level_accel = q_level_ * e.f + skater_ekf::gravity();
  // The direction of travel turns with the phone's mean heading, twice low-passed: the body's
  // heading swings with each stride (following it, the EKF of the simulator's starts began
  // with the heading 12.7° off, against 0.3°). It lags 0.7 s of a turn; a start is on a straight.
  heading_rad_ += (q_level_ * w).z() * dt;
  const double k = std::min(1.0, dt / params_.heading_lowpass_s);
  heading_lp1_rad_ += k * (heading_rad_ - heading_lp1_rad_);
  const double mean_turn = k * (heading_lp1_rad_ - heading_lp2_rad_);
  heading_lp2_rad_ += mean_turn;
  if (forward_yaw_rad_) *forward_yaw_rad_ += mean_turn;
  if (push_start_us_) {
    const Eigen::Vector3d a(e.level_accel.x(), e.level_accel.y(), 0);  // horizontal
    if (!push_done_) {
      push_dv_ += a * dt;
      push_distance_m_ += push_dv_.norm() * dt;
      if (e.t_us - *push_start_us_ >= params_.push_us) push_done_ = true;
      if (push_done_ && push_dv_.norm() > params_.min_push_dv_mps) {
        forward_yaw_rad_ = std::atan2(push_dv_.y(), push_dv_.x());  // the first pushes go forward
        push_speed_mps_ = push_dv_.norm();
      } else if (push_done_ && e.t_us - *rest_ended_us_ < params_.push_search_us) {
        // No push in that second: the rest ended with the skater shifting into her stance (on
        // an independent arena the pushes came a second after it). The next second is tried,
        // with what this one gained kept: she may have set off late in it (three arena starts
        // had 0.37-0.45 m/s of it, and dropped, their EKFs began that slow: gus 3.6 m behind
        // at his second loop).
        push_start_us_ = e.t_us;
        push_done_ = false;
      }
    } else if (push_speed_mps_ && forward_yaw_rad_) {
      // The velocity is integrated whole and its speed read along the direction of travel: that
      // direction lags 0.7 s of a turn, and the acceleration read along it lost the curve's
      // centripetal force times the lag (an arena skater's first passing came 10.6 s after
      // his pushes, a curve between: his EKF began at 11.7 m/s, and at 8.0 with that loop
      // withheld, at the next 4 s on in a curve, against 12.1 read so); read along it the
      // velocity loses 3 % in a curve and none after it. (Whole, its speed would gain the
      // strides' sideways swing.)
      push_dv_ += a * dt;
      const Eigen::Vector3d fwd(std::cos(*forward_yaw_rad_), std::sin(*forward_yaw_rad_), 0);
      push_speed_mps_ = std::max(0.0, push_dv_.dot(fwd));
      push_distance_m_ += *push_speed_mps_ * dt;
    }
  }
  e.station_m = push_distance_m_;
}

std::optional<double> start_alignment::push_speed_mps() const noexcept {
  if (push_done_) return push_speed_mps_;
  if (push_start_us_ && push_dv_.norm() > params_.min_push_dv_mps) return push_dv_.norm();
  return std::nullopt;
}

std::optional<double> start_alignment::pushed_since_m(std::int64_t t_us, const imu_history& h) const {
  if (!push_speed_mps() || h.size() == 0) return std::nullopt;
  const auto at = h.at_or_before(h.newest_seq(), t_us);
  if (!at || *at == h.newest_seq()) return std::nullopt;
  // (A second without pushes starts the count again: not before the passing, then.)
  return std::max(0.0, push_distance_m_ - h.at(*at).station_m);
}

std::optional<skater_ekf::start> start_alignment::standing_start(std::int64_t t_us, const track_filter& lf,
                                                                 const std::optional<passing_input>& latest_passing,
                                                                 const imu_history& h, const track& trk) const {
  double s = lf.distance_m(), sigma_s = lf.sigma_pos_m();
  // After a standing start the pushes were integrated: the station is the last passing's plus
  // the distance since it (the loops filter knows no speed yet after one passing).
  if (latest_passing) {
    if (const auto since_m = pushed_since_m(latest_passing->t_us, h)) {
      s = s - trk.circular_diff(trk.wrap(s), latest_passing->s_m + *since_m);
      sigma_s = params_.station_sigma_m + params_.station_sigma_per_m * *since_m;
    }
  }
  if (!push_speed_mps_ || !forward_yaw_rad_ || sigma_s > params_.max_station_sigma_m) return std::nullopt;
  skater_ekf::start st;
  st.t_us = t_us;
  st.s_m = s;
  st.sigma_s_m = std::max(params_.min_station_sigma_m, sigma_s);
  st.v_mps = *push_speed_mps_;
  st.sigma_v_mps = params_.speed_sigma_mps + params_.speed_sigma_per_mps * st.v_mps;
  const double yaw_offset = trk.heading_at(s) - *forward_yaw_rad_;
  st.q_world_phone = Eigen::Quaterniond(Eigen::AngleAxisd(yaw_offset, Eigen::Vector3d::UnitZ())) * q_level_;
  st.sigma_yaw_rad = params_.yaw_sigma_rad;
  st.sigma_tilt_rad = params_.tilt_sigma_rad;
  st.gyro_bias = gyro_bias_;
  st.sigma_gyro_bias = gyro_bias_sigma_rad_s();
  if (level_carrier_ && rest_up_dev_) {
    st.level_up_dev = *rest_up_dev_;
    st.sigma_acc_bias_level = params_.box_acc_bias_sigma_mps2;
  }
  return st;
}

}  // namespace rinknav::fusion
