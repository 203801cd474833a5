#pragma once
/// The one reading of the wall clock: server UTC, µs since 1970, stamped once on every input
/// by the I/O layers (the daemon, the bridge, the simulator, the tests' harness). The hub and
/// the estimator never read a clock.
#include <chrono>
#include <cstdint>

namespace rinknav {

inline std::int64_t utc_now_us() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

}  // namespace rinknav
