#pragma once
/// The bridge's own lines on its link to rinknavd, beside the P3 or AMMC it relays:
/// - its hello, one text line "rinknav-bridge [+acks] [TOKEN]\n" sent first, before any P3
///   (which starts with 0x8E) or AMMC JSON (which starts with '{' or '['), so the server can
///   tell it from both. A server with `listen.token` refuses a link without the right token.
///   "+acks" asks the server to acknowledge the passings it keeps; words starting with '+'
///   are options (those not known here are ignored), the one other word is the token.
/// - the server's acknowledgement, "rinknav-ack N\n" between the P3 records it sends back: of
///   the passing records this link has carried since it opened (P3 passings and AMMC lines,
///   in order), the first N are kept (published or known, and saved for a restart). After a
///   lost link the bridge sends again what follows them.
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>

#include "protocol/errc.hpp"

namespace rinknav::protocol {

inline constexpr std::string_view bridge_hello_word = "rinknav-bridge";
inline constexpr std::string_view bridge_acks_option = "+acks";
inline constexpr std::size_t max_bridge_hello_bytes = 256;

struct bridge_hello {
  std::string token;  ///< "" when the line has none
  bool acks = false;  ///< "+acks"
};

/// The line, newline included.
std::string encode_bridge_hello(const bridge_hello& hello);

/// Looks for a hello at the start of a link's bytes. Returns the bytes it takes:
/// - ok: a hello line (its bytes, `hello` set);
/// - need_more: the bytes so far could start one;
/// - unknown_format: no hello (0 bytes: they are the link's P3 or AMMC);
/// - too_long: no newline within max_bridge_hello_bytes;
/// - bad_value: a control byte in the line, or two tokens.
std::size_t parse_bridge_hello(std::span<const std::uint8_t> in, bridge_hello& hello, errc& status) noexcept;

inline constexpr std::string_view bridge_ack_word = "rinknav-ack";
inline constexpr std::size_t max_bridge_ack_bytes = 40;

/// The line, newline included.
std::string encode_bridge_ack(std::uint64_t passings);

/// Looks for an acknowledgement at the start of the server's bytes. Returns the bytes it takes:
/// - ok: an ack (its bytes, `passings` set);
/// - need_more: the bytes so far could start one;
/// - unknown_format: no ack (0 bytes: P3 follows);
/// - too_long: no newline within max_bridge_ack_bytes;
/// - bad_value: the word without a decimal count under 2^63.
std::size_t parse_bridge_ack(std::span<const std::uint8_t> in, std::uint64_t& passings, errc& status) noexcept;

}  // namespace rinknav::protocol
