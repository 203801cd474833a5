#pragma once
/// The EKF on a delayed horizon (PX4's ring buffers and delayed fusion, robot_localization's
/// smooth_lagged_data): it runs through the samples as they come, fusing at 10 Hz a still
/// second or a stroke cycle (and a box's level), and snapshots itself; a passing that arrives
/// late is put in time order, the EKF rewound to the last snapshot before it and the samples
/// since replayed, so it is fused at its own time. Passings the gate refused twice in a row
/// mean the filter, not the loops, is wrong: the next one restarts its station.
#include <cstdint>
#include <deque>
#include <optional>

#include <Eigen/Dense>

#include "server/fusion/imu_history.hpp"
#include "server/fusion/params.hpp"
#include "server/fusion/passing_input.hpp"
#include "server/fusion/ring_queue.hpp"
#include "server/fusion/skater_ekf.hpp"

namespace rinknav::fusion {

class delayed_ekf {
 public:
  /// Fixes and snapshots every this many samples (10 Hz at 100 Hz).
  static constexpr std::uint64_t fix_every = 10;

  /// `box`: the phone rides a carrier that stays level (its first attitude's tilt is kept).
  delayed_ekf(const track& t, const params& p, bool box);

  enum class result { accepted, gated, too_old };

  bool initialized() const noexcept { return ekf_.initialized(); }
  const skater_ekf& ekf() const noexcept { return ekf_; }
  /// The loops' distance when the EKF started (and what restarts moved it by).
  double path_offset_m() const noexcept { return path_offset_m_; }
  std::uint64_t restarts() const noexcept { return restarts_; }

  /// Starts at sample `seq` of h; the samples since, and the loops' passings among them, are
  /// replayed.
  void start(const skater_ekf::start& st, std::uint64_t seq, imu_history& h,
             const std::deque<passing_input>& loops_passings, double cycle_s);
  /// The divergence guard's restart, after the newest sample.
  void restart(const skater_ekf::start& st, double station_error_m, std::uint64_t newest_seq);
  /// Sample `seq` of h (the one before it at prev_t_us); `cycle_s` sets the stroke window.
  void step(imu_history& h, std::uint64_t seq, std::int64_t prev_t_us, double cycle_s);
  /// A passing or landmark, at its own time.
  result insert(imu_history& h, const passing_input& in, double cycle_s);
  /// Drops snapshots before the oldest sample kept and passings before `before_us`.
  void forget(std::uint64_t first_seq, std::int64_t before_us);
  std::size_t snapshot_slots() const noexcept { return snapshots_.capacity(); }

 private:
  struct snapshot {
    std::uint64_t seq;  ///< taken after the sample with this sequence number
    skater_ekf ekf;
    std::int64_t gated_in_row;
  };
  void take_snapshot(std::uint64_t seq, std::int64_t gated_in_row);
  void fuse(passing_input& p);
  bool still_fix(const imu_history& h, std::uint64_t seq);
  void insert_passing(const passing_input& in);  ///< into passings_, in time order
  void replay_after(imu_history& h, std::uint64_t seq, double cycle_s);

  params params_;
  bool box_;
  skater_ekf ekf_;
  ring_queue<snapshot> snapshots_;  ///< 10 Hz, within the sample history
  /// The front snapshot's, kept here: forget() asks at every sample, and the front is 2 KB
  /// taken ten seconds ago (out of the cache at 500 skaters).
  std::uint64_t oldest_snapshot_seq_ = 0;
  std::deque<passing_input> passings_;  ///< within the sample history, time-ordered
  std::int64_t gated_in_row_ = 0;
  double path_offset_m_ = 0;
  std::uint64_t restarts_ = 0;
  std::optional<Eigen::Vector3d> level_up_dev_;  ///< a box's up in the device frame, from its first start
};

}  // namespace rinknav::fusion
