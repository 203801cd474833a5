#pragma once
/// The one reading of the clock: server UTC, µs since 1970, stamped once on every input by
/// the I/O layers (the daemon, the bridge, the simulator, the tests' harness). The hub and the
/// estimator never read a clock.
///
/// It is the monotonic clock told in UTC, not the wall clock: a wall clock stepped back would
/// stop the hub's ticks, expiry and GET_TIME requests and drop phone samples as late, a step
/// forward would publish a burst. The wall clock is followed only as NTP slews it (at most
/// 0.1 %); a step over 1 s is not followed, and is reported (wall_step_us()).
#include <chrono>
#include <cstdint>
#include <mutex>
#include <utility>

namespace rinknav {

class monotonic_utc {
 public:
  static constexpr std::int64_t step_us = 1'000'000;  ///< a wall clock this far off was set, not slewed
  static constexpr std::int64_t max_slew_ppm = 1000;  ///< above what NTP slews (500 ppm)

  /// The time to use, given the wall clock and the monotonic clock read together. Never goes
  /// back, whatever the wall clock does.
  std::int64_t now(std::int64_t wall_us, std::int64_t steady_us) noexcept {
    if (!started_) {
      started_ = true;
      base_us_ = wall_us - steady_us;
      last_steady_us_ = steady_us;
    }
    const std::int64_t elapsed_us = steady_us - last_steady_us_;
    last_steady_us_ = steady_us;
    const std::int64_t error_us = wall_us - (base_us_ + steady_us);
    if (error_us > step_us || error_us < -step_us) {
      if (wall_step_us_ == 0) ++steps_;
      wall_step_us_ = error_us;
    } else {
      wall_step_us_ = 0;
      const std::int64_t limit_us = elapsed_us * max_slew_ppm / 1'000'000;
      base_us_ += error_us > limit_us ? limit_us : error_us < -limit_us ? -limit_us : error_us;
    }
    return base_us_ + steady_us;
  }
  /// The wall clock minus this one, while they are over step_us apart (0 otherwise).
  std::int64_t wall_step_us() const noexcept { return wall_step_us_; }
  /// How many times the wall clock was seen stepping away.
  std::uint64_t steps() const noexcept { return steps_; }

 private:
  bool started_ = false;
  std::int64_t base_us_ = 0;  ///< UTC at steady 0
  std::int64_t last_steady_us_ = 0;
  std::int64_t wall_step_us_ = 0;
  std::uint64_t steps_ = 0;
};

/// The process's clock (one per process, read under a lock: the tests' harness has threads).
struct process_clock {
  std::mutex mu;
  monotonic_utc clock;
  static process_clock& get() {
    static process_clock c;
    return c;
  }
};

inline std::int64_t utc_now_us() {
  using namespace std::chrono;
  auto& pc = process_clock::get();
  std::lock_guard lock(pc.mu);
  return pc.clock.now(duration_cast<microseconds>(system_clock::now().time_since_epoch()).count(),
                      duration_cast<microseconds>(steady_clock::now().time_since_epoch()).count());
}

/// What the process clock last saw of the wall clock (for /healthz and /metrics).
inline std::pair<std::int64_t, std::uint64_t> wall_clock_step() {
  auto& pc = process_clock::get();
  std::lock_guard lock(pc.mu);
  return {pc.clock.wall_step_us(), pc.clock.steps()};
}

}  // namespace rinknav
