#include "server/fusion/moving_alignment.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

#include "protocol/units.hpp"
#include "server/fusion/start_alignment.hpp"

namespace rinknav::fusion {

namespace {

enum class anchor { exit, entry, loops };

struct window {
  anchor how;
  std::int64_t end_us;
  std::uint64_t from, end;  ///< [from, end) in sequence numbers
};

/// The window of whole stroke cycles to fit, and what places it. Far from the last loop the
/// loops filter is metres off: in the outer lane it runs 14 % ahead through a curve.
std::optional<window> choose_window(const moving_input& in, const track& trk, const moving_params& p) {
  const imu_history& h = *in.history;
  const track_filter& lf = *in.loops;
  const turn_detector& turns = *in.turns;
  const std::int64_t window_us = in.whole_strokes_us;
  const std::int64_t now_us = h.newest().t_us;
  window w{};
  w.end_us = now_us;
  const auto exit_us = turns.curve_exit_us(), entry_us = turns.curve_entry_us();
  if (exit_us && now_us - *exit_us < p.exit_recent_us) {
    w.how = anchor::exit;
    // The window as early in the curve as the history keeps (a second after its start, which
    // was at least the curve's length at the loops' speed before its end): the EKF starts
    // there and runs through the rest of the curve, whose turn shows it the tilt and the gyro's
    // bias. Started at the curve's end, it met the straight with both unknown (0.5 °/s about
    // the lateral axis is 1.9 m/s of speed after 7 s).
    const std::int64_t began_us =
        turns.last_entry_us()
            ? *turns.last_entry_us()
            : *exit_us - static_cast<std::int64_t>(p.entry_time_factor * 1e6 * trk.curve_m() / lf.speed_mps());
    const std::int64_t earliest_us = std::max(began_us + p.lean_in_us, h.oldest().t_us);
    w.end_us = std::min(*exit_us - p.exit_margin_us, earliest_us + window_us);
    if (w.end_us - window_us < began_us + p.lean_in_us) return std::nullopt;
  } else if (turns.in_curve() && entry_us && now_us - window_us > *entry_us + p.lean_in_us) {
    // A second after the curve's start: the body leans in over most of a second, and the
    // roll would tilt the mean rate.
    w.how = anchor::entry;
  } else if (turns.in_curve() && lf.sigma_pos_m() <= p.max_loops_sigma_m) {
    // The loops when they are sure and the whole window lies inside the curve.
    w.how = anchor::loops;
    const auto seg = trk.segment_at(lf.distance_m());
    const double s = trk.wrap(lf.distance_m()), margin_m = p.loops_margin_m + 2 * lf.sigma_pos_m();
    if (!seg.curve || s - lf.speed_mps() * seconds(window_us) < seg.start_m + margin_m || s > seg.end_m - margin_m)
      return std::nullopt;
  } else {
    return std::nullopt;
  }
  if (w.end_us - window_us < h.oldest().t_us) return std::nullopt;  // the window is no longer kept
  const auto last = h.at_or_before(h.newest_seq(), w.end_us);
  if (!last) return std::nullopt;
  w.end = *last + 1;
  // The window ends at end_us, not at its last sample.
  w.from = h.run_back(*last, [&](const imu_entry& e) { return e.t_us > w.end_us - window_us; });
  if (static_cast<double>(w.end - w.from) < p.min_samples_per_s * seconds(window_us)) return std::nullopt;
  return w;
}

/// Without a stroke rate to make the window whole sway cycles (the body's sway swings the
/// rate by ±0.3 rad/s), only a steady turn (a glide) gives the mean.
bool steady_glide(const imu_history& h, const window& w, const Eigen::Vector3d& bias, const moving_params& p) {
  const double n = static_cast<double>(w.end - w.from);
  Eigen::Vector3d w_mean = Eigen::Vector3d::Zero();
  for (std::uint64_t i = w.from; i < w.end; ++i) w_mean += h.at(i).w - bias;
  w_mean /= n;
  double spread = 0;
  for (std::uint64_t i = w.from; i < w.end; ++i) spread += (h.at(i).w - bias - w_mean).squaredNorm();
  return !(std::sqrt(spread / n) > p.max_glide_spread_rad_s);
}

/// The turn and the mean force over the window.
struct curve_fit {
  std::uint64_t mid;
  std::vector<Eigen::Matrix3d> mid_from;  ///< device at mid ← device at sample from + k
  double rate_rad_s;
  Eigen::Vector3d up_dev, across_mps2;
  double centripetal_mps2, v_mps, radius_m;
};

std::optional<curve_fit> fit_curve(const imu_history& h, const window& w, const Eigen::Vector3d& bias,
                                   double loops_speed_mps, const track& trk, const moving_params& p) {
  // Everything in the device frame at the window's middle, turned there with the gyro. Over
  // whole sway cycles the body comes back to the same lean and sway, turned about the
  // vertical: the rotation from the window's start to its end is the turn, its axis the
  // vertical. (The mean rate is not: the lean swings with the strokes' lateral push, in step
  // with the sway, and the two make a mean rate off the vertical; so does the mean force.)
  const std::size_t n = w.end - w.from;
  curve_fit c;
  c.mid = w.from + n / 2;
  auto& mid_from = c.mid_from;
  mid_from.resize(n);
  const auto k = [&](std::uint64_t seq) { return static_cast<std::size_t>(seq - w.from); };
  const auto step = [&](std::uint64_t seq) {  // device at seq − 1 ← device at seq
    return gyro_turn(h.at(seq).w - bias, seconds(h.at(seq).t_us - h.at(seq - 1).t_us)).toRotationMatrix();
  };
  mid_from[k(c.mid)].setIdentity();
  for (std::uint64_t i = c.mid + 1; i < w.end; ++i) mid_from[k(i)] = mid_from[k(i) - 1] * step(i);
  for (std::uint64_t i = c.mid; i-- > w.from;) mid_from[k(i)] = mid_from[k(i) + 1] * step(i + 1).transpose();
  const Eigen::AngleAxisd turn(mid_from[n - 1] * mid_from[0].transpose());
  c.rate_rad_s = turn.angle() / seconds(h.at(w.end - 1).t_us - h.at(w.from).t_us);
  const double r_line = trk.line_radius_m();
  if (c.rate_rad_s < p.min_rate_factor * loops_speed_mps / (r_line + p.max_lane_m) ||
      c.rate_rad_s > p.max_rate_factor * loops_speed_mps / r_line)
    return std::nullopt;   // not turning steadily
  c.up_dev = turn.axis();  // counter-clockwise: the turn is about up
  // The force of each sample, in the middle's frame and its turn about the vertical since
  // undone: the world-frame force in the track frame of the middle. Its mean is gravity and
  // the centripetal force.
  Eigen::Vector3d f_mean = Eigen::Vector3d::Zero();
  for (std::uint64_t i = w.from; i < w.end; ++i) {
    const double turn_rad = c.rate_rad_s * seconds(h.at(i).t_us - h.at(c.mid).t_us);
    f_mean += Eigen::AngleAxisd(-turn_rad, c.up_dev) * (mid_from[k(i)] * h.at(i).f);
  }
  f_mean /= static_cast<double>(n);
  if (std::abs(f_mean.dot(c.up_dev) - standard_gravity_mps2) > p.max_gravity_error_mps2) return std::nullopt;
  c.across_mps2 = f_mean - f_mean.dot(c.up_dev) * c.up_dev;
  c.centripetal_mps2 = c.across_mps2.norm();
  c.v_mps = c.centripetal_mps2 / c.rate_rad_s;
  c.radius_m = c.v_mps / c.rate_rad_s;
  if (c.centripetal_mps2 < p.min_centripetal_mps2 || c.v_mps < p.min_speed_mps || c.v_mps > p.max_speed_mps ||
      std::abs(c.v_mps - loops_speed_mps) > p.max_speed_error_mps)
    return std::nullopt;
  return c;
}

/// The station at the window's middle (for the heading there) and at its last sample, where
/// the EKF starts.
struct anchored_station {
  double mid_m, start_m, sigma_m;
};

std::optional<anchored_station> anchor_station(const moving_input& in, const window& w, const curve_fit& c,
                                               const track& trk, const moving_params& p) {
  const imu_history& h = *in.history;
  const track_filter& lf = *in.loops;
  const std::int64_t now_us = h.newest().t_us;
  const double curve_rate_mps = c.v_mps * trk.line_radius_m() / c.radius_m;  // station rate in the curve
  const double mid_to_end_s = seconds(h.at(w.end - 1).t_us - h.at(c.mid).t_us);
  // The curve start or end nearest to where the loops had the skater at time t: the loops'
  // station then plus how far it is off.
  const auto nearest = [&](bool curve_start, std::int64_t t_us) -> std::optional<double> {
    const double s_then = lf.distance_m() - lf.speed_mps() * seconds(now_us - t_us);
    const auto b = trk.nearest_curve_boundary(curve_start, s_then);
    if (!(std::abs(b.ahead_m) < p.boundary_within_m)) return std::nullopt;
    return s_then + b.ahead_m;
  };
  anchored_station a{};
  if (w.how == anchor::exit) {
    const std::int64_t exit_us = *in.turns->curve_exit_us();
    const auto exit_m = nearest(false, exit_us);
    if (!exit_m) return std::nullopt;
    a.mid_m = *exit_m - curve_rate_mps * seconds(exit_us - h.at(c.mid).t_us);
    a.start_m = *exit_m - curve_rate_mps * seconds(exit_us - h.at(w.end - 1).t_us);
    a.sigma_m = p.exit_station_sigma_m;
  } else if (w.how == anchor::entry) {
    const std::int64_t entry_us = *in.turns->curve_entry_us();
    const auto entry_m = nearest(true, entry_us);
    if (!entry_m) return std::nullopt;
    const double along_m = curve_rate_mps * seconds(now_us - entry_us);
    if (along_m > trk.curve_m() - p.entry_end_margin_m) return std::nullopt;  // past the curve's end by now
    a.start_m = *entry_m + along_m;
    a.mid_m = a.start_m - curve_rate_mps * mid_to_end_s;
    a.sigma_m = p.entry_station_sigma_m + p.entry_station_sigma_per_m * along_m;
  } else {
    a.start_m = lf.distance_m();
    a.mid_m = a.start_m - curve_rate_mps * mid_to_end_s;
    a.sigma_m = lf.sigma_pos_m();
  }
  return a;
}

}  // namespace

std::optional<moving_start> align_moving(const moving_input& in, const track& trk, const moving_params& p) {
  const imu_history& h = *in.history;
  const track_filter& lf = *in.loops;
  if (!lf.speed_measured() || lf.speed_mps() < p.min_loops_speed_mps || h.size() < 2) return std::nullopt;
  const auto w = choose_window(in, trk, p);
  if (!w) return std::nullopt;
  if (!in.stroke_rate_hz && !steady_glide(h, *w, in.gyro_bias, p)) return std::nullopt;
  const auto c = fit_curve(h, *w, in.gyro_bias, lf.speed_mps(), trk, p);
  if (!c) return std::nullopt;
  const auto s = anchor_station(in, *w, *c, trk, p);
  if (!s) return std::nullopt;
  // The attitude at the window's middle, then the gyro from there to the window's last
  // sample, which carries the sway of the body too.
  const Eigen::Vector3d centre_dev = c->across_mps2 / c->centripetal_mps2, tangent_dev = centre_dev.cross(c->up_dev);
  const double psi = trk.heading_at(s->mid_m);
  Eigen::Matrix3d world, device;
  world << std::cos(psi), -std::sin(psi), 0, std::sin(psi), std::cos(psi), 0, 0, 0, 1;
  device.col(0) = tangent_dev;
  device.col(1) = centre_dev;
  device.col(2) = c->up_dev;
  Eigen::Quaterniond q(world * device.transpose());
  for (std::uint64_t i = c->mid + 1; i < w->end; ++i)
    q = (q * gyro_turn(h.at(i).w - in.gyro_bias, seconds(h.at(i).t_us - h.at(i - 1).t_us))).normalized();
  moving_start out;
  skater_ekf::start& st = out.start;
  st.t_us = h.at(w->end - 1).t_us;
  st.s_m = s->start_m;
  st.sigma_s_m = std::max(p.min_station_sigma_m, s->sigma_m);
  st.v_mps = c->v_mps;
  st.sigma_v_mps = p.speed_sigma_mps;
  st.l_m = std::clamp(c->radius_m - trk.line_radius_m(), 0.0, p.max_lateral_m);
  st.sigma_l_m = p.lateral_sigma_m;
  st.q_world_phone = q;
  st.sigma_tilt_rad = p.tilt_sigma_rad;
  st.sigma_yaw_rad = p.yaw_sigma_rad;
  st.gyro_bias = in.gyro_bias;
  st.sigma_gyro_bias = in.gyro_bias_sigma_rad_s;
  st.under_way = true;
  out.seq = w->end - 1;
  return out;
}

}  // namespace rinknav::fusion
