#pragma once
/// Who may use a port (`listen.allow`) and the shared token (`listen.token`), for the
/// network layer's sessions.
#include <array>
#include <cstdint>
#include <string_view>

#include "config/config.hpp"
#include "server/net/net.hpp"

namespace rinknav::net {

/// The address as 16 bytes, IPv4 as IPv4-mapped IPv6 (how config::network keeps it).
inline std::array<std::uint8_t, 16> v6_bytes(const asio::ip::address& a) {
  const auto v6 = a.is_v4() ? asio::ip::make_address_v6(asio::ip::v4_mapped, a.to_v4()) : a.to_v6();
  return v6.to_bytes();
}

inline bool allowed(const config::allow_list& allow, const asio::ip::address& a) {
  return allow.networks.empty() || allow.allows(v6_bytes(a));
}

/// Compares in time independent of where they differ (a token is guessed by timing otherwise).
inline bool token_matches(std::string_view expected, std::string_view given) noexcept {
  if (given.size() != expected.size()) return false;
  unsigned char diff = 0;
  for (std::size_t i = 0; i < expected.size(); ++i) diff |= static_cast<unsigned char>(expected[i] ^ given[i]);
  return diff == 0;
}

}  // namespace rinknav::net
