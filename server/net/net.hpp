#pragma once
/// The one way Asio is included: <utility> first (Boost 1.74's awaitable.hpp uses
/// std::exchange without it, a hard error on g++ 12; STYLE.md §7 pitfall 1).
#include <utility>
#include <boost/asio.hpp>
#include <chrono>
#include <cstdint>

namespace rinknav::net {
namespace asio = boost::asio;
using asio::awaitable;
using asio::use_awaitable;
using asio::ip::tcp;
using asio::ip::udp;

/// Server UTC time, µs since 1970: the receive time stamped once on every input.
inline std::int64_t utc_now_us() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
}
}  // namespace rinknav::net
