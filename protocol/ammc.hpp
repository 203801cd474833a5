#pragma once
/// AMM Converter (AMMC) JSON: what `ammc-amb -w PORT` emits over WebSocket, one object or an
/// array of objects per message (research/mylaps.md §2). Only PASSING is used for fusion.
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "protocol/errc.hpp"

namespace rinknav::protocol::ammc {

enum class message_kind : std::uint8_t { passing, status, other };

struct message {
  message_kind kind = message_kind::other;
  std::string msg;                                ///< the "msg" value as sent
  std::string decoder_id;                         ///< as sent (a hex string in AMMC)
  std::optional<std::uint32_t> decoder_id_value;  ///< decoder_id read as hex (the P3 0x81 value)
  std::optional<std::uint32_t> passing_number;
  std::optional<std::uint32_t> transponder;
  std::optional<std::string> tran_code;
  std::optional<std::int64_t> rtc_time_us;  ///< "YYYY-MM-DD HH:MM:SS.ffffff +zz:zz" → µs
  std::optional<std::uint32_t> strength;
  std::optional<std::uint32_t> hits;
};

/// Parses one AMMC WebSocket payload. Appends each object to `out`; returns ok, bad_json, or
/// missing_field/bad_value when a PASSING lacks transponder or a parsable rtc_time (that
/// object is then not appended; the others are).
errc parse(std::string_view text, std::vector<message>& out) noexcept;

}  // namespace rinknav::protocol::ammc
