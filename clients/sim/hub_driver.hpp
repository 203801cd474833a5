#pragma once
/// Drives a hub with a simulated arena in simulated time (10 ms a step), as the daemon would
/// be driven at a rink: each phone its own UDP source, each decoder a TCP link opened at the
/// start, and the decoders answering what the hub sends them (GET_TIME a couple of
/// milliseconds later, RESEND with the passings asked for). The one such driver: the
/// benchmark and the hub's tests both use it.
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "clients/sim/arena.hpp"
#include "config/config.hpp"
#include "server/core/hub.hpp"

namespace rinknav::sim {

class hub_driver {
 public:
  /// What the hub sent each decoder (fill it from the hub's outputs' send_to).
  using requests = std::vector<std::pair<std::string, std::vector<std::uint8_t>>>;

  /// `sent`: what the hub's outputs were asked to send; without it the decoders answer nothing
  /// (their clocks then come from the passings' arrival).
  hub_driver(core::hub& h, arena& a, const config::config& cfg, std::int64_t start_us, requests* sent);
  /// One step at t: the arena's datagrams and decoder bytes up to t, replies now due, the
  /// hub's clock, then the decoders' answers to what it sent (due a few ms on). Truth
  /// samples are appended when asked for.
  void step(std::int64_t t_us, std::vector<truth_sample>* truth = nullptr);
  /// Steps from the start (or the last step) to `until_us`, 10 ms at a time.
  void run_until(std::int64_t until_us, std::vector<truth_sample>* truth = nullptr);
  static std::string phone_source(std::size_t phone) { return "udp:127.0.0.1:" + std::to_string(40000 + phone); }

 private:
  struct delayed {
    std::int64_t at_us;
    std::size_t decoder;
    std::vector<std::uint8_t> bytes;
  };
  void answer(std::int64_t t_us);

  core::hub* hub_;
  arena* arena_;
  const config::config* cfg_;
  requests* sent_;
  std::int64_t next_us_;
  std::vector<event> events_;
  std::vector<delayed> replies_;
};

}  // namespace rinknav::sim
