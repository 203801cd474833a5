#include "server/fusion/skater_ekf.hpp"

#include <algorithm>
#include <array>
#include <cmath>

namespace rinknav::fusion {

namespace {

Eigen::Matrix3d skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

/// Exp map of a rotation vector to a unit quaternion.
Eigen::Quaterniond exp_quat(const Eigen::Vector3d& theta) {
  const double angle = theta.norm();
  if (angle < 1e-12) return Eigen::Quaterniond(1, 0.5 * theta.x(), 0.5 * theta.y(), 0.5 * theta.z()).normalized();
  return Eigen::Quaterniond(Eigen::AngleAxisd(angle, theta / angle));
}

}  // namespace

void skater_ekf::init(const start& st) {
  initialized_ = true;
  t_us_ = st.t_us;
  s_ = st.s_m;
  v_ = std::max(0.0, st.v_mps);
  l_ = st.l_m;
  q_ = st.q_world_phone.normalized();
  bg_ = st.gyro_bias;
  ba_.setZero();
  path_m_ = 0;
  travel_axis_dev_.setZero();
  travel_axis_windows_ = 0;
  curve_behind_ = false;
  under_way_ = st.under_way;
  heading_deviation_rad_ = 0;
  straight_reference_.reset();
  P_.setZero();
  P_(S, S) = st.sigma_s_m * st.sigma_s_m;
  P_(V, V) = st.sigma_v_mps * st.sigma_v_mps;
  P_(L, L) = st.sigma_l_m * st.sigma_l_m;
  P_(TH, TH) = P_(TH + 1, TH + 1) = st.sigma_tilt_rad * st.sigma_tilt_rad;
  P_(TH + 2, TH + 2) = st.sigma_yaw_rad * st.sigma_yaw_rad;
  for (int i = 0; i < 3; ++i) {
    P_(BG + i, BG + i) = st.sigma_gyro_bias * st.sigma_gyro_bias;
    P_(BA + i, BA + i) = st.sigma_acc_bias * st.sigma_acc_bias;
  }
  if (st.level_up_dev) {
    const Eigen::Vector3d up = st.level_up_dev->normalized();
    const Eigen::Matrix3d along_up = up * up.transpose();
    P_.block<3, 3>(BA, BA) =
        st.sigma_acc_bias_level * st.sigma_acc_bias_level * (Eigen::Matrix3d::Identity() - along_up) +
        st.sigma_acc_bias * st.sigma_acc_bias * along_up;
  }
}

double skater_ekf::station_back(double path_m) const noexcept {
  // Back along the skater's own path, segment by segment (R/(R+l) of the station per metre in
  // the curves, 1 on the straights).
  double station = s_;
  for (int i = 0; i < 8 && path_m > 1e-9; ++i) {
    const auto seg = track_->segment_at(station);
    const double k = station_factor(seg.curve);
    const double room_m = track_->wrap(station) - seg.start_m;  // station back to the segment's start
    if (path_m * k <= room_m) return station - path_m * k;
    station -= room_m + 1e-6;
    path_m -= (room_m + 1e-6) / k;
  }
  return station;
}

bool skater_ekf::crossing_lanes(bool curve) const noexcept {
  // Only a heading clearly off the one the straight began with moves the skater (a lane
  // change is 4–8°). The yaw's error then drops out, but not what the yaw has wandered since
  // (the gyro's noise and bias, as its variance grew): below four times that (and 1.1°) the
  // lane is held (tested ten times a second, at twice it called lane changes that were not).
  // With the bias alone in it, a box's yaw wandered 1.7° over a 22 s straight and moved its
  // lane 1 m (seed 6: 0.79 m against 0.60 m).
  const double wandered_rad =
      straight_reference_ ? std::sqrt(std::max(0.0, P_(TH + 2, TH + 2) - straight_reference_->yaw_variance_rad2)) : 0.0;
  const double significant_rad =
      std::max(params_.lane_change_min_rad, params_.lane_change_wander_sigmas * wandered_rad);
  return travel_axis_known() && v_ > params_.moving_speed_mps && !curve &&
         std::abs(heading_deviation_rad_) > significant_rad;
}

double skater_ekf::station_factor() const noexcept { return station_factor(track_->segment_at(s_).curve); }

double skater_ekf::station_factor(bool curve) const noexcept {
  const double r = track_->line_radius_m();
  return curve ? r / (r + l_) : 1.0;
}

skater_ekf::mat skater_ekf::propagate_covariance(const mat& F, const mat& P) {
  // F is the identity but in the rows predict() sets (station, distance, speed, attitude,
  // lateral), and those hold 2–4 entries each: F·P·Fᵀ from those rows and columns alone and
  // their non-zero entries, a tenth of the dense product's work at 100 Hz a skater, equal to
  // it to rounding (the identity rows and the zeros contribute exactly).
  constexpr std::array<int, 7> moved{S, D, V, TH, TH + 1, TH + 2, L};
  mat FP = P;
  for (const int r : moved) {
    Eigen::Matrix<double, 1, N> row = Eigen::Matrix<double, 1, N>::Zero();
    for (int c = 0; c < N; ++c)
      if (F(r, c) != 0) row.noalias() += F(r, c) * P.row(c);
    FP.row(r) = row;
  }
  mat out = FP;
  for (const int c : moved) {
    vec col = vec::Zero();
    for (int k = 0; k < N; ++k)
      if (F(c, k) != 0) col.noalias() += F(c, k) * FP.col(k);
    out.col(c) = col;
  }
  return out;
}

void skater_ekf::predict(std::int64_t t_us, const Eigen::Vector3d& f_mps2, const Eigen::Vector3d& w_rad_s) {
  if (!initialized_ || t_us <= t_us_) return;
  const double dt_total = static_cast<double>(t_us - t_us_) / 1e6;
  // After a gap (lost datagrams, a stall the clock could not place) this sample stands for
  // at most 50 ms of motion; the rest is coasting at the current speed.
  const double dt = std::min(dt_total, params_.max_sample_dt_s);
  const double coast = dt_total - dt;
  t_us_ = t_us;

  const Eigen::Matrix3d R = q_.toRotationMatrix();
  const Eigen::Vector3d f_world = R * (f_mps2 - ba_);  // specific force, world
  const Eigen::Vector3d a = f_world + gravity();
  const double psi = track_->heading_at(s_);
  const Eigen::Vector3d t_hat(std::cos(psi), std::sin(psi), 0), n_hat(-std::sin(psi), std::cos(psi), 0);
  const auto seg = track_->segment_at(s_);
  const double kappa = seg.curve ? 1.0 / track_->line_radius_m() : 0.0;
  const double k = station_factor();
  const double a_t = t_hat.dot(a);

  // Error dynamics, first order: F = I + A·dt.
  mat F = mat::Identity();
  F(S, V) = k * dt;
  F(D, V) = dt;
  if (seg.curve) {
    const double r = track_->line_radius_m();
    F(S, L) = -v_ * r / ((r + l_) * (r + l_)) * dt;
  }
  F(V, S) = kappa * n_hat.dot(a) * dt;  // the tangent turns with the station in a curve
  F.block<1, 3>(V, TH) = -(t_hat.transpose() * skew(f_world)) * dt;
  F.block<1, 3>(V, BA) = -(t_hat.transpose() * R) * dt;
  F.block<3, 3>(TH, BG) = -R * dt;
  // Lateral: the skater heads across the lanes (the crossing straight): l̇ = −v·sin δ
  // (outward is right of the skating direction). The yaw error is in δ's reference too, so
  // it drops out (with it in the Jacobian: 0.81 m, 0.251 m/s; without, 0.80 m, 0.250 m/s).
  double lateral_rate = 0;
  if (crossing_lanes(seg.curve)) {
    const double delta = heading_deviation_rad_;
    lateral_rate = -v_ * std::sin(delta);
    F(L, V) = -std::sin(delta) * dt;
  }

  // Nominal state.
  const double ds_coast = v_ * k * coast, ds = (v_ + 0.5 * a_t * dt) * k * dt + ds_coast;
  // Over a gap (before this sample's own time) the skater went on along the track and her
  // phone turned with her: with the track's heading and with the lean a curve takes
  // (tan φ = v²/gR, into the curve). Kept as before, 3 s lost at a curve's end (55° turned,
  // 28° of lean left) put the curve's centripetal force along the track and the lean across
  // it, 6 m/s² of each: an arena skater ran to 20 m/s in the next curve.
  const std::optional<Eigen::Quaterniond> coast_turn =
      coast > 0 ? std::optional(turn_along_track(s_, s_ + ds_coast)) : std::nullopt;
  s_ += ds;
  path_m_ += ds / k;
  if (seg.curve && !track_->segment_at(s_).curve) curve_behind_ = true;
  v_ = std::clamp(v_ + a_t * dt, 0.0, params_.max_speed_mps);
  l_ = std::clamp(l_ + lateral_rate * dt, params_.min_lateral_m, params_.max_lateral_m);
  q_ = (q_ * exp_quat((w_rad_s - bg_) * dt)).normalized();
  if (coast_turn) q_ = (*coast_turn * q_).normalized();

  P_ = propagate_covariance(F, P_);
  add_process_noise(dt_total, coast, seg.curve);
}

Eigen::Quaterniond skater_ekf::turn_along_track(double from_s_m, double to_s_m) const {
  // The body's frame: the track's heading, then the lean about the direction of travel (the
  // up vector tilted toward the curve's centre, left of the travel: a rotation of -φ about t̂).
  const auto body = [&](double s_m) {
    const double psi = track_->heading_at(s_m);
    const bool curve = track_->segment_at(s_m).curve;
    const double lean_rad = curve ? std::atan(v_ * v_ / (standard_gravity_mps2 * (track_->line_radius_m() + l_))) : 0.0;
    const Eigen::Vector3d t_hat(std::cos(psi), std::sin(psi), 0);
    return Eigen::Quaterniond(Eigen::AngleAxisd(-lean_rad, t_hat)) *
           Eigen::Quaterniond(Eigen::AngleAxisd(psi, Eigen::Vector3d::UnitZ()));
  };
  return body(to_s_m) * body(from_s_m).conjugate();
}

void skater_ekf::add_process_noise(double T, double coast, bool curve) {
  const ekf_params& p = params_;
  P_(S, S) += p.station_walk_m_per_rts * p.station_walk_m_per_rts * T;
  P_(V, V) +=
      (p.acc_noise_mps2_per_rthz * p.acc_noise_mps2_per_rthz + p.speed_walk_mps_per_rts * p.speed_walk_mps_per_rts) * T;
  // No accelerometer over a gap, and the phone turned with the track meanwhile (predict): its
  // heading to within a lane change, so the next curve can mend it. The tilt's variance is left
  // as it was: widened by 2–6° a second, the filter let the tilt wander on the straights after
  // an arena skater's 3 s gap (2.5 m at the loops became 2.6–5.9 m).
  if (coast > 0) P_(V, V) += p.coast_speed_var_m2_per_s4 * coast * coast;
  if (coast > 0) P_(TH + 2, TH + 2) += p.coast_yaw_sigma_rad_per_s * p.coast_yaw_sigma_rad_per_s * coast * coast;
  const double lateral_walk = curve                 ? p.lateral_walk_curve_m_per_rts
                              : travel_axis_known() ? p.lateral_walk_heading_m_per_rts
                                                    : p.lateral_walk_m_per_rts;
  P_(L, L) += lateral_walk * lateral_walk * T;
  for (int i = 0; i < 3; ++i) {
    P_(TH + i, TH + i) += p.gyro_noise_rad_s_per_rthz * p.gyro_noise_rad_s_per_rthz * T;
    P_(BG + i, BG + i) += p.gyro_bias_walk_rad_s_per_rts * p.gyro_bias_walk_rad_s_per_rts * T;
    P_(BA + i, BA + i) += p.acc_bias_walk_mps2_per_rts * p.acc_bias_walk_mps2_per_rts * T;
  }
}

void skater_ekf::inject(const vec& dx) {
  s_ += dx(S);
  path_m_ += dx(D);
  v_ = std::clamp(v_ + dx(V), 0.0, params_.max_speed_mps);
  l_ = std::clamp(l_ + dx(L), params_.min_lateral_m, params_.max_lateral_m);
  q_ = (exp_quat(dx.segment<3>(TH)) * q_).normalized();
  // Biases stay within what phones have (0.025 g, 0.5 °/s, twice over): beyond that the
  // filter would be explaining a wrong speed or lane with a bias.
  bg_ = (bg_ + dx.segment<3>(BG)).cwiseMax(-params_.max_gyro_bias_rad_s).cwiseMin(params_.max_gyro_bias_rad_s);
  ba_ = (ba_ + dx.segment<3>(BA)).cwiseMax(-params_.max_acc_bias_mps2).cwiseMin(params_.max_acc_bias_mps2);
}

bool skater_ekf::update(double y, const Eigen::Matrix<double, 1, N>& h, double r, double gate_sigma,
                        std::optional<measurement> kind) {
  const Eigen::Matrix<double, N, 1> PHt = P_ * h.transpose();
  const double s = h.dot(PHt) + r;
  if (!(s > 0)) return false;
  const bool passed = !(gate_sigma > 0 && y * y > gate_sigma * gate_sigma * s);  // else the model does not hold here
  if (kind) gates_.count(*kind, passed);
  if (!passed) return false;
  const vec K = PHt / s;
  inject(K * y);
  P_ -= K * PHt.transpose();
  P_ = 0.5 * (P_ + P_.transpose());
  return true;
}

bool skater_ekf::fuse_passing(std::int64_t t_pass_us, double s_loop_m, double sigma_m, outlier beyond_gate,
                              measurement kind) {
  if (!initialized_) return false;
  // The state at the crossing, from the state now: s(t_pass) = s − v·k·Δt.
  const double lag = std::max(0.0, static_cast<double>(t_us_ - t_pass_us) / 1e6);
  const double s_then = station_back(v_ * lag);
  // The mean station factor over the lag: a curve's start or end lies inside it for every
  // landmark, and in the outer lane the factor steps there by 15 %.
  const double k = lag > 0 && v_ > 0.1 ? (s_ - s_then) / (v_ * lag) : station_factor();
  const double y = track_->circular_diff(s_loop_m, track_->wrap(s_then));
  Eigen::Matrix<double, 1, N> h = Eigen::Matrix<double, 1, N>::Zero();
  h(S) = 1;
  h(V) = -k * lag;
  const double r = sigma_m * sigma_m;
  const double var = h * P_ * h.transpose() + r;
  const bool beyond =
      std::abs(y) > params_.passing_gate_min_m &&
      (std::abs(y) > params_.passing_gate_sigma * std::sqrt(var) || std::abs(y) > params_.passing_gate_max_m);
  gates_.count(kind, !beyond);
  if (beyond && beyond_gate == outlier::refuse) return false;
  if (beyond && beyond_gate == outlier::soften) {
    update(y, h, std::max(r, 0.25 * y * y));
    return true;
  }
  if (beyond) {
    // The filter lost the skater, not the loop: restart the station from the loop, keep the
    // speed and attitude (a Kalman step with this innovation would spread it into them).
    s_ += y;
    for (int i = 0; i < N; ++i) P_(S, i) = P_(i, S) = 0;
    P_(S, S) = r + (k * lag * sigma(V)) * (k * lag * sigma(V));
    return true;
  }
  update(y, h, r);
  return true;
}

sample_view skater_ekf::view(const Eigen::Vector3d& f, const Eigen::Vector3d& w) const {
  const Eigen::Matrix3d R = q_.toRotationMatrix();
  const Eigen::Vector3d sf = R * (f - ba_);  // specific force, world
  const Eigen::Vector3d a = sf + gravity();
  const double psi = track_->heading_at(s_);
  const Eigen::Vector3d t_hat(std::cos(psi), std::sin(psi), 0), n_hat(-std::sin(psi), std::cos(psi), 0), z_hat(0, 0, 1);
  sample_view v;
  v.along_mps2 = t_hat.dot(a);
  v.cross_mps2 = n_hat.dot(a);
  v.vertical_mps2 = a.z();
  v.yaw_rate_rad_s = z_hat.dot(R * (w - bg_));
  // Rows of the measurement Jacobian: y = n̂·a + n̂ᵀ[sf]×δθ + n̂ᵀR δb_a, and n̂ᵀ[sf]× = (n̂ × sf)ᵀ.
  v.along_th = t_hat.cross(sf);
  v.cross_th = n_hat.cross(sf);
  v.cross_ba = R.transpose() * n_hat;
  v.vertical_th = z_hat.cross(sf);
  v.vertical_ba = R.transpose() * z_hat;
  v.tangent_dev = R.transpose() * t_hat;
  return v;
}

void skater_ekf::fuse_stroke_means(const stroke_means& m) {
  if (!initialized_ || !window_on_one_segment(m)) return;
  const bool curve = track_->segment_at(s_).curve;
  follow_heading_on_straight(m, curve);
  const double v_mean = window_mean_speed(m);
  // A skater crossing the lanes turns out and back: the straight's model (no turn, no force
  // across) does not hold, and its yaw rate would go into the gyro's bias (seeds 1-3: 0.250
  // -> 0.248 m/s without them).
  if (curve || !crossing_lanes(false)) fuse_turn(m, curve, v_mean);
  if (!curve && v_ > params_.moving_speed_mps) fuse_straight_along(m);
  // Vertical force: the body does not rise or sink over a stroke cycle.
  Eigen::Matrix<double, 1, N> h = Eigen::Matrix<double, 1, N>::Zero();
  h.segment<3>(TH) = m.vertical_th.transpose();
  h.segment<3>(BA) = m.vertical_ba.transpose();
  update(m.vertical_mps2, h, params_.vertical_force_sigma_mps2 * params_.vertical_force_sigma_mps2,
         params_.stroke_gate_sigma, measurement::vertical_force);
  // In a curve the skater follows the tangent: its mean direction in the device frame is the
  // direction of travel (the lean is a roll about it, so it holds through the curve).
  if (curve && v_ > params_.moving_speed_mps && m.tangent_dev.norm() > 0.5) {
    const double gain = 1.0 / std::min(static_cast<double>(travel_axis_windows_ + 1), params_.travel_axis_max_windows);
    travel_axis_dev_ = (travel_axis_dev_ + gain * (m.tangent_dev.normalized() - travel_axis_dev_)).normalized();
    ++travel_axis_windows_;
  }
}

bool skater_ekf::window_on_one_segment(const stroke_means& m) const {
  const auto seg_now = track_->segment_at(s_);
  const auto seg_start = track_->segment_at(m.station_start_m);
  // The whole window on one segment, clear of its ends (the curvature steps there) by twice
  // the station's uncertainty: a filter that is 20 m unsure whether the skater is in the curve
  // must not weigh the yaw rate against v/(R+l) (it took a skater entering the curve to be
  // standing, at 15 m/s, and moved the station back 70 m).
  const double margin_m = std::max(params_.segment_margin_min_m, params_.segment_margin_station_sigmas * sigma(S));
  const double w_now = track_->wrap(s_), w_start = track_->wrap(m.station_start_m);
  if (seg_now.index != seg_start.index || w_start > w_now) return false;
  return !(w_start < seg_now.start_m + margin_m || w_now > seg_now.end_m - margin_m);
}

void skater_ekf::follow_heading_on_straight(const stroke_means& m, bool curve) {
  // On a straight, the cycle's mean tangent against the direction of travel (both in the
  // device frame) is the heading that moves the lane: the sway is gone from a whole cycle
  // (smoothed over 0.5 s, ±1.4° of it was left, and a skater who never changes lanes drifted).
  // The skater leaves a curve along the tangent, so the straight's first cycle shows the
  // yaw's error (the heading it has then), and a lane change is the heading's change since:
  // against the tangent alone, a joining phone's yaw, 2° unsure after its first curve, hid
  // the race's lane change on the crossing straight (4 m of lane lost, 15 % of speed in the
  // curve after).
  if (curve) {
    heading_deviation_rad_ = 0;
    straight_reference_.reset();
  } else if (travel_axis_known() && m.tangent_dev.norm() > 0.5) {
    const Eigen::Vector3d t_dev = m.tangent_dev.normalized(), up_dev = m.vertical_ba.normalized();
    const double heading_rad = std::atan2(up_dev.cross(t_dev).dot(travel_axis_dev_), t_dev.dot(travel_axis_dev_));
    if (!straight_reference_) straight_reference_ = straight_reference{heading_rad, P_(TH + 2, TH + 2)};
    heading_deviation_rad_ = heading_rad - straight_reference_->heading_rad;
  }
}

double skater_ekf::window_mean_speed(const stroke_means& m) const {
  // The window's mean speed: the current one less the stroke swing it has now. Taken as the
  // current speed, the swing of ±0.25 m/s made stroke-synchronous innovations (±0.2 m/s² in a
  // curve's force) that tilted the frame in step with the strokes, and the lane came out
  // 0.2 m wide and the speed high. The window means of past estimates would feed back the
  // corrections they missed; the swing from the accelerations, less their mean, has no tilt.
  // The speed's trend over the window counts only when the mean acceleration is beyond what
  // the tilt's uncertainty could put there, five times over (a glide slowing at 1 m/s² leaves
  // the window's mean 0.7 m/s above the current speed; taken always, the tilt's share of
  // small accelerations made it worse: 0.296 m/s against 0.257).
  const double trend_mps = real_trend(m) ? m.speed.mean_along_mps2 * m.speed.lag_s : 0.0;
  return v_ - m.speed.swing_now_mps - trend_mps;
}

bool skater_ekf::real_trend(const stroke_means& m) const {
  const double tilt_sigma_rad = std::hypot(sigma(TH), sigma(TH + 1));
  return std::abs(m.speed.mean_along_mps2) > params_.trend_tilt_sigmas * gravity().norm() * tilt_sigma_rad;
}

void skater_ekf::fuse_straight_along(const stroke_means& m) {
  // On a straight a skater holds her pace over a stroke cycle: pushes and drag balance within a
  // few tenths of a m/s². Nothing else there sees the tilt about the cross-track axis (the
  // cross force sees the roll, the vertical force neither), so it wandered with the gyro and
  // the speed sagged 3 m/s over an independent arena's 110 m straight, every lap. Not taken
  // before a curve has given the direction of travel (a standing start accelerates on its
  // first straight while the tilt is unsure: taken there, an arena's start came out 15 m
  // behind), nor for a change of pace (a sprint, braking): a mean acceleration the tilt's
  // uncertainty cannot explain, or beyond straight_along_max_mps2 however unsure the tilt
  // (each alone held our skaters' braking at the end as a tilt, with the gyro's noise or the
  // cap at twice: 1.87 m and 1.41 m; together 0.78 and 0.69 m).
  // At 0.5 m/s² (10 Hz, windows overlapping): arena holdout 2.9 -> 2.2 m, our simulator 0.73 ->
  // 0.67 m and 0.221 -> 0.178 m/s; at 0.25 and 1.0 both still better (bench, 3 seeds: 0.70, 0.69 m).
  // A phone that joined her under way takes it from the first straight: the pitch its curve
  // fit gave drifts with the gyro's unknown bias (an arena phone whose EKF started 4.5 s
  // before a curve's end: 0.3 m/s² of it along the next straight, 20 m/s and 15 m ahead at its
  // end). Until a curve has shown it the direction of travel its tilt is that unsure, and the
  // cap would refuse the largest errors (1.2 m/s² of it on another join); the trend test stays.
  // A standing start's filter begun late in a curve (her first passing came after it) may not
  // see enough of one for the travel: the curve behind it ends her start all the same (an
  // arena skater's, begun with 43 m of a curve left, ran to 15-18 m/s down the next
  // straight, its pitch unwatched; the loops were 150 m apart there).
  const bool start_behind = travel_axis_known() || (curve_behind_ && !under_way_);
  if ((!start_behind && !under_way_) || real_trend(m) ||
      (start_behind && std::abs(m.speed.mean_along_mps2) > params_.straight_along_max_mps2))
    return;
  Eigen::Matrix<double, 1, N> h = Eigen::Matrix<double, 1, N>::Zero();
  h.segment<3>(TH) = m.along_th.transpose();
  h.segment<3>(BA) = m.tangent_dev.transpose();
  const double sigma = params_.straight_along_sigma_mps2;
  update(m.speed.mean_along_mps2, h, sigma * sigma, params_.stroke_gate_sigma, measurement::straight_along);
}

void skater_ekf::fuse_turn(const stroke_means& m, bool curve, double v_mean) {
  const double radius = track_->line_radius_m() + l_, v_sq = v_mean * v_mean;
  // Yaw rate: v/(R+l) in a curve, 0 on a straight. The bias row is the vertical in the device
  // frame, which is the same as the vertical-force bias row.
  {
    Eigen::Matrix<double, 1, N> h = Eigen::Matrix<double, 1, N>::Zero();
    double expected = 0;
    if (curve) {
      expected = v_mean / radius;
      h(V) = 1 / radius;
      h(L) = -v_mean / (radius * radius);
    }
    h.segment<3>(BG) = m.vertical_ba.transpose();
    const double sigma = curve ? params_.curve_rate_sigma_rad_s : params_.straight_rate_sigma_rad_s;
    // A straight that turns is a curve the station has not reached yet (or left): the
    // landmark detector deals with it; here it must not become a gyro bias.
    update(m.yaw_rate_rad_s - expected, h, sigma * sigma, curve ? 0.0 : params_.stroke_gate_sigma,
           curve ? measurement::curve_rate : measurement::straight_rate);
  }
  // Cross-track force: the centripetal acceleration toward the centre in a curve.
  {
    Eigen::Matrix<double, 1, N> h = Eigen::Matrix<double, 1, N>::Zero();
    double expected = 0;
    if (curve) {
      expected = v_sq / radius;
      h(V) = 2 * v_mean / radius;
      h(L) = -v_sq / (radius * radius);
    }
    h.segment<3>(TH) = m.cross_th.transpose();
    h.segment<3>(BA) = m.cross_ba.transpose();
    const double sigma = curve ? params_.curve_force_sigma_mps2 : params_.straight_force_sigma_mps2;
    update(m.cross_mps2 - expected, h, sigma * sigma, curve ? 0.0 : params_.stroke_gate_sigma,
           curve ? measurement::curve_force : measurement::straight_force);
  }
}

bool skater_ekf::fuse_still(const Eigen::Vector3d& mean_f_device, const Eigen::Vector3d& mean_w_device) {
  if (!initialized_) return false;
  Eigen::Matrix<double, 1, N> h = Eigen::Matrix<double, 1, N>::Zero();
  const double sv = params_.still_speed_sigma_mps, sg = params_.still_gyro_sigma_rad_s,
               sf = params_.still_force_sigma_mps2;
  h(V) = 1;
  // Zero speed, gated: a phone that looks still while the filter has the skater moving fast
  // and sure of it is a glide with a quiet phone, not a rest (issue #17 reports a race
  // skater's speed fused from 12 m/s to 0 within 3 s so). Refused, nothing of the still
  // second is fused. A skater gliding to a stop leaves the filter's speed a little behind:
  // under still_refuse_above_mps the rest is taken whatever the gate says.
  const double gate_m_s = params_.still_gate_sigma * std::sqrt(P_(V, V) + sv * sv);
  const bool rest = std::abs(v_) <= std::max(gate_m_s, params_.still_refuse_above_mps);
  gates_.count(measurement::still, rest);
  if (!rest) return false;
  update(-v_, h, sv * sv);
  for (int i = 0; i < 3; ++i) {
    h.setZero();
    h(BG + i) = 1;
    update(mean_w_device(i) - bg_(i), h, sg * sg);
  }
  const Eigen::Matrix3d R = q_.toRotationMatrix();
  const Eigen::Vector3d f_world = R * (mean_f_device - ba_);
  const Eigen::Vector3d a = f_world + gravity();
  for (int i = 0; i < 3; ++i) {
    h.setZero();
    const Eigen::Vector3d e = Eigen::Vector3d::Unit(i);
    h.segment<3>(TH) = e.transpose() * skew(f_world);
    h.segment<3>(BA) = e.transpose() * R;
    update(a(i), h, sf * sf);
  }
  return true;
}

bool skater_ekf::fuse_turn_speed(double turn_speed_mps) {
  if (!initialized_) return false;
  const double low = turn_speed_mps / params_.turn_speed_band, high = turn_speed_mps * params_.turn_speed_band;
  const bool within = v_ >= low && v_ <= high;
  gates_.count(measurement::turn_speed, within);
  if (within) return false;
  Eigen::Matrix<double, 1, N> h = Eigen::Matrix<double, 1, N>::Zero();
  h(V) = 1;
  update((v_ < low ? low : high) - v_, h, params_.turn_speed_sigma_mps * params_.turn_speed_sigma_mps);
  return true;
}

bool skater_ekf::fuse_level(const Eigen::Vector3d& up_dev, double sigma_rad) {
  if (!initialized_) return false;
  // The device's up, turned into the world by the estimate, has no horizontal part:
  // u = R̂·up_dev, and with R = Exp(δθ)·R̂ the true one is u + δθ × u = u − [u]× δθ.
  const Eigen::Vector3d u = q_ * up_dev.normalized();
  const Eigen::Matrix3d minus_u_cross = -skew(u);
  bool all = true;
  for (int i = 0; i < 2; ++i) {
    Eigen::Matrix<double, 1, N> h = Eigen::Matrix<double, 1, N>::Zero();
    h.segment<3>(TH) = minus_u_cross.row(i);
    all = update(-u(i), h, sigma_rad * sigma_rad, params_.level_gate_sigma) && all;
  }
  gates_.count(measurement::level, all);
  return all;
}

void stroke_means::scale(double k) {
  cross_mps2 *= k;
  vertical_mps2 *= k;
  yaw_rate_rad_s *= k;
  along_th *= k;
  cross_th *= k;
  cross_ba *= k;
  vertical_th *= k;
  vertical_ba *= k;
  tangent_dev *= k;
}

}  // namespace rinknav::fusion
