#pragma once
/// The recording's line format, one raw input per line (JSON Lines):
///   {"t_us":<arrival, µs UTC>,"ev":"<kind>","src":"<where from>","hex":"<the bytes>"}
/// Encoding and decoding only; the recorder and the session reader do the file I/O.
#include <cstdint>
#include <span>
#include <string>
#include <string_view>

#include "protocol/errc.hpp"

namespace rinknav::protocol {

/// One recorded event as read back.
struct recorded_event {
  std::int64_t t_us = 0;
  std::string ev, src;
  std::string bytes;
};

/// Appends one line (with its newline) to `out`; ev and src are escaped, so any id is safe.
void append_recorded_line(std::string& out, std::int64_t t_us, std::string_view ev, std::string_view src,
                          std::span<const std::uint8_t> bytes);

/// Parses one line (without its newline): ok, bad_json (not a JSON object: a line cut by a
/// crash), missing_field (t_us, ev, src or hex absent or of the wrong type) or bad_value (hex
/// of odd length or with a non-hex digit). `out` is written only on ok. Never throws.
errc parse_recorded_line(std::string_view line, recorded_event& out) noexcept;

}  // namespace rinknav::protocol
