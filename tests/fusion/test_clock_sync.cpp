#include "server/fusion/clock_sync.hpp"

#include <catch2/catch.hpp>
#include <random>

#include "server/fusion/track.hpp"
#include "server/fusion/track_filter.hpp"

using namespace rinknav::fusion;
using Catch::Matchers::WithinAbs;

TEST_CASE("Phone clock: offset and drift through Wi-Fi delay, a stall and a restart", "[fusion][clock]") {
  // GIVEN a phone whose clock runs 40 ppm fast and reads 3 s-since-boot 1e9 s before UTC,
  // seen through one-sided Wi-Fi delay of 2–300 ms (exponential) at 100 Hz
  std::mt19937 rng(7);
  std::exponential_distribution<double> delay_s(1 / 0.03);
  phone_clock clock;
  const double true_offset_s = 1.765e9, drift = 40e-6;
  auto sensor_at = [&](double utc_s) { return (utc_s - true_offset_s) * (1 + drift); };
  double utc = true_offset_s + 1000;
  for (int k = 0; k < 9000; ++k, utc += 0.01) {
    double d = 0.002 + std::min(delay_s(rng), 0.3);
    // WHEN a 3 s stall holds datagrams back (they then arrive in a burst)
    if (k > 6000 && k < 6300) d += (6300 - k) * 0.01;
    clock.observe(sensor_at(utc), static_cast<std::int64_t>((utc + d) * 1e6));
  }
  // THEN sensor time maps to UTC within a few ms, and the drift is seen
  const double probe_utc = utc - 0.5;
  const auto mapped = clock.to_utc_us(sensor_at(probe_utc));
  REQUIRE(mapped);
  CHECK_THAT(*mapped / 1e6 - probe_utc, WithinAbs(0.0, 0.006));
  CHECK_THAT(clock.drift_ppm(), WithinAbs(-40, 15));
  // WHEN the phone restarts (sensor time back near zero)
  CHECK(clock.observe(5.0, static_cast<std::int64_t>(utc * 1e6)));
  // THEN the old epoch is dropped and the new one used
  const auto after = clock.to_utc_us(5.5);
  REQUIRE(after);
  CHECK_THAT(*after / 1e6 - (utc + 0.5), WithinAbs(0.0, 0.01));
}

TEST_CASE("Decoder clock: GET_TIME with the smallest round trip wins, fallbacks say so", "[fusion][clock]") {
  // GIVEN a decoder 2 h ahead, answered with asymmetric delays
  decoder_clock c;
  CHECK(c.current_source() == decoder_clock::source::none);
  const std::int64_t off_us = 7200LL * 1000000;
  c.observe_get_time(1000000, 1300000, 1100000 + off_us);  // slow: 300 ms RTT, reply skewed
  c.observe_get_time(2000000, 2004000, 2002000 + off_us);  // fast: 4 ms RTT
  CHECK(c.current_source() == decoder_clock::source::get_time);
  CHECK_THAT(*c.offset_s(), WithinAbs(7200.0, 0.001));
  CHECK(c.sigma_s() <= 0.0021);
  // Config offset beats arrival times; arrival is the last resort, and less certain.
  decoder_clock cfg(-3600.0);  // the RTC is 1 h behind UTC
  CHECK(cfg.current_source() == decoder_clock::source::config);
  CHECK(cfg.to_utc_us(1'000'000'000'000) == 1'000'000'000'000 + 3'600'000'000LL);
  CHECK_THAT(*cfg.offset_s(), WithinAbs(-3600.0, 1e-9));
  decoder_clock arr;
  arr.observe_arrival(10'900'000, 10'000'000 + 5'000'000);  // 0.9 s late
  arr.observe_arrival(20'200'000, 20'000'000 + 5'000'000);  // 0.2 s late (the minimum)
  CHECK(arr.current_source() == decoder_clock::source::arrival);
  CHECK_THAT(*arr.offset_s(), WithinAbs(5.0, 0.001));
  CHECK(arr.sigma_s() > c.sigma_s());
}

TEST_CASE("Track geometry and the first track filter", "[fusion][track]") {
  rinknav::config::rink_config rink{"T", 110.43, 26.0, 4.0};
  track t(rink);
  CHECK_THAT(t.lap_m(), WithinAbs(387.3635, 1e-3));
  auto p0 = t.at(0);
  CHECK_THAT(p0.x_m, WithinAbs(-55.215, 1e-9));
  CHECK_THAT(p0.y_m, WithinAbs(-26.5, 1e-9));
  auto apex = t.at(110.43 + 3.14159265358979 * 26.5 / 2);
  CHECK_THAT(apex.x_m, WithinAbs(55.215 + 26.5, 1e-6));
  CHECK_THAT(apex.heading_rad, WithinAbs(3.14159265358979 / 2, 1e-6));
  CHECK(t.in_curve(150, 8));
  CHECK_FALSE(t.in_curve(50, 8));
  CHECK_THAT(t.circular_diff(1, 386), WithinAbs(2.3635, 1e-3));
  // GIVEN passings of a skater at a steady 12 m/s at two loops 100 m apart
  track_filter f(t);
  f.init(0, 0.79);
  CHECK(f.fuse_passing(8'333'333, 100.79, 0.35));
  CHECK_THAT(f.speed_mps(), WithinAbs(12.0, 0.5));
  // WHEN a passing claims the skater is 60 m from where the filter is sure she is
  CHECK_FALSE(f.fuse_passing(9'500'000, 180.0, 0.35));  // gated
}

TEST_CASE("Loops filter: after a standing start and a long gap the next loop is ahead, not half a lap back",
          "[fusion][track]") {
  rinknav::config::rink_config rink{"T", 110.43, 26.0, 4.0};
  track t(rink);
  // GIVEN a skater seen at the start loop just after a standing start (speed not known yet),
  // then no passing for 23 s (a missed detection and two dead loops)
  track_filter f(t);
  f.init(0, 0.79);
  // WHEN the loop at 257.06 m sees her: the nearest crossing to a standing prediction would be
  // 130 m behind the start, the one ahead is 256 m on
  REQUIRE(f.fuse_passing(23'250'000, 257.06, 0.35));
  // THEN she went forward, at about 11 m/s
  CHECK_THAT(f.distance_m(), WithinAbs(257.06, 1.0));
  CHECK_THAT(f.speed_mps(), WithinAbs(256.27 / 23.25, 2.0));
  // and the next passing of the start loop is a lap on from the first
  REQUIRE(f.fuse_passing(35'000'000, 0.79, 0.35));
  CHECK_THAT(f.distance_m(), WithinAbs(0.79 + t.lap_m(), 1.0));
}

TEST_CASE("Phone clock: a clock stepped forward starts a new epoch, a slow datagram does not", "[fusion][clock]") {
  // GIVEN a phone streaming at 100 Hz for 20 s, each datagram 5-25 ms late
  phone_clock clock;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> delay_s(0.005, 0.025);
  const double offset_s = 1.765e9;
  double sensor_s = 500;
  for (int k = 0; k < 2000; ++k, sensor_s += 0.01)
    CHECK_FALSE(clock.observe(sensor_s, static_cast<std::int64_t>((sensor_s + offset_s + delay_s(rng)) * 1e6)));
  // WHEN one datagram is held back 1.5 s by the Wi-Fi (its offset 1.5 s above the envelope)
  CHECK_FALSE(clock.observe(sensor_s, static_cast<std::int64_t>((sensor_s + offset_s + 1.5) * 1e6)));
  // THEN nothing changes: delay only ever makes a datagram later
  CHECK_THAT(*clock.to_utc_us(sensor_s) / 1e6 - (sensor_s + offset_s), WithinAbs(0.0, 0.01));
  // WHEN the phone's clock steps 100 s forward (sensor time jumps ahead, arrivals do not)
  const double stepped_s = sensor_s + 100;
  CHECK(clock.observe(stepped_s, static_cast<std::int64_t>((sensor_s + offset_s + 0.01) * 1e6)));
  // THEN the new epoch maps the stepped clock to the arrival times
  for (int k = 1; k < 300; ++k)
    clock.observe(stepped_s + k * 0.01,
                  static_cast<std::int64_t>((sensor_s + offset_s + 0.01 + k * 0.01 + delay_s(rng)) * 1e6));
  CHECK_THAT(*clock.to_utc_us(stepped_s + 2.0) / 1e6 - (sensor_s + offset_s + 2.0), WithinAbs(0.0, 0.03));
}
