#pragma once
/// The constants and time conversions every part shares (one definition each).
#include <cstdint>

namespace rinknav {

/// Standard gravity, m/s²: the factor SensorLog's G units are defined by, and the gravity the
/// estimator and the simulator use.
inline constexpr double standard_gravity_mps2 = 9.80665;

/// µs (the time unit of every timestamp here) as seconds.
constexpr double seconds(std::int64_t us) noexcept { return static_cast<double>(us) / 1e6; }

}  // namespace rinknav
