#include "server/core/skater_pipeline.hpp"

#include <algorithm>
#include <cmath>
#include <utility>

#include "protocol/units.hpp"

namespace rinknav::core {

namespace {
constexpr double gravity_mps2 = standard_gravity_mps2;
constexpr std::int64_t still_us = 1'000'000;  ///< still for a second: at rest
constexpr int fix_every = 10;            ///< stroke-cycle fixes and snapshots at 10 Hz
constexpr std::int64_t push_us = 1'000'000;   ///< the first second of a start gives the forward direction
constexpr double default_cycle_s = 1.5;  ///< before a stroke rate is known
constexpr double heading_lowpass_s = 0.35;  ///< twice: a start's strides (1.3 Hz) pass at 11 %
/// Gyro bias uncertainty, rad/s: from a still second, or a phone's spread (within ±0.5 °/s,
/// so σ 0.29 °/s; twice that let a joining phone's tilt wander 0.6 °/s on the first straight).
constexpr double gyro_bias_sigma_rest = 0.0015, gyro_bias_sigma_phone = 0.005;
/// A box on the ice keeps its tilt within 0.3° (the ice is flat to a few mm over a metre; the
/// pushes rock it a little).
constexpr double box_level_sigma_rad = 0.005;

Eigen::Vector3d horizontal(const Eigen::Vector3d& v) { return {v.x(), v.y(), 0}; }
/// The rotation a gyro sample makes over dt (device frame before ← after).
Eigen::Quaterniond gyro_turn(const Eigen::Vector3d& w_rad_s, double dt) {
  const Eigen::Vector3d turn = w_rad_s * dt;
  return turn.norm() > 0 ? Eigen::Quaterniond(Eigen::AngleAxisd(turn.norm(), turn.normalized())) : Eigen::Quaterniond::Identity();
}
}  // namespace

skater_pipeline::skater_pipeline(const fusion::track& t, std::optional<config::imu_calibration> cal, config::carrier carrier,
                                 fusion::ekf_params p)
    : track_(&t), calibration_(cal), carrier_(carrier), loops_(t), ekf_(t, p) {}

// ---- IMU ------------------------------------------------------------------------------------

void skater_pipeline::add_imu(std::int64_t t_us, const std::array<double, 3>& f_raw, const std::array<double, 3>& w_raw) {
  if (last_imu_us_ && t_us <= *last_imu_us_) return;  // reordered or repeated after alignment
  // Beyond a phone's range (±16 g, ±2000 °/s) a value is corrupt: the sample counts as lost.
  for (int i = 0; i < 3; ++i)
    if (!(std::abs(f_raw[i]) < 160.0) || !(std::abs(w_raw[i]) < 35.0)) return;
  Eigen::Vector3d f(f_raw[0], f_raw[1], f_raw[2]), w(w_raw[0], w_raw[1], w_raw[2]);
  if (calibration_) {
    for (int i = 0; i < 3; ++i) {
      f(i) = (f(i) - calibration_->acc_offset_mps2[i]) * calibration_->acc_scale[i];
      w(i) -= calibration_->gyro_offset_rad_s[i];
    }
  }
  const std::int64_t prev_t = last_imu_us_.value_or(t_us - 10'000);
  last_imu_us_ = t_us;
  const std::uint64_t seq = seq_++;
  if (imu_.empty()) first_seq_ = seq;
  imu_.push_back({t_us, f, w});
  while (imu_.size() > 1 && imu_.front().t_us < t_us - imu_history_us) {
    imu_.pop_front();
    ++first_seq_;
  }
  while (!snapshots_.empty() && snapshots_.front().seq < first_seq_) snapshots_.pop_front();
  while (!passings_.empty() && passings_.front().t_us < t_us - imu_history_us) passings_.pop_front();

  // Still: |f| ≈ g, hardly any rotation, and no vibration. A box gliding on the ice shows
  // gravity and no rotation too; its blades' vibration (sample-to-sample change) tells it apart.
  if (imu_.size() >= 2) {
    const double change = (f - imu_[imu_.size() - 2].f).norm();
    vibration_mps2_ = seq_ == 2 ? change : vibration_mps2_ + 0.05 * (change - vibration_mps2_);
  }
  const bool still = std::abs(f.norm() - gravity_mps2) < 0.5 && (w - gyro_bias_).norm() < 0.12 && vibration_mps2_ < 0.08;
  if (still) {
    if (!still_since_us_) still_since_us_ = t_us;
  } else {
    if (still_long(t_us) && !ekf_.initialized()) {  // a start: the pushes show forward
      push_start_us_ = t_us;
      push_done_ = false;
      push_dv_.setZero();
      push_speed_mps_.reset();
      push_distance_m_ = 0;
      forward_yaw_rad_.reset();
    }
    still_since_us_.reset();
  }

  imu_entry& e = imu_.back();
  e.still_fix = still_long(t_us) && seq % fix_every == 0;
  if (ekf_.initialized()) {
    ekf_step(e, seq, prev_t);
  } else {
    pre_align(e, seconds(t_us - prev_t), seq);
    if (seq % fix_every == 0) {
      if (const auto turn = detect_turn(seq)) {
        (turn->entry ? curve_entry_us_ : curve_exit_us_) = turn->t_us;
        if (turn->entry) curve_exit_us_.reset();
        if (!turn->entry) last_entry_us_ = std::exchange(curve_entry_us_, std::nullopt);
      }
      if (!turning_) curve_entry_us_.reset();
      // In a curve the station rate is the turn rate times the line's radius, whatever the
      // lane; the loops filter's rate comes from the last segments (14 % fast in the outer
      // lane's curves). The difference is added to the loops' station until the next passing.
      if (turning_.value_or(false) && loops_.initialized() && last_tick_us_)
        add_gyro_station_step(t_us, (turn_rate_rad_s_ * track_->line_radius_m() - loops_.speed_mps()) *
                                        std::min(0.5, seconds(t_us - *last_tick_us_)));
      last_tick_us_ = t_us;
      // Without a passing for a minute the loops' station says little anyway: the steps are bounded.
      drop_gyro_station_steps(t_us - 60'000'000);
      try_init(t_us);
    }
  }
  if (ekf_.initialized() && seq % fix_every == 0) {
    detect_curve_landmarks(seq);
    guard_against_divergence(t_us);
  }
  if (!stroke_rate_updated_us_ || t_us - *stroke_rate_updated_us_ >= 500'000) {  // twice a second
    stroke_rate_updated_us_ = t_us;
    update_stroke_rate();
  }
}

void skater_pipeline::ekf_step(imu_entry& e, std::uint64_t seq, std::int64_t prev_t_us) {
  ekf_.predict(e.t_us, e.f, e.w);
  for (auto& p : passings_)
    if (p.t_us > prev_t_us && p.t_us <= e.t_us) ekf_passing(p);
  e.view = ekf_.view(e.f, e.w);
  e.station_m = ekf_.station_m();
  e.after_init = true;
  if (seq % fix_every == 0) {
    if (e.still_fix)
      still_fix(seq);
    else
      stroke_cycle_fix(seq);
    // On a box the tilt is what the start showed: between loops nothing else sees the gyro's
    // walk about the lateral axis, which tilts gravity into the along-track acceleration.
    if (level_up_dev_) ekf_.fuse_level(*level_up_dev_, box_level_sigma_rad);
    snapshots_.push_back({seq, ekf_, gated_in_row_});
  }
}

void skater_pipeline::still_fix(std::uint64_t seq) {
  // The second up to this sample (a replay near the start of the history may have less).
  Eigen::Vector3d f = Eigen::Vector3d::Zero(), w = Eigen::Vector3d::Zero();
  std::size_t n = 0;
  for (std::uint64_t i = seq + 1; i-- > first_seq_ && entry(i).t_us > entry(seq).t_us - still_us;) {
    f += entry(i).f;
    w += entry(i).w;
    ++n;
  }
  if (n < 10) return;
  ekf_.fuse_still(f / static_cast<double>(n), w / static_cast<double>(n));
}

std::int64_t skater_pipeline::whole_strokes_us() const {
  // A stroke swings the force by ±2 m/s² (and the body's sway repeats every second stroke):
  // over one second the mean is off by up to 0.5 m/s², 3° of tilt. Over whole sway cycles it
  // is the mean motion.
  if (!stroke_rate_hz_) return 2'000'000;
  const double cycle_s = 2.0 / *stroke_rate_hz_;
  const double cycles = std::max(1.0, std::floor(2.5 / cycle_s));
  return static_cast<std::int64_t>(std::min(2.5, cycles * cycle_s) * 1e6);
}

std::size_t skater_pipeline::first_within(std::int64_t span_us) const {
  std::size_t i = imu_.size();
  while (i > 0 && imu_[i - 1].t_us > imu_.back().t_us - span_us) --i;
  return i;
}

fusion::window_speed skater_pipeline::window_speed_terms(std::uint64_t first, std::uint64_t last) {
  // The swing: the speed now less the window's mean, from the strokes alone. The along-track
  // accelerations less their mean, integrated: a constant error (a tilt, a bias) drops out
  // with the mean, so what is left is the swing of ±0.25 m/s, which the current speed has and
  // the window's mean rate and force do not. The mean itself and the window's lag behind now
  // give the trend, which the EKF takes when the acceleration is real.
  fusion::window_speed w;
  if (last <= first) return w;
  const double n = static_cast<double>(last - first + 1);
  for (std::uint64_t i = first; i <= last; ++i) {
    w.mean_along_mps2 += entry(i).view.along_mps2;
    w.lag_s += seconds(entry(last).t_us - entry(i).t_us);
  }
  w.mean_along_mps2 /= n;
  w.lag_s /= n;
  double u = 0, sum_u = 0;
  for (std::uint64_t i = first; i <= last; ++i) {
    if (i > first) u += (entry(i).view.along_mps2 - w.mean_along_mps2) * seconds(entry(i).t_us - entry(i - 1).t_us);
    sum_u += u;
  }
  w.swing_now_mps = u - sum_u / n;
  return w;
}

void skater_pipeline::stroke_cycle_fix(std::uint64_t seq) {
  const double cycle_s = stroke_rate_hz_ ? std::clamp(2.0 / *stroke_rate_hz_, 0.8, 2.5) : default_cycle_s;
  const imu_entry& last = entry(seq);
  const std::int64_t from_us = last.t_us - static_cast<std::int64_t>(cycle_s * 1e6);
  fusion::stroke_means m;
  std::size_t n = 0;
  double station_start = last.station_m;
  for (std::uint64_t i = seq + 1; i-- > first_seq_;) {
    const imu_entry& e = entry(i);
    if (e.t_us <= from_us) break;
    if (!e.after_init) return;  // the window must lie wholly in the EKF's frame
    m.cross_mps2 += e.view.cross_mps2;
    m.vertical_mps2 += e.view.vertical_mps2;
    m.yaw_rate_rad_s += e.view.yaw_rate_rad_s;
    m.cross_th += e.view.cross_th;
    m.cross_ba += e.view.cross_ba;
    m.vertical_th += e.view.vertical_th;
    m.vertical_ba += e.view.vertical_ba;
    m.tangent_dev += e.view.tangent_dev;
    station_start = e.station_m;
    ++n;
  }
  if (n == 0) return;
  const double covered_s = seconds(last.t_us - entry(seq + 1 - n).t_us) + 0.01;
  // Gaps in the window (lost datagrams, a stall): at least 25 samples a second (SensorLog
  // streams 100 Hz; some phones 30–50 Hz).
  if (covered_s < 0.9 * cycle_s || static_cast<double>(n) < 25.0 * cycle_s) return;
  const double inv = 1.0 / static_cast<double>(n);
  m.cross_mps2 *= inv;
  m.vertical_mps2 *= inv;
  m.yaw_rate_rad_s *= inv;
  m.cross_th *= inv;
  m.cross_ba *= inv;
  m.vertical_th *= inv;
  m.vertical_ba *= inv;
  m.tangent_dev *= inv;
  m.station_start_m = station_start;
  m.speed = window_speed_terms(seq + 1 - n, seq);
  ekf_.fuse_stroke_means(m);
}

void skater_pipeline::ekf_passing(passing_input& p) {
  if (p.landmark) {
    // A curve's start or end: the yaw rate steps only there, and the detector took the one
    // within 25 m, so a filter that disagrees more than its gate has lost the station (it
    // was still "on the straight" while the skater turned): it is fused with a variance as
    // large as the disagreement, which moves the station most of the way.
    p.used = ekf_.fuse_passing(p.t_us, p.s_m, p.sigma_m, false) || ekf_.fuse_passing(p.t_us, p.s_m, p.sigma_m, true, true);
    return;
  }
  // Two gated passings in a row mean the filter, not the loops, is wrong: the next is obeyed.
  p.used = ekf_.fuse_passing(p.t_us, p.s_m, p.sigma_m, gated_in_row_ >= 2);
  gated_in_row_ = p.used ? 0 : gated_in_row_ + 1;
}

// ---- before the EKF: learning the mounting from the data ---------------------------------------

void skater_pipeline::pre_align(imu_entry& e, double dt, std::uint64_t seq) {
  dt = std::clamp(dt, 0.0, 0.05);
  if (!levelled_) {
    q_level_ = Eigen::Quaterniond::FromTwoVectors(e.f, Eigen::Vector3d::UnitZ());
    levelled_ = true;
  }
  const Eigen::Vector3d w = e.w - gyro_bias_;
  q_level_ = (q_level_ * gyro_turn(w, dt)).normalized();
  if (still_long(e.t_us) && seq % fix_every == 0) {
    // At rest: the gyro shows its bias and the accelerometer shows up (level the frame).
    Eigen::Vector3d f = Eigen::Vector3d::Zero(), wm = Eigen::Vector3d::Zero();
    const std::size_t from = first_within(still_us);
    for (std::size_t i = from; i < imu_.size(); ++i) {
      f += imu_[i].f;
      wm += imu_[i].w;
    }
    gyro_bias_ = wm / static_cast<double>(imu_.size() - from);
    gyro_bias_from_rest_ = true;
    q_level_ = (Eigen::Quaterniond::FromTwoVectors(q_level_ * f, Eigen::Vector3d::UnitZ()) * q_level_).normalized();
  }
  e.level_accel = q_level_ * e.f + fusion::skater_ekf::gravity();
  // The direction of travel turns with the phone's mean heading, twice low-passed: the body's
  // heading swings with each stride (following it, the EKF of the simulator's starts began
  // with the heading 12.7° off, against 0.3°). It lags 0.7 s of a turn; a start is on a straight.
  heading_rad_ += (q_level_ * w).z() * dt;
  const double k = std::min(1.0, dt / heading_lowpass_s);
  heading_lp1_rad_ += k * (heading_rad_ - heading_lp1_rad_);
  const double mean_turn = k * (heading_lp1_rad_ - heading_lp2_rad_);
  heading_lp2_rad_ += mean_turn;
  if (forward_yaw_rad_) *forward_yaw_rad_ += mean_turn;
  if (push_start_us_) {
    const Eigen::Vector3d a = horizontal(e.level_accel);
    if (!push_done_) {
      push_dv_ += a * dt;
      push_distance_m_ += push_dv_.norm() * dt;
      if (e.t_us - *push_start_us_ >= push_us) push_done_ = true;
      if (push_done_ && push_dv_.norm() > 0.5) {
        forward_yaw_rad_ = std::atan2(push_dv_.y(), push_dv_.x());  // the first pushes go forward
        push_speed_mps_ = push_dv_.norm();
      }
    } else if (push_speed_mps_ && forward_yaw_rad_) {
      const Eigen::Vector3d fwd(std::cos(*forward_yaw_rad_), std::sin(*forward_yaw_rad_), 0);
      push_speed_mps_ = std::max(0.0, *push_speed_mps_ + fwd.dot(a) * dt);
      push_distance_m_ += *push_speed_mps_ * dt;
    }
  }
  e.station_m = push_distance_m_;
}

void skater_pipeline::try_init(std::int64_t t_us) {
  if (!loops_.initialized()) return;
  fusion::track_filter lf = loops_;
  lf.predict_to(t_us);
  double s = lf.distance_m(), sigma_s = lf.sigma_pos_m();
  // After a standing start the pushes were integrated: the station is the last passing's plus
  // the distance since it (the loops filter knows no speed yet after one passing).
  if (push_speed_mps_ && latest_passing_ && push_done_) {
    for (std::size_t i = imu_.size(); i-- > 0;) {
      if (imu_[i].t_us > latest_passing_->t_us) continue;
      if (i + 1 == imu_.size()) break;
      const double since_m = push_distance_m_ - imu_[i].station_m;
      s = s - track_->circular_diff(track_->wrap(s), latest_passing_->s_m + since_m);
      sigma_s = 0.5 + 0.05 * since_m;
      break;
    }
  }
  if (!push_speed_mps_) {
    init_moving(lf);
    return;
  }
  if (!forward_yaw_rad_ || sigma_s > 4.0) return;
  fusion::skater_ekf::start st;
  st.t_us = t_us;
  st.s_m = s;
  st.sigma_s_m = std::max(0.5, sigma_s);
  st.v_mps = *push_speed_mps_;
  st.sigma_v_mps = 0.3 + 0.05 * st.v_mps;
  const double yaw_offset = track_->at(s).heading_rad - *forward_yaw_rad_;
  st.q_world_phone = Eigen::Quaterniond(Eigen::AngleAxisd(yaw_offset, Eigen::Vector3d::UnitZ())) * q_level_;
  st.sigma_yaw_rad = 0.1;
  st.sigma_tilt_rad = 0.03;  // levelled at rest before the start
  st.gyro_bias = gyro_bias_;
  st.sigma_gyro_bias = gyro_bias_from_rest_ ? gyro_bias_sigma_rest : gyro_bias_sigma_phone;
  start_ekf(st);
}

void skater_pipeline::init_moving(const fusion::track_filter& lf) {
  // A phone that joins a skater already under way: in the middle of a curve the body turns
  // about the vertical at a steady rate and leans steadily, so over whole stroke cycles the
  // mean rate in the device frame points up and the mean force, less its vertical part,
  // points to the centre. That is the attitude (the heading from the track at the station),
  // and the speed is force / rate, the radius speed / rate. No levelling on the move needed.
  if (lf.speed_mps() < 3.0 || imu_.size() < 2) return;
  const std::int64_t window_us = whole_strokes_us();
  const std::int64_t now_us = imu_.back().t_us;
  // The station comes from what is surest: the curve's end just seen in the gyro (the window
  // then ends before it), its start (the window begins a second after it: the body leans in
  // over most of a second, and the roll would tilt the mean rate), or the loops when they are
  // sure and the whole window lies inside the curve. Far from the last loop the loops filter
  // is metres off: in the outer lane it runs 14 % ahead through a curve.
  enum class anchor { exit, entry, loops } how;
  std::int64_t end_us = now_us;
  if (curve_exit_us_ && now_us - *curve_exit_us_ < 2'000'000) {
    how = anchor::exit;
    // The window as early in the curve as the history keeps (a second after its start, which
    // was at least the curve's length at the loops' speed before its end): the EKF starts
    // there and runs through the rest of the curve, whose turn shows it the tilt and the gyro's
    // bias. Started at the curve's end, it met the straight with both unknown (0.5 °/s about
    // the lateral axis is 1.9 m/s of speed after 7 s).
    const double curve_m = track_->lap_m() / 2 - track_->straight_m();
    const std::int64_t entry_us = last_entry_us_ ? *last_entry_us_ : *curve_exit_us_ - static_cast<std::int64_t>(0.9e6 * curve_m / lf.speed_mps());
    const std::int64_t earliest_us = std::max(entry_us + 1'000'000, imu_.front().t_us);
    end_us = std::min(*curve_exit_us_ - 300'000, earliest_us + window_us);
    if (end_us - window_us < entry_us + 1'000'000) return;
  } else if (turning_.value_or(false) && curve_entry_us_ && now_us - window_us > *curve_entry_us_ + 1'000'000) {
    how = anchor::entry;
  } else if (turning_.value_or(false) && lf.sigma_pos_m() <= 4.0) {
    how = anchor::loops;
    const auto seg = track_->segment_at(lf.distance_m());
    const double w = track_->wrap(lf.distance_m()), margin_m = 5.0 + 2 * lf.sigma_pos_m();
    if (!seg.curve || w - lf.speed_mps() * seconds(window_us) < seg.start_m + margin_m || w > seg.end_m - margin_m) return;
  } else {
    return;
  }
  if (end_us - window_us < imu_.front().t_us) return;  // the window is no longer kept
  std::size_t end = imu_.size();
  while (end > 0 && imu_[end - 1].t_us > end_us) --end;
  std::size_t from = end;
  while (from > 0 && imu_[from - 1].t_us > end_us - window_us) --from;
  const std::size_t n = end - from;
  if (static_cast<double>(n) < 25.0 * seconds(window_us)) return;
  // The body's sway swings the rate by ±0.3 rad/s: without a stroke rate to make the window
  // whole sway cycles, only a steady turn (a glide) gives the mean.
  if (!stroke_rate_hz_) {
    Eigen::Vector3d w_mean = Eigen::Vector3d::Zero();
    for (std::size_t i = from; i < end; ++i) w_mean += imu_[i].w - gyro_bias_;
    w_mean /= static_cast<double>(n);
    double spread = 0;
    for (std::size_t i = from; i < end; ++i) spread += (imu_[i].w - gyro_bias_ - w_mean).squaredNorm();
    if (std::sqrt(spread / static_cast<double>(n)) > 0.05) return;
  }
  // Everything in the device frame at the window's middle, turned there with the gyro. Over
  // whole sway cycles the body comes back to the same lean and sway, turned about the
  // vertical: the rotation from the window's start to its end is the turn, its axis the
  // vertical. (The mean rate is not: the lean swings with the strokes' lateral push, in step
  // with the sway, and the two make a mean rate off the vertical; so does the mean force.)
  const std::size_t mid = from + n / 2;
  std::vector<Eigen::Matrix3d> mid_from(n);  // device at mid ← device at sample from + k
  mid_from[mid - from].setIdentity();
  for (std::size_t i = mid + 1; i < end; ++i)
    mid_from[i - from] = mid_from[i - 1 - from] * gyro_turn(imu_[i].w - gyro_bias_, seconds(imu_[i].t_us - imu_[i - 1].t_us)).toRotationMatrix();
  for (std::size_t i = mid; i-- > from;)
    mid_from[i - from] = mid_from[i + 1 - from] * gyro_turn(imu_[i + 1].w - gyro_bias_, seconds(imu_[i + 1].t_us - imu_[i].t_us)).toRotationMatrix().transpose();
  const Eigen::AngleAxisd turn(mid_from[n - 1] * mid_from[0].transpose());
  const double rate = turn.angle() / seconds(imu_[end - 1].t_us - imu_[from].t_us);
  const double r_line = track_->line_radius_m();
  if (rate < 0.5 * lf.speed_mps() / (r_line + 8.0) || rate > 1.5 * lf.speed_mps() / r_line) return;  // not turning steadily
  const Eigen::Vector3d up_dev = turn.axis();  // counter-clockwise: the turn is about up
  // The force of each sample, in the middle's frame and its turn about the vertical since
  // undone: the world-frame force in the track frame of the middle. Its mean is gravity and
  // the centripetal force.
  Eigen::Vector3d f_mean = Eigen::Vector3d::Zero();
  for (std::size_t i = from; i < end; ++i) {
    const double turn_rad = rate * seconds(imu_[i].t_us - imu_[mid].t_us);
    f_mean += Eigen::AngleAxisd(-turn_rad, up_dev) * (mid_from[i - from] * imu_[i].f);
  }
  f_mean /= static_cast<double>(n);
  if (std::abs(f_mean.dot(up_dev) - gravity_mps2) > 1.5) return;
  const Eigen::Vector3d across = f_mean - f_mean.dot(up_dev) * up_dev;
  const double centripetal = across.norm();
  const double v = centripetal / rate, radius = v / rate;
  if (centripetal < 2.0 || v < 3.0 || v > 20.0 || std::abs(v - lf.speed_mps()) > 3.0) return;
  const double curve_rate_mps = v * r_line / radius;  // station rate in the curve

  // The station at the window's middle (for the heading there) and at its last sample, where
  // the EKF starts.
  const double mid_to_end_s = seconds(imu_[end - 1].t_us - imu_[mid].t_us);
  double s_mid = 0, s_start = 0, sigma_s = 0;
  const double straight = track_->straight_m(), curve = track_->lap_m() / 2 - straight;
  // The curve start or end nearest to where the loops had the skater at time t (curve starts
  // lie half a lap apart): the loops' station then plus how far it is off.
  const auto nearest = [&](bool start, std::int64_t t_us) {
    const double s_then = lf.distance_m() - lf.speed_mps() * seconds(now_us - t_us);
    double best = 1e9;
    for (double mark : start ? std::array{straight, 2 * straight + curve} : std::array{straight + curve, 0.0}) {
      const double d = track_->circular_diff(mark, track_->wrap(s_then));
      if (std::abs(d) < std::abs(best)) best = d;
    }
    return std::abs(best) < 60.0 ? std::optional(s_then + best) : std::nullopt;
  };
  if (how == anchor::exit) {
    const auto exit_m = nearest(false, *curve_exit_us_);
    if (!exit_m) return;
    s_mid = *exit_m - curve_rate_mps * seconds(*curve_exit_us_ - imu_[mid].t_us);
    s_start = *exit_m - curve_rate_mps * seconds(*curve_exit_us_ - imu_[end - 1].t_us);
    sigma_s = 1.5;
  } else if (how == anchor::entry) {
    const auto entry_m = nearest(true, *curve_entry_us_);
    if (!entry_m) return;
    const double along_m = curve_rate_mps * seconds(now_us - *curve_entry_us_);
    if (along_m > curve - 5.0) return;  // past the curve's end by now
    s_start = *entry_m + along_m;
    s_mid = s_start - curve_rate_mps * mid_to_end_s;
    sigma_s = 1.0 + 0.05 * along_m;
  } else {
    s_start = lf.distance_m();
    s_mid = s_start - curve_rate_mps * mid_to_end_s;
    sigma_s = lf.sigma_pos_m();
  }
  // The attitude at the window's middle, then the gyro from there to the window's last
  // sample, which carries the sway of the body too.
  const Eigen::Vector3d centre_dev = across / centripetal, tangent_dev = centre_dev.cross(up_dev);
  const double psi = track_->at(s_mid).heading_rad;
  Eigen::Matrix3d world, device;
  world << std::cos(psi), -std::sin(psi), 0, std::sin(psi), std::cos(psi), 0, 0, 0, 1;
  device.col(0) = tangent_dev;
  device.col(1) = centre_dev;
  device.col(2) = up_dev;
  Eigen::Quaterniond q(world * device.transpose());
  for (std::size_t i = mid + 1; i < end; ++i) q = (q * gyro_turn(imu_[i].w - gyro_bias_, seconds(imu_[i].t_us - imu_[i - 1].t_us))).normalized();
  fusion::skater_ekf::start st;
  st.t_us = imu_[end - 1].t_us;
  st.s_m = s_start;
  st.sigma_s_m = std::max(0.5, sigma_s);
  st.v_mps = v;
  st.sigma_v_mps = 0.5;
  st.l_m = std::clamp(radius - r_line, 0.0, 6.0);
  st.sigma_l_m = 1.5;
  st.q_world_phone = q;
  st.sigma_tilt_rad = 0.03;  // the rate's direction is off by bias / rate: ~1°
  st.sigma_yaw_rad = 0.06;
  st.gyro_bias = gyro_bias_;
  st.sigma_gyro_bias = gyro_bias_from_rest_ ? gyro_bias_sigma_rest : gyro_bias_sigma_phone;
  start_ekf(st, first_seq_ + (end - 1));
}

void skater_pipeline::add_gyro_station_step(std::int64_t t_us, double m) {
  gyro_station_steps_.push_back({t_us, m});
  gyro_station_m_ += m;
}

void skater_pipeline::drop_gyro_station_steps(std::int64_t before_us) {
  while (!gyro_station_steps_.empty() && gyro_station_steps_.front().first < before_us) {
    gyro_station_m_ -= gyro_station_steps_.front().second;
    gyro_station_steps_.pop_front();
  }
  if (gyro_station_steps_.empty()) gyro_station_m_ = 0;  // no rounding left over
}

void skater_pipeline::start_ekf(const fusion::skater_ekf::start& st, std::optional<std::uint64_t> at_seq) {
  ekf_.init(st);
  // A box's level is its first attitude's (levelled at rest, or from a curve's mean force);
  // restarts keep it.
  if (carrier_ == config::carrier::box && !level_up_dev_) level_up_dev_ = st.q_world_phone.conjugate() * Eigen::Vector3d::UnitZ();
  gyro_station_steps_.clear();
  gyro_station_m_ = 0;
  path_offset_m_ = st.s_m;
  gated_in_row_ = 0;
  const std::uint64_t seq = at_seq.value_or(seq_ - 1);
  entry(seq).after_init = true;
  entry(seq).station_m = st.s_m;
  snapshots_.push_back({seq, ekf_, 0});
  // Started at an earlier sample: the ones since, and the passings among them, are replayed.
  if (seq + 1 < seq_) {
    for (const auto& p : loops_inputs_)
      if (p.t_us > st.t_us) insert_passing({p.t_us, p.s_m, p.sigma_m});
    replay_after(seq);
  }
}

void skater_pipeline::insert_passing(const passing_input& in) {
  passings_.insert(std::upper_bound(passings_.begin(), passings_.end(), in.t_us,
                                    [](std::int64_t t, const passing_input& x) { return t < x.t_us; }),
                   in);
}

void skater_pipeline::replay_after(std::uint64_t seq) {
  for (std::uint64_t i = seq + 1; i < seq_; ++i) ekf_step(entry(i), i, entry(i - 1).t_us);
}

void skater_pipeline::guard_against_divergence(std::int64_t t_us) {
  // The loops alone are never far wrong just after a passing: an EKF that disagrees with them
  // by more than a lane's worth of station or 3 m/s has lost the skater (a phone knocked in
  // its pouch, a bias it could not separate). It restarts from the loops, keeping its attitude.
  if (!loops_.initialized()) return;
  fusion::track_filter lf = loops_;
  lf.predict_to(t_us);
  const double ds = track_->circular_diff(track_->wrap(ekf_.station_m()), track_->wrap(lf.distance_m()));
  const double dv = ekf_.speed_mps() - lf.speed_mps();
  const bool loops_sure = lf.sigma_pos_m() < 3.0 && lf.sigma_speed_mps() < 2.0;
  // Far apart beyond both uncertainties (long stretches without a loop): the EKF stopped or
  // raced off while the loops keep seeing the skater go round.
  const bool apart = std::abs(dv) > 3 * std::hypot(lf.sigma_speed_mps(), ekf_.sigma(fusion::skater_ekf::V)) + 3.0 ||
                     std::abs(ds) > 3 * std::hypot(lf.sigma_pos_m(), ekf_.sigma(fusion::skater_ekf::S)) + 12.0;
  // An EKF that has the skater standing for 2 s while the phone does not rest and the loops
  // see her going round has lost her, however wide its own sigmas have grown meanwhile (a
  // pushed box ran down to 0 m/s over 12 s, its sigmas with it, and stayed there).
  const bool standing = ekf_.speed_mps() < 1.0 && !still_since_us_ && lf.speed_mps() > 3.0;
  if (!standing) ekf_standing_since_us_.reset();
  else if (!ekf_standing_since_us_) ekf_standing_since_us_ = t_us;
  const bool lost_standing = ekf_standing_since_us_ && t_us - *ekf_standing_since_us_ >= 2'000'000;
  if (!(loops_sure && (std::abs(ds) > 12.0 || std::abs(dv) > 4.0)) && !apart && !lost_standing) return;
  ekf_standing_since_us_.reset();
  fusion::skater_ekf::start st;
  st.t_us = ekf_.time_us();
  st.s_m = ekf_.station_m() - ds;
  st.sigma_s_m = std::max(0.5, lf.sigma_pos_m());
  st.v_mps = lf.speed_mps();
  st.sigma_v_mps = lf.sigma_speed_mps();
  st.l_m = ekf_.lateral_m();
  st.q_world_phone = ekf_.attitude();
  st.sigma_yaw_rad = 0.2;
  st.sigma_tilt_rad = 0.06;  // whatever misled it may sit in the attitude and biases too
  st.gyro_bias = ekf_.gyro_bias();
  st.sigma_gyro_bias = 0.008;
  path_offset_m_ += ekf_.path_m() - ds;
  ekf_.init(st);
  ++ekf_restarts_;
  snapshots_.push_back({seq_ - 1, ekf_, 0});
}

// ---- stroke rate ------------------------------------------------------------------------------

void skater_pipeline::update_stroke_rate() {
  // Strokes swing the speed once per push: the force repeats with the stroke period.
  // Autocorrelation over the last 2.5 s, resampled in time at 50 Hz (the sample at or before
  // each 20 ms step back from the newest), whatever rate the phone streams at (every second
  // sample was 50 Hz only for a 100 Hz phone).
  constexpr std::size_t n = 125;                  // 2.5 s at 50 Hz (within the 10 s of samples kept)
  constexpr std::int64_t step_us = 20'000;        // 50 Hz
  const std::int64_t newest_us = imu_.back().t_us;
  if (imu_.size() < 2 || imu_.front().t_us > newest_us - static_cast<std::int64_t>(n - 1) * step_us) {
    stroke_rate_hz_.reset();
    return;
  }
  if (ekf_.initialized() && ekf_.speed_mps() < 3.0) {
    stroke_rate_hz_.reset();
    return;
  }
  // After the EKF starts: the along-track force. Before, the device-frame force as a vector,
  // with the mean over the second around each sample taken off (entering and leaving a curve
  // turns it by 6 m/s²), and at each lag the direction that repeats best (a generalised
  // eigenproblem): the lateral zig-zag of the strokes repeats every second stroke, and in a
  // sum over the axes it cancels the along-track swing.
  std::array<const imu_entry*, n> at{};
  for (std::size_t k = imu_.size() - 1, i = n; i-- > 0;) {
    const std::int64_t t_us = newest_us - static_cast<std::int64_t>(n - i) * step_us + step_us / 2;
    while (k > 0 && imu_[k].t_us > t_us) --k;
    at[i] = &imu_[k];
  }
  std::array<Eigen::Vector3d, n> x{};
  const bool along = at[0]->after_init;
  for (std::size_t i = 0; i < n; ++i) x[i] = along ? Eigen::Vector3d(at[i]->view.along_mps2, 0, 0) : at[i]->f;
  if (!along) {
    constexpr std::size_t half = 25;  // 0.5 s at 50 Hz
    std::array<Eigen::Vector3d, n> trend{};
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t a = i >= half ? i - half : 0, b = std::min(n, i + half + 1);
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      for (std::size_t j = a; j < b; ++j) sum += x[j];
      trend[i] = sum / static_cast<double>(b - a);
    }
    for (std::size_t i = 0; i < n; ++i) x[i] -= trend[i];
  }
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& v : x) mean += v;
  mean /= n;
  Eigen::Matrix3d c0 = Eigen::Matrix3d::Zero();
  for (auto& v : x) {
    v -= mean;
    c0 += v * v.transpose();
  }
  const double var = c0.trace();
  if (var < n * 0.25) {  // < 0.5 m/s² rms: no strokes
    stroke_rate_hz_.reset();
    return;
  }
  c0 += Eigen::Matrix3d::Identity() * (1e-3 * var);  // a direction without motion stays defined
  // Lags 0.34–0.84 s at 50 Hz: 1.2–2.9 strokes/s.
  std::array<double, 45> r{};
  for (std::size_t lag = 17; lag < 43; ++lag) {
    Eigen::Matrix3d c = Eigen::Matrix3d::Zero();
    for (std::size_t i = lag; i < n; ++i) c += x[i] * x[i - lag].transpose();
    c = 0.5 * (c + c.transpose()) * (static_cast<double>(n) / static_cast<double>(n - lag));
    if (along) {
      r[lag] = c(0, 0) / c0(0, 0);
    } else {
      Eigen::GeneralizedSelfAdjointEigenSolver<Eigen::Matrix3d> solver(c, c0, Eigen::EigenvaluesOnly);
      r[lag] = solver.eigenvalues().maxCoeff();
    }
  }
  std::size_t best = 0;
  for (std::size_t lag = 18; lag < 42; ++lag)
    if (r[lag] > r[lag - 1] && r[lag] >= r[lag + 1] && (best == 0 || r[lag] > r[best])) best = lag;
  if (best == 0 || r[best] < 0.3) {
    stroke_rate_hz_.reset();
    return;
  }
  const double denom = r[best - 1] - 2 * r[best] + r[best + 1];
  const double shift = denom < 0 ? 0.5 * (r[best - 1] - r[best + 1]) / denom : 0.0;
  stroke_rate_hz_ = 50.0 / (static_cast<double>(best) + std::clamp(shift, -0.5, 0.5));
}

// ---- passings ----------------------------------------------------------------------------------

bool skater_pipeline::loops_insert(const passing_input& in) {
  auto pos = std::upper_bound(loops_inputs_.begin(), loops_inputs_.end(), in.t_us,
                              [](std::int64_t t, const passing_input& x) { return t < x.t_us; });
  const auto index = static_cast<std::size_t>(pos - loops_inputs_.begin());
  loops_ = index == 0 ? fusion::track_filter(*track_) : loops_after_[index - 1];
  loops_inputs_.insert(pos, in);
  loops_after_.erase(loops_after_.begin() + static_cast<std::ptrdiff_t>(index), loops_after_.end());
  bool used = false;
  for (std::size_t i = index; i < loops_inputs_.size(); ++i) {
    const auto& p = loops_inputs_[i];
    bool ok;
    if (!loops_.initialized()) {
      loops_.init(p.t_us, p.s_m);
      ok = true;
    } else {
      ok = loops_.fuse_passing(p.t_us, p.s_m, p.sigma_m);
    }
    if (i == index) used = ok;
    loops_after_.push_back(loops_);
  }
  // Keep every passing of the last history_us and the one before them: the state after it is
  // where a late passing within the history rewinds to (without it, passings 5-8 s apart left
  // one entry, and a late one restarted the filter from nothing).
  const std::int64_t newest = loops_inputs_.back().t_us;
  while (loops_inputs_.size() > 2 && loops_inputs_[1].t_us < newest - history_us) {
    loops_inputs_.pop_front();
    loops_after_.pop_front();
  }
  return used;
}

skater_pipeline::passing_result skater_pipeline::add_passing(std::int64_t t_us, double s_m, double sigma_m) {
  const passing_input in{t_us, s_m, sigma_m};
  // Older than the history: the states it should have changed are gone (counted by the caller).
  const std::int64_t newest_us = std::max(last_imu_us_.value_or(t_us), last_passing_us_.value_or(t_us));
  const bool loops_too_old = loops_.initialized() && t_us < newest_us - history_us;
  const bool loops_was_initialised = loops_.initialized();
  const bool loops_used = loops_too_old ? false : loops_insert(in);
  last_passing_us_ = std::max(last_passing_us_.value_or(t_us), t_us);
  if (!latest_passing_ || t_us > latest_passing_->t_us) latest_passing_ = in;
  drop_gyro_station_steps(latest_passing_->t_us + 1);  // the loops have the skater from here

  if (!ekf_.initialized()) {
    if (loops_too_old) return passing_result::too_old;
    if (!loops_was_initialised) return passing_result::initialised;
    return loops_used ? passing_result::accepted : passing_result::gated;
  }
  return ekf_insert(in);
}

skater_pipeline::passing_result skater_pipeline::ekf_insert(const passing_input& in) {
  const std::int64_t t_us = in.t_us;
  if (snapshots_.empty() || t_us <= snapshots_.front().ekf.time_us()) return passing_result::too_old;
  insert_passing(in);
  if (t_us > ekf_.time_us()) return passing_result::accepted;  // fused when the samples reach it
  // Rewind to the last snapshot before the passing and replay the samples after it.
  auto snap = std::find_if(snapshots_.rbegin(), snapshots_.rend(), [&](const snapshot& s) { return s.ekf.time_us() < t_us; });
  ekf_ = snap->ekf;
  gated_in_row_ = snap->gated_in_row;
  const std::uint64_t snapshot_seq = snap->seq;
  snapshots_.erase(snap.base(), snapshots_.end());
  replay_after(snapshot_seq);
  for (const auto& p : passings_)
    if (p.t_us == t_us && p.s_m == in.s_m) return p.used ? passing_result::accepted : passing_result::gated;
  return passing_result::gated;
}

std::optional<skater_pipeline::turn_event> skater_pipeline::detect_turn(std::uint64_t seq) {
  // Where a curve begins and ends the yaw rate steps between 0 and v/(R+l): over a stroke
  // cycle its mean crosses the middle 0.6 window after the step. With the EKF running that is
  // the rate about the vertical; before it, the size of the mean rate in the device frame
  // (over whole cycles the sway cancels and only the turn is left), against the loops' speed.
  const double cycle_s = stroke_rate_hz_ ? std::clamp(2.0 / *stroke_rate_hz_, 0.8, 2.5) : default_cycle_s;
  const imu_entry& last = entry(seq);
  const std::int64_t from_us = last.t_us - static_cast<std::int64_t>(cycle_s * 1e6);
  const bool with_ekf = ekf_.initialized();
  double sum = 0;
  Eigen::Vector3d w_device = Eigen::Vector3d::Zero(), f_device = Eigen::Vector3d::Zero();
  std::size_t n = 0;
  for (std::uint64_t i = seq + 1; i-- > first_seq_;) {
    const imu_entry& e = entry(i);
    if (e.t_us <= from_us || (with_ekf && !e.after_init)) break;
    sum += e.view.yaw_rate_rad_s;
    w_device += e.w - gyro_bias_;
    f_device += e.f;
    ++n;
  }
  // The window's mean speed (the EKF's current one has the stroke swing in it).
  const double swing = with_ekf && n >= 2 ? window_speed_terms(seq + 1 - n, seq).swing_now_mps : 0.0;
  const double v = with_ekf ? ekf_.speed_mps() - swing : loops_.initialized() ? loops_.speed_mps() : 0.0;
  if (static_cast<double>(n) < 25.0 * cycle_s || v < 3.0 || f_device.norm() < 1e-6) {
    turning_.reset();
    return std::nullopt;
  }
  const double curve_rate = v / (track_->line_radius_m() + (with_ekf ? ekf_.lateral_m() : 2.0));
  // Before the EKF the vertical is not known, but the mean force is the resultant through the
  // blade, leaned by atan(v²/(R g)) from it in a curve: the turn about the vertical shows on it
  // by the lean's cosine, and the roll of leaning in and out does not show at all.
  const double lean_cos = gravity_mps2 / std::hypot(gravity_mps2, v * curve_rate);
  const double mean = with_ekf ? sum / static_cast<double>(n)
                               : w_device.dot(f_device.normalized()) / static_cast<double>(n) / lean_cos;
  turn_rate_rad_s_ = mean;
  const double ratio = mean / curve_rate;
  const bool was = turning_.value_or(ratio > 0.5);
  const bool now = was ? ratio > 0.4 : ratio > 0.6;
  // A curve lasts 6 s and a straight 8 s: a state held for less is the sway of the strokes
  // (at a start the window is short and the yaw rate small), not a curve's end.
  if (!turning_ && !turning_since_us_) turning_since_us_ = last.t_us;  // kept through gaps
  const bool held = last.t_us - *turning_since_us_ >= 2'000'000;
  if (now != was) turning_since_us_ = last.t_us;
  std::optional<turn_event> event;
  if (turning_ && now != was && prev_turn_ratio_ && held) {
    const double threshold = was ? 0.4 : 0.6;
    const double frac = std::clamp((threshold - *prev_turn_ratio_) / (ratio - *prev_turn_ratio_), 0.0, 1.0);
    const double t_cross_s = seconds(last.t_us) - 0.1 * (1 - frac);
    event = turn_event{static_cast<std::int64_t>((t_cross_s - 0.6 * cycle_s) * 1e6), now};
  }
  turning_ = now;
  prev_turn_ratio_ = ratio;
  return event;
}

void skater_pipeline::detect_curve_landmarks(std::uint64_t seq) {
  // Each curve start and end is a line across the track at a known station, like a loop
  // (four more per lap, where no loop may be).
  const auto turn = detect_turn(seq);
  if (!turn) return;
  // The station the filter had then, and the nearest curve start (entry) or end (exit).
  double s_then = ekf_.station_m();
  for (std::uint64_t i = seq + 1; i-- > first_seq_;)
    if (entry(i).t_us <= turn->t_us) {
      s_then = entry(i).station_m;
      break;
    }
  const double straight = track_->straight_m(), curve = track_->lap_m() / 2 - straight;
  const double entries[] = {straight, 2 * straight + curve}, exits[] = {straight + curve, 0.0};
  // Measured on the simulator against the truth: 0.2–0.6 m rms (the detector's step time),
  // with the skater taking the curve on its line. Real skaters may start turning a little
  // before it; 0.7 m leaves them room.
  constexpr double landmark_sigma_m = 0.7;
  for (double mark : turn->entry ? entries : exits) {
    if (std::abs(track_->circular_diff(mark, track_->wrap(s_then))) < 25.0) {
      ekf_insert({turn->t_us, mark, landmark_sigma_m, false, true});
      ++curve_landmarks_;
      break;
    }
  }
}

skater_state skater_pipeline::state_at(std::int64_t t_us) const {
  if (ekf_.initialized()) {
    const double dt = std::max(0.0, seconds(t_us - ekf_.time_us()));
    skater_state st;
    st.t_us = std::max(t_us, ekf_.time_us());
    st.station_m = ekf_.station_m() + ekf_.station_rate_mps() * dt;
    st.lateral_m = ekf_.lateral_m();
    st.path_m = path_offset_m_ + ekf_.path_m() + ekf_.speed_mps() * dt;
    st.speed_mps = ekf_.speed_mps();
    const double sigma_s = ekf_.sigma(fusion::skater_ekf::S), sigma_v = ekf_.sigma(fusion::skater_ekf::V);
    st.sigma_pos_m = std::hypot(std::hypot(sigma_s, sigma_v * dt), ekf_.sigma(fusion::skater_ekf::L));
    st.sigma_speed_mps = sigma_v;
    st.imu = true;
    return st;
  }
  fusion::track_filter f = loops_;
  f.predict_to(t_us);
  skater_state st;
  st.t_us = std::max(t_us, f.time_us());
  // A phone before its EKF starts: the curves' station rate from the gyro since the last passing.
  st.station_m = st.path_m = f.distance_m() + gyro_station_m_;
  st.speed_mps = f.speed_mps();
  st.sigma_pos_m = f.sigma_pos_m();
  st.sigma_speed_mps = f.sigma_speed_mps();
  return st;
}

}  // namespace rinknav::core
