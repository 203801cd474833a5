#pragma once
/// Parsing of wall-clock strings found in SensorLog `loggingTime` and AMMC `rtc_time`.
#include <cstdint>
#include <optional>
#include <string_view>

namespace rinknav::protocol {

/// µs since 1970-01-01 UTC from `YYYY-MM-DD[ T]HH:MM:SS[.f{1,9}][ ][Z|UTC|±HH[:]MM|±HH]`.
/// A string without a zone is taken as UTC. Returns nullopt for anything else.
std::optional<std::int64_t> parse_datetime_us(std::string_view text) noexcept;

/// Days since 1970-01-01 of a proleptic Gregorian date (H. Hinnant's days_from_civil).
std::int64_t days_from_civil(int y, unsigned m, unsigned d) noexcept;

}  // namespace rinknav::protocol
