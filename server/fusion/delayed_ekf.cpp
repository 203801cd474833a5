#include "server/fusion/delayed_ekf.hpp"

#include <algorithm>

#include "server/fusion/still_detector.hpp"
#include "server/fusion/stroke_cycle.hpp"
#include "server/fusion/turn_detector.hpp"

namespace rinknav::fusion {

delayed_ekf::delayed_ekf(const track& t, const params& p, bool box)
    : params_(p),
      box_(box),
      ekf_(t, p.ekf),
      // One snapshot per fix over the samples the history holds (taken only once the EKF runs).
      snapshots_(imu_history::slots_for(p.history.imu_us) / fix_every + 2) {}

void delayed_ekf::start(const skater_ekf::start& st, std::uint64_t seq, imu_history& h,
                        const std::deque<passing_input>& loops_passings, double cycle_s) {
  ekf_.init(st);
  // A box's level is its rest's, else its first attitude's (from a curve's mean force);
  // restarts keep it.
  if (box_ && !level_up_dev_)
    level_up_dev_ = st.level_up_dev ? *st.level_up_dev : st.q_world_phone.conjugate() * Eigen::Vector3d::UnitZ();
  path_offset_m_ = st.s_m;
  gated_in_row_ = 0;
  h.at(seq).after_init = true;
  h.at(seq).station_m = st.s_m;
  take_snapshot(seq, 0);
  // Started at an earlier sample: the ones since, and the passings among them, are replayed.
  if (seq + 1 < h.end_seq()) {
    for (const auto& p : loops_passings)
      if (p.t_us > st.t_us) insert_passing({p.t_us, p.s_m, p.sigma_m});
    replay_after(h, seq, cycle_s);
  }
}

void delayed_ekf::restart(const skater_ekf::start& st, double station_error_m, std::uint64_t newest_seq) {
  path_offset_m_ += ekf_.path_m() - station_error_m;
  ekf_.init(st);
  ++restarts_;
  take_snapshot(newest_seq, 0);
}

void delayed_ekf::step(imu_history& h, std::uint64_t seq, std::int64_t prev_t_us, double cycle_s) {
  imu_entry& e = h.at(seq);
  ekf_.predict(e.t_us, e.f, e.w);
  for (auto& p : passings_)
    if (p.t_us > prev_t_us && p.t_us <= e.t_us) fuse(p);
  e.view = ekf_.view(e.f, e.w);
  e.station_m = ekf_.station_m();
  e.after_init = true;
  if (seq % fix_every != 0) return;
  // A still second refused (the filter has her moving: a smooth glide with a quiet phone) is
  // no rest: the cycle's means are taken as when she strokes (they were not: the glide took
  // nothing from the phone, no curve's force, no straight's pace).
  if (!(e.still_fix && still_fix(h, seq)))
    if (const auto m = stroke_cycle_means(h, seq, cycle_s, params_.stroke)) ekf_.fuse_stroke_means(*m);
  // A sway cycle's turn shows the speed whatever the station: an EKF that has lost it (a tilt
  // it could not see, a station in the wrong segment) is held to it through every curve.
  if (const auto v = turn_speed_mps(h, seq, static_cast<std::int64_t>(cycle_s * 1e6), ekf_.gyro_bias(), ekf_.on_track(),
                                    params_.turn))
    ekf_.fuse_turn_speed(*v);
  // On a box the tilt is what the start showed: between loops nothing else sees the gyro's
  // walk about the lateral axis, which tilts gravity into the along-track acceleration.
  if (level_up_dev_) ekf_.fuse_level(*level_up_dev_, params_.start.box_level_sigma_rad);
  take_snapshot(seq, gated_in_row_);
}

bool delayed_ekf::still_fix(const imu_history& h, std::uint64_t seq) {
  // The second up to this sample (a replay near the start of the history may have less).
  const auto rest = rest_window(h, seq, params_.still);
  return rest && ekf_.fuse_still(rest->f_mps2, rest->w_rad_s);
}

void delayed_ekf::fuse(passing_input& p) {
  if (p.landmark) {
    // A curve's start or end: the yaw rate steps only there, and the detector took the one
    // within 25 m, so a filter that disagrees more than its gate has lost the station (it
    // was still "on the straight" while the skater turned): it is fused with a variance as
    // large as the disagreement, which moves the station most of the way.
    p.used = ekf_.fuse_passing(p.t_us, p.s_m, p.sigma_m, skater_ekf::outlier::soften, measurement::landmark);
    return;
  }
  // Gated passings in a row mean the filter, not the loops, is wrong: the next is obeyed.
  const bool obey = gated_in_row_ >= params_.guard.gated_in_row;
  p.used =
      ekf_.fuse_passing(p.t_us, p.s_m, p.sigma_m, obey ? skater_ekf::outlier::restart : skater_ekf::outlier::refuse);
  gated_in_row_ = p.used ? 0 : gated_in_row_ + 1;
}

void delayed_ekf::insert_passing(const passing_input& in) {
  passings_.insert(std::upper_bound(passings_.begin(), passings_.end(), in.t_us,
                                    [](std::int64_t t, const passing_input& x) { return t < x.t_us; }),
                   in);
}

void delayed_ekf::replay_after(imu_history& h, std::uint64_t seq, double cycle_s) {
  for (std::uint64_t i = seq + 1; i < h.end_seq(); ++i) step(h, i, h.at(i - 1).t_us, cycle_s);
}

delayed_ekf::result delayed_ekf::insert(imu_history& h, const passing_input& in, double cycle_s) {
  const std::int64_t t_us = in.t_us;
  if (snapshots_.empty() || t_us <= snapshots_.front().ekf.time_us()) return result::too_old;
  insert_passing(in);
  if (t_us > ekf_.time_us()) return result::accepted;  // fused when the samples reach it
  // Rewind to the last snapshot before the passing and replay the samples after it (the
  // front one is before it: checked above).
  std::size_t i = snapshots_.size() - 1;
  while (snapshots_[i].ekf.time_us() >= t_us) --i;
  const snapshot& snap = snapshots_[i];
  ekf_ = snap.ekf;
  gated_in_row_ = snap.gated_in_row;
  const std::uint64_t snapshot_seq = snap.seq;
  snapshots_.truncate(i + 1);
  replay_after(h, snapshot_seq, cycle_s);
  for (const auto& p : passings_)
    if (p.t_us == t_us && p.s_m == in.s_m) return p.used ? result::accepted : result::gated;
  return result::gated;
}

void delayed_ekf::take_snapshot(std::uint64_t seq, std::int64_t gated_in_row) {
  snapshots_.emplace_back(seq, ekf_, gated_in_row);
  if (snapshots_.size() == 1) oldest_snapshot_seq_ = seq;
}

void delayed_ekf::forget(std::uint64_t first_seq, std::int64_t before_us) {
  while (!snapshots_.empty() && oldest_snapshot_seq_ < first_seq) {
    snapshots_.pop_front();
    if (!snapshots_.empty()) oldest_snapshot_seq_ = snapshots_.front().seq;
  }
  while (!passings_.empty() && passings_.front().t_us < before_us) passings_.pop_front();
}

}  // namespace rinknav::fusion
