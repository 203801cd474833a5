#pragma once
/// One skater's laps and splits, from what the hub hands it: her passings (decoder time for
/// laps, UTC for loop-to-loop splits) and her fused states (the 100 m marks of the lap). No
/// I/O and no clock: it returns the messages to publish, in the order to publish them.
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "config/config.hpp"
#include "protocol/messages.hpp"
#include "server/fusion/skater_pipeline.hpp"
#include "server/fusion/track.hpp"

namespace rinknav::core {

class skater_splits {
 public:
  /// Below this a second passing of the same loop is a double read of one crossing, not a lap.
  static constexpr double min_lap_s = 5.0;
  /// Fused splits at every 100 m of the lap (stations 0, 100, 200, 300 …).
  static constexpr double fused_split_step_m = 100.0;

  skater_splits(const fusion::track& track, const std::vector<config::loop_config>& loops, std::string skater_id);

  struct passing_messages {
    std::optional<protocol::msg::lap> lap;      ///< a lap completed at the finish (loops[0])
    std::optional<protocol::msg::split> split;  ///< the split from the previous loop
  };
  /// Her passing of loops[loop] at decoder time rtc_us (laps are decoder-time differences, the
  /// loop's own clock exact) and at UTC utc_us (splits across loops need one time base).
  passing_messages on_passing(std::size_t loop, std::uint64_t rtc_us, std::int64_t utc_us);

  /// The fused 100 m splits a new state completes, their crossing times interpolated between
  /// two states; a state from the loops alone ends the run (splits resume at the next mark).
  std::vector<protocol::msg::split> on_state(const fusion::skater_state& st);

  /// Laps completed.
  std::int64_t laps() const noexcept { return laps_; }

 private:
  const fusion::track* track_;
  const std::vector<config::loop_config>* loops_;
  std::string skater_id_;
  // Laps and loop splits.
  std::int64_t laps_ = 0;
  std::optional<std::uint64_t> finish_rtc_us_;  ///< first read of her last finish crossing (decoder time)
  std::optional<std::int64_t> finish_utc_us_;   ///< its UTC, for a lap across a decoder clock restart
  std::optional<std::size_t> last_loop_;
  std::optional<std::int64_t> last_loop_utc_us_;
  // Fused 100 m splits.
  std::optional<double> last_station_m_;  ///< the previous state's unwrapped station
  std::int64_t last_state_t_us_ = 0;
  std::optional<std::string> last_mark_name_;
  std::optional<std::int64_t> last_mark_cross_us_;
  std::optional<double> last_mark_at_m_;  ///< unwrapped station of the last mark crossed
};

}  // namespace rinknav::core
