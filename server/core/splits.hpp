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
#include "server/fusion/ring_queue.hpp"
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

  /// The last events_kept laps and splits it returned, in order: the session so far for a
  /// dashboard that connects mid-session (hub::history_json). Kept as numbers, 40 B each, and
  /// written again as they were sent: kept as their text (about 270 B with its allocations),
  /// 500 skaters' grew the daemon 34 kB a second until the cap, 40 minutes in.
  static constexpr std::size_t events_kept = 600;
  std::size_t kept_size() const noexcept { return kept_.size(); }
  /// The kept messages, comma-separated, each the bytes protocol::msg::write gave when returned.
  void write_kept(std::string& out) const;

  /// A fused split's mark as its messages name it ("200 m").
  static std::string mark_name(int mark_m);

 private:
  const fusion::track* track_;
  const std::vector<config::loop_config>* loops_;
  std::string skater_id_;
  struct kept_event {  // no member initialisers: trivial, so the ring holds it plainly
    enum class kind : std::uint8_t { lap, loop_split, mark_split } what;
    std::int32_t to, from;  ///< loop indices (loop_split), marks in m (mark_split)
    std::int64_t lap;
    double time_s;  ///< the lap's or the split's time
    double t_s;
  };
  void keep(const kept_event& e);
  fusion::ring_queue<kept_event> kept_{events_kept};
  // Laps and loop splits.
  std::int64_t laps_ = 0;
  std::optional<std::uint64_t> finish_rtc_us_;  ///< first read of her last finish crossing (decoder time)
  std::optional<std::int64_t> finish_utc_us_;   ///< its UTC, for a lap across a decoder clock restart
  std::optional<std::size_t> last_loop_;
  std::optional<std::int64_t> last_loop_utc_us_;
  // Fused 100 m splits.
  std::optional<double> last_station_m_;  ///< the previous state's unwrapped station
  std::int64_t last_state_t_us_ = 0;
  std::optional<int> last_mark_m_;
  std::optional<std::int64_t> last_mark_cross_us_;
  std::optional<double> last_mark_at_m_;  ///< unwrapped station of the last mark crossed
};

}  // namespace rinknav::core
