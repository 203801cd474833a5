// The process clock: monotonic, told in UTC, following the wall clock's slew but never its steps.
#include <catch2/catch.hpp>

#include "server/net/utc_clock.hpp"

using rinknav::monotonic_utc;

TEST_CASE("Clock: a wall clock set back or forward an hour is not followed, and is reported", "[clock]") {
  constexpr std::int64_t utc0 = 1'765'000'000'000'000, steady0 = 5'000'000'000;
  monotonic_utc c;
  CHECK(c.now(utc0, steady0) == utc0);
  // WHEN the wall clock is set back an hour 10 s in
  CHECK(c.now(utc0 + 10'000'000, steady0 + 10'000'000) == utc0 + 10'000'000);
  const std::int64_t back = c.now(utc0 + 10'050'000 - 3'600'000'000, steady0 + 10'050'000);
  // THEN the time goes on from where it was, 50 ms later, and the step is reported
  CHECK(back == utc0 + 10'050'000);
  CHECK(c.wall_step_us() == -3'600'000'000);
  CHECK(c.steps() == 1);
  // AND for the next minute it advances with the monotonic clock, never back
  bool steady = true;
  for (std::int64_t k = 1; k <= 600; ++k) {
    const std::int64_t t = c.now(utc0 + 10'050'000 - 3'600'000'000 + k * 100'000, steady0 + 10'050'000 + k * 100'000);
    steady = steady && t == back + k * 100'000;
  }
  CHECK(steady);
  // WHEN it is set right again, then forward an hour
  c.now(utc0 + 70'100'000, steady0 + 70'100'000);
  CHECK(c.wall_step_us() == 0);
  CHECK(c.now(utc0 + 71'000'000 + 3'600'000'000, steady0 + 71'000'000) == utc0 + 71'000'000);
  CHECK(c.wall_step_us() == 3'600'000'000);
  CHECK(c.steps() == 2);
}

TEST_CASE("Clock: the wall clock's slew is followed, at most 0.1 %, and time never goes back", "[clock]") {
  constexpr std::int64_t utc0 = 1'765'000'000'000'000, steady0 = 0;
  monotonic_utc c;
  c.now(utc0, steady0);
  // GIVEN NTP slewing the wall clock 500 ms ahead of the monotonic one over 1000 s (500 ppm)
  std::int64_t last = utc0;
  bool forward = true;
  for (std::int64_t k = 1; k <= 10'000; ++k) {
    const std::int64_t steady = steady0 + k * 100'000, wall = utc0 + k * 100'000 + k * 50;
    const std::int64_t t = c.now(wall, steady);
    forward = forward && t > last;
    last = t;
  }
  CHECK(forward);
  // THEN it is followed to the µs (the slew is within the 0.1 % allowed)
  CHECK(last == utc0 + 10'000 * 100'000 + 10'000 * 50);
  CHECK(c.wall_step_us() == 0);
  // AND an offset of 0.9 s that appears at once (under a step) is taken in at 1 ms a second
  const std::int64_t base = last;
  const std::int64_t t1 = c.now(base + 1'000'000 + 900'000, steady0 + 1'000'000'000 + 1'000'000);
  CHECK(t1 == base + 1'000'000 + 1'000);
  CHECK(c.steps() == 0);
}
