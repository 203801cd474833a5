#include "server/fusion/skater_pipeline.hpp"

#include <algorithm>
#include <cmath>

#include "protocol/units.hpp"
#include "server/fusion/moving_alignment.hpp"

namespace rinknav::fusion {

skater_pipeline::skater_pipeline(const track& t, std::optional<config::imu_calibration> cal, config::carrier carrier,
                                 const params& p)
    : track_(&t),
      calibration_(cal),
      params_(p),
      history_(p.history.imu_us),
      still_(p.still),
      stroke_rate_(p.stroke),
      turns_(t, p.turn, p.stroke),
      start_(p.start, p.still, carrier == config::carrier::box),
      loops_(t, p.loops, p.history.loops_us),
      ekf_(t, p, carrier == config::carrier::box),
      guard_(p.guard),
      monitor_(p.consistency) {}

// ---- samples ------------------------------------------------------------------------------------

void skater_pipeline::add_imu(std::int64_t t_us, const std::array<double, 3>& f_raw,
                              const std::array<double, 3>& w_raw) {
  if (last_imu_us_ && t_us <= *last_imu_us_) return;  // reordered or repeated after alignment
  const auto sample = calibrated(f_raw, w_raw);
  if (!sample) return;
  const auto& [f, w] = *sample;
  const std::int64_t prev_t_us = last_imu_us_.value_or(t_us - 10'000);  // the first stands for 10 ms
  last_imu_us_ = t_us;
  const std::uint64_t seq = history_.push(t_us, f, w);
  ekf_.forget(history_.first_seq(), t_us - params_.history.imu_us);

  // A rest that ends before the EKF runs is a standing start: the pushes show forward.
  if (still_.add(t_us, f, w - start_.gyro_bias()) && !ekf_.initialized()) start_.begin_start(t_us);
  imu_entry& e = history_.at(seq);
  const bool tick = seq % delayed_ekf::fix_every == 0;  // 10 Hz
  e.still_fix = still_.resting(t_us) && tick;
  if (ekf_.initialized())
    ekf_.step(history_, seq, prev_t_us, stroke_rate_.cycle_s());
  else
    before_ekf(e, seq, prev_t_us);
  if (ekf_.initialized() && tick) {
    add_curve_landmark(seq);
    guard(t_us);
  }
  stroke_rate_.add_sample(t_us, history_, ekf_.initialized() ? std::optional(ekf_.ekf().speed_mps()) : std::nullopt);
}

std::optional<std::pair<Eigen::Vector3d, Eigen::Vector3d>> skater_pipeline::calibrated(
    const std::array<double, 3>& f_raw, const std::array<double, 3>& w_raw) const {
  for (int i = 0; i < 3; ++i)
    if (!(std::abs(f_raw[i]) < params_.history.max_force_mps2) ||
        !(std::abs(w_raw[i]) < params_.history.max_rate_rad_s))
      return std::nullopt;
  Eigen::Vector3d f(f_raw[0], f_raw[1], f_raw[2]), w(w_raw[0], w_raw[1], w_raw[2]);
  if (calibration_) {
    for (int i = 0; i < 3; ++i) {
      f(i) = (f(i) - calibration_->acc_offset_mps2[i]) * calibration_->acc_scale[i];
      w(i) = (w(i) - calibration_->gyro_offset_rad_s[i]) * calibration_->gyro_scale[i];
    }
  }
  return std::pair{f, w};
}

turn_detector::motion skater_pipeline::motion() const {
  turn_detector::motion m;
  m.with_ekf = ekf_.initialized();
  m.ekf_speed_mps = ekf_.ekf().speed_mps();
  m.ekf_lateral_m = ekf_.ekf().lateral_m();
  if (loops_.initialized() && loops_.filter().speed_measured()) m.loops_speed_mps = loops_.filter().speed_mps();
  m.gyro_bias = start_.gyro_bias();
  return m;
}

track_filter skater_pipeline::loops_at(std::int64_t t_us) const {
  track_filter lf = loops_.filter();
  lf.predict_to(t_us);
  return lf;
}

// ---- before the EKF: the mounting from the data, the loops' station in curves ------------------

void skater_pipeline::before_ekf(imu_entry& e, std::uint64_t seq, std::int64_t prev_t_us) {
  start_.add(e, seconds(e.t_us - prev_t_us), e.still_fix, history_);
  if (seq % delayed_ekf::fix_every != 0) return;
  const std::int64_t t_us = e.t_us;
  turns_.tick_before_ekf(history_, seq, stroke_rate_.cycle_s(), motion());
  // Only where the curve's rate holds: the detector calls a curve before the rate read is
  // the curve's (a phone's first windows fill after it comes on; a skater turns in over a
  // second or two). An arena phone that came on 3 m before a curve lost 5.5 m so.
  if (turns_.in_curve() && loops_.initialized() && loops_.filter().speed_measured() && last_tick_us_ &&
      inside_curve(loops_at(t_us).distance_m() + gyro_station_.m()))
    gyro_station_.add(t_us, (turns_.rate_rad_s() * track_->line_radius_m() - loops_.filter().speed_mps()) *
                                std::min(params_.turn.gyro_station_max_step_s, seconds(t_us - *last_tick_us_)));
  last_tick_us_ = t_us;
  // Without a passing for a minute the loops' station says little anyway: the steps are bounded.
  gyro_station_.drop_before(t_us - params_.turn.gyro_station_keep_us);
  try_start(t_us);
}

bool skater_pipeline::inside_curve(double s_m) const {
  const auto seg = track_->segment_at(s_m);
  const double w = track_->wrap(s_m), inside_m = params_.turn.gyro_station_inside_m;
  return seg.curve && w > seg.start_m + inside_m && w < seg.end_m - inside_m;
}

void skater_pipeline::try_start(std::int64_t t_us) {
  if (!loops_.initialized()) return;
  const track_filter lf = loops_at(t_us);
  if (!start_.pushed()) {  // no standing start seen: a phone joining a moving skater
    const moving_input in{&history_,
                          &lf,
                          &turns_,
                          stroke_rate_.rate_hz(),
                          stroke_rate_.whole_strokes_us(),
                          start_.gyro_bias(),
                          start_.gyro_bias_sigma_rad_s()};
    if (const auto m = align_moving(in, *track_, params_.moving)) start_ekf(m->start, m->seq);
    return;
  }
  if (const auto st = start_.standing_start(t_us, lf, latest_passing_, history_, *track_))
    start_ekf(*st, history_.newest_seq());
}

void skater_pipeline::start_ekf(const skater_ekf::start& st, std::uint64_t seq) {
  gyro_station_.clear();
  ekf_.start(st, seq, history_, loops_.inputs(), stroke_rate_.cycle_s());
}

// ---- with the EKF: curve landmarks, the guard -------------------------------------------------

void skater_pipeline::add_curve_landmark(std::uint64_t seq) {
  // Each curve start and end is a line across the track at a known station, like a loop
  // (four more per lap, where no loop may be).
  const auto turn = turns_.tick(history_, seq, stroke_rate_.cycle_s(), motion());
  if (!turn) return;
  // The station the filter had then, and the nearest curve start (entry) or end (exit).
  double s_then = ekf_.ekf().station_m();
  if (const auto then = history_.at_or_before(seq, turn->t_us)) s_then = history_.at(*then).station_m;
  const auto mark = track_->nearest_curve_boundary(turn->entry, s_then);
  if (!(std::abs(mark.ahead_m) < params_.turn.landmark_within_m)) return;
  ekf_.insert(history_, {turn->t_us, mark.station_m, params_.turn.landmark_sigma_m, false, true},
              stroke_rate_.cycle_s());
  ++curve_landmarks_;
}

void skater_pipeline::guard(std::int64_t t_us) {
  if (!loops_.initialized()) return;
  if (const auto r = guard_.check(t_us, ekf_.ekf(), loops_at(t_us), still_.still(), loops_late_s(t_us) > 0, *track_))
    ekf_.restart(r->start, r->station_error_m, history_.newest_seq());
}

// ---- passings -----------------------------------------------------------------------------------

skater_pipeline::passing_result skater_pipeline::add_passing(std::int64_t t_us, double s_m, double sigma_m) {
  const passing_input in{t_us, s_m, sigma_m};
  check_predictions(in);
  // Older than the history: the states it should have changed are gone (counted by the caller).
  const std::int64_t newest_us = std::max(last_imu_us_.value_or(t_us), last_passing_us_.value_or(t_us));
  const bool loops_too_old = loops_.initialized() && t_us < newest_us - params_.history.loops_us;
  const bool loops_was_initialised = loops_.initialized();
  const bool loops_used = loops_too_old ? false : loops_.insert(in);
  last_passing_us_ = std::max(last_passing_us_.value_or(t_us), t_us);
  if (!latest_passing_ || t_us > latest_passing_->t_us) latest_passing_ = in;
  const bool seen = std::any_of(seen_loops_m_.begin(), seen_loops_m_.end(),
                                [&](double m) { return std::abs(track_->circular_diff(m, s_m)) < seen_loop_within_m; });
  if (!seen && seen_loops_m_.size() < max_seen_loops) seen_loops_m_.push_back(track_->wrap(s_m));
  // The next loop that has seen her, from the latest passing (a lap on, the loop itself, if
  // no other has): asked at every sample, it changes only here.
  next_loop_ahead_m_ = track_->lap_m();
  for (const double m : seen_loops_m_) {
    const double d = track_->wrap(m - latest_passing_->s_m);
    if (d > seen_loop_within_m && d < next_loop_ahead_m_) next_loop_ahead_m_ = d;
  }
  gyro_station_.drop_before(latest_passing_->t_us + 1);  // the loops have the skater from here

  if (!ekf_.initialized()) {
    if (loops_too_old) return passing_result::too_old;
    if (!loops_was_initialised) return passing_result::initialised;
    return loops_used ? passing_result::accepted : passing_result::gated;
  }
  switch (ekf_.insert(history_, in, stroke_rate_.cycle_s())) {
    case delayed_ekf::result::accepted: return passing_result::accepted;
    case delayed_ekf::result::gated: return passing_result::gated;
    case delayed_ekf::result::too_old: break;
  }
  return passing_result::too_old;
}

// ---- output -------------------------------------------------------------------------------------

void skater_pipeline::check_predictions(const passing_input& in) {
  // Both must have predicted it: the EKF running then, the loops filter knowing the skater
  // and her speed from before it (a passing older than the loops' last is a late one: not a
  // prediction). After one passing the loops filter has her standing at its loop: its 50 m
  // "error" at the next is no prediction, and it stayed among the recent errors for five
  // passings, so a phone whose EKF went wrong on her first laps was shown regardless (our
  // seed 9 with a loop withheld: 30–50 m off, the loops 3 m, the EKF's share still 1.0).
  if (!ekf_.initialized() || !loops_.initialized() || !loops_.filter().speed_measured() ||
      in.t_us <= loops_.filter().time_us())
    return;
  const auto ekf_s = ekf_station_at(in.t_us);
  if (!ekf_s) return;
  const double loops_s = loops_at(in.t_us).distance_m();
  monitor_.add(track_->circular_diff(track_->wrap(*ekf_s), in.s_m),
               track_->circular_diff(track_->wrap(loops_s), in.s_m), seconds(in.t_us - loops_.filter().time_us()));
}

std::optional<double> skater_pipeline::ekf_station_at(std::int64_t t_us) const {
  if (t_us >= ekf_.ekf().time_us()) return ekf_state_at(t_us).station_m;
  const auto at = history_.at_or_before(history_.newest_seq(), t_us);
  if (!at || !history_.at(*at).after_init) return std::nullopt;
  return history_.at(*at).station_m;
}

double skater_pipeline::loops_late_s(std::int64_t t_us) const {
  // One passing: her speed, and so when the next loop should see her, is not known.
  if (!latest_passing_ || !loops_.initialized() || !loops_.filter().speed_measured()) return -1.0;
  const double speed_mps = std::max(loops_.filter().speed_mps(), 0.5);
  return seconds(t_us - latest_passing_->t_us) - next_loop_ahead_m_ / speed_mps;
}

skater_state skater_pipeline::state_at(std::int64_t t_us) const {
  if (!ekf_.initialized()) return loops_state_at(t_us);
  skater_state st = ekf_state_at(t_us);
  // The loops' share fades while the next loop they expect her at stays silent: she slowed
  // or stopped (a passing may be late, so not at once).
  const double credit = std::clamp(1.0 - loops_late_s(t_us) / params_.guard.loops_overdue_s, 0.0, 1.0);
  double ekf_share = monitor_.ekf_weight(seconds(t_us - loops_.filter().time_us()));
  // Nor more than the two uncertainties allow (an EKF lost between sparse loops says so).
  std::optional<skater_state> loops_state;  // predicted once, only when it is needed
  if (const double floor_m = params_.consistency.sigma_floor_m; st.sigma_pos_m > floor_m) {
    loops_state = loops_state_at(t_us);
    const double loops_sigma_m = std::max(loops_state->sigma_pos_m, floor_m);
    ekf_share = std::min(ekf_share, loops_sigma_m * loops_sigma_m / (st.sigma_pos_m * st.sigma_pos_m));
  }
  const double w = 1.0 - (1.0 - ekf_share) * credit;
  if (w >= 1.0) return st;
  const skater_state lo = loops_state ? *loops_state : loops_state_at(t_us);
  // Toward the loops by their share: the station, and the path with it.
  const double toward_m = (1 - w) * track_->circular_diff(track_->wrap(lo.station_m), track_->wrap(st.station_m));
  st.station_m += toward_m;
  st.path_m += toward_m;
  st.speed_mps = w * st.speed_mps + (1 - w) * lo.speed_mps;
  st.sigma_pos_m = w * st.sigma_pos_m + (1 - w) * lo.sigma_pos_m;
  st.sigma_speed_mps = w * st.sigma_speed_mps + (1 - w) * lo.sigma_speed_mps;
  st.imu = w >= 0.5;  // `source` says which has the larger share
  return st;
}

skater_state skater_pipeline::ekf_state_at(std::int64_t t_us) const {
  const skater_ekf& ekf = ekf_.ekf();
  const double dt = std::max(0.0, seconds(t_us - ekf.time_us()));
  skater_state st;
  st.t_us = std::max(t_us, ekf.time_us());
  st.station_m = ekf.station_m() + ekf.station_rate_mps() * dt;
  st.lateral_m = ekf.lateral_m();
  st.path_m = ekf_.path_offset_m() + ekf.path_m() + ekf.speed_mps() * dt;
  st.speed_mps = ekf.speed_mps();
  const double sigma_s = ekf.sigma(skater_ekf::S), sigma_v = ekf.sigma(skater_ekf::V);
  st.sigma_pos_m = std::hypot(std::hypot(sigma_s, sigma_v * dt), ekf.sigma(skater_ekf::L));
  st.sigma_speed_mps = sigma_v;
  st.imu = true;
  return st;
}

skater_state skater_pipeline::loops_state_at(std::int64_t t_us) const {
  const track_filter f = loops_at(t_us);
  skater_state st;
  st.t_us = std::max(t_us, f.time_us());
  // A phone before its EKF starts: the curves' station rate from the gyro since the last passing.
  st.station_m = st.path_m = f.distance_m() + gyro_station_.m();
  st.speed_mps = f.speed_mps();
  const bool phone_streams = last_imu_us_ && *last_imu_us_ > t_us - phone_streams_within_us;
  // (The pushes are integrated only until the EKF starts.)
  const auto pushed_m = phone_streams && !ekf_.initialized() && !f.speed_measured() && latest_passing_
                            ? start_.pushed_since_m(latest_passing_->t_us, history_)
                            : std::nullopt;
  if (pushed_m) {
    // Her phone's standing start is under way, its EKF not yet started (it starts at the next
    // 10 Hz tick): on from the loop at the pace pushed, not standing at it.
    st.speed_mps = *start_.push_speed_mps();
    st.station_m = st.path_m = f.distance_m() + *pushed_m;
    st.imu = true;
  } else if (!f.speed_measured() && params_.loops.first_speed_mps > 0 &&
             (!phone_streams || (!ekf_.initialized() && !start_.starting(t_us) && !still_.still()))) {
    // Seen once: on at a training pace, for a lap at most (no loop has seen her since: she
    // stands, or left the ice). So too with a phone that streams but saw no standing start
    // and is not still: she was under way when it came on (its EKF starts in a curve, after a
    // second passing has measured her pace); shown standing at the loop until then, she was
    // a false stop of a whole segment.
    const double since_s = std::max(0.0, seconds(t_us - loops_.filter().time_us()));
    const double lap_s = track_->lap_m() / params_.loops.first_speed_mps;
    st.speed_mps = since_s < lap_s ? params_.loops.first_speed_mps : 0.0;
    st.station_m = st.path_m = f.distance_m() + params_.loops.first_speed_mps * std::min(since_s, lap_s);
  }
  st.sigma_pos_m = f.sigma_pos_m();
  st.sigma_speed_mps = f.sigma_speed_mps();
  return st;
}

pipeline_metrics skater_pipeline::metrics() const noexcept {
  return {ekf_.restarts(),     curve_landmarks_,     ekf_.ekf().gates(),
          monitor_.passings(), monitor_.ekf_rms_m(), monitor_.loops_rms_m()};
}

}  // namespace rinknav::fusion
