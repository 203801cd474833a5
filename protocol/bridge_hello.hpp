#pragma once
/// A bridge's hello: one text line "rinknav-bridge TOKEN\n" it sends first, before any P3
/// (which starts with 0x8E) or AMMC JSON (which starts with '{' or '['), so the server can
/// tell it from both. Sent only when the bridge is given a token; a server with
/// `listen.token` refuses a link without the right one.
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>

#include "protocol/errc.hpp"

namespace rinknav::protocol {

inline constexpr std::string_view bridge_hello_word = "rinknav-bridge";
inline constexpr std::size_t max_bridge_hello_bytes = 256;

/// The line, newline included.
std::string encode_bridge_hello(std::string_view token);

/// Looks for a hello at the start of a link's bytes. Returns the bytes it takes:
/// - ok: a hello line (its bytes, the token set, "" if the line has none);
/// - need_more: the bytes so far could start one;
/// - unknown_format: no hello (0 bytes: they are the link's P3 or AMMC);
/// - too_long: no newline within max_bridge_hello_bytes;
/// - bad_value: a control byte in the line.
std::size_t parse_bridge_hello(std::span<const std::uint8_t> in, std::string& token, errc& status) noexcept;

}  // namespace rinknav::protocol
