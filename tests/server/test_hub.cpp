#include "server/core/hub.hpp"

#include <catch2/catch.hpp>
#include <spdlog/spdlog.h>

using namespace rinknav;

namespace {
struct captured_outputs final : core::outputs {
  std::vector<std::string> published;
  void publish(core::message_kind, const std::string&, std::shared_ptr<const std::string> json) override { published.push_back(*json); }
  void send_to(const std::string&, std::vector<std::uint8_t>) override {}
};
std::span<const std::uint8_t> bytes(const std::string& s) { return {reinterpret_cast<const std::uint8_t*>(s.data()), s.size()}; }
}  // namespace

TEST_CASE("Hub: a flood of senders cannot grow memory without bound", "[server][hub]") {
  spdlog::set_level(spdlog::level::warn);  // one info line per new device is 256 lines here
  std::string err;
  auto cfg = config::parse(R"({"skaters":[{"id":"s1","imu_device":"ada"}]})", err);
  REQUIRE(cfg);
  captured_outputs out;
  core::hub h(*cfg, out, nullptr, false);
  const std::string csv = "gyroTimestamp_sinceReboot(s),gyroRotationX(rad/s),gyroRotationY(rad/s),gyroRotationZ(rad/s),deviceID(txt)\n";
  std::int64_t t = 1'765'000'000'000'000;
  // GIVEN 1500 distinct senders, each with its own CSV header and an unknown device id
  for (int i = 0; i < 1500; ++i, t += 1000)
    h.on_udp(t, "udp:10.9.0." + std::to_string(i), bytes(csv + "1,0,0,0,dev" + std::to_string(i) + "\n"));
  // THEN only the capped number of CSV column maps and unknown devices are kept; the rest
  // are counted, not stored
  const auto m = h.metrics_text();
  CHECK(m.find("rinknav_rejected_total{port=\"imu_udp\",reason=\"csv_source_cap\"} 476") != std::string::npos);
  CHECK(m.find("rinknav_unknown_devices 256") != std::string::npos);
  CHECK(m.find("rinknav_imu_samples_dropped_total{reason=\"unknown_device_cap\"} 768") != std::string::npos);
  // WHEN a minute passes with none of them sending
  h.advance_to(t + 61'000'000);
  // THEN both are expired and new senders are accepted again
  h.advance_to(t + 63'000'000);
  CHECK(h.metrics_text().find("rinknav_unknown_devices 0") != std::string::npos);
  h.on_udp(t + 63'500'000, "udp:10.9.1.1", bytes(csv + "2,0,0,0,ada\n"));
  CHECK(h.metrics_text().find("rinknav_imu_samples_dropped_total{reason=\"incomplete\"} 1") != std::string::npos);
}
