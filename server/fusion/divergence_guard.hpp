#pragma once
/// The loops alone are never far wrong just after a passing: an EKF that disagrees with them
/// by more than a lane's worth of station or 3 m/s has lost the skater (a phone knocked in its
/// pouch, a bias it could not separate). It restarts from the loops, keeping its attitude.
#include <cstdint>
#include <optional>

#include "server/fusion/params.hpp"
#include "server/fusion/skater_ekf.hpp"
#include "server/fusion/track.hpp"
#include "server/fusion/track_filter.hpp"

namespace rinknav::fusion {

class divergence_guard {
 public:
  explicit divergence_guard(const guard_params& p) : params_(p) {}

  struct restart {
    skater_ekf::start start;
    double station_error_m;  ///< EKF station − loops station
  };
  /// At a 10 Hz tick at t, with the loops filter predicted to t, whether the phone is still
  /// and whether the loops are overdue (no passing yet where they expect one: she may have
  /// slowed or stopped, and they are no evidence of her going round).
  std::optional<restart> check(std::int64_t t_us, const skater_ekf& ekf, const track_filter& lf, bool phone_still,
                               bool loops_overdue, const track& trk);

 private:
  guard_params params_;
  std::optional<std::int64_t> standing_since_us_;  ///< the EKF's speed under 1 m/s, the phone moving
};

}  // namespace rinknav::fusion
