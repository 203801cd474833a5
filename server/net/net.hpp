#pragma once
/// The one way Asio is included: <utility> first (Boost 1.74's awaitable.hpp uses
/// std::exchange without it, a hard error on g++ 12; STYLE.md §7 pitfall 1).
#include <utility>  // before Asio: Boost 1.74's awaitable.hpp uses std::exchange

#include <boost/asio.hpp>
#include <chrono>
#include <cstdint>

#include "server/net/utc_clock.hpp"

namespace rinknav::net {
namespace asio = boost::asio;
using asio::awaitable;
using asio::use_awaitable;
using asio::ip::tcp;
using asio::ip::udp;

using rinknav::utc_now_us;  ///< server/net/utc_clock.hpp
using rinknav::wall_clock_step;
}  // namespace rinknav::net
