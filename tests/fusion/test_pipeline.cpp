#include "server/fusion/skater_pipeline.hpp"

#include <catch2/catch.hpp>
#include <cmath>
#include <random>

using namespace rinknav;
using Catch::Matchers::WithinAbs;

namespace {
const config::rink_config rink{"T", 110.43, 26.0, 4.0};

/// A phone lying still on a skater moving along a straight (no curve rate): only the
/// passings carry information, so in-order and late delivery must give the same state.
void imu_until(fusion::skater_pipeline& p, std::int64_t& t_us, std::int64_t until_us) {
  for (; t_us <= until_us; t_us += 10'000) p.add_imu(t_us, {0, 0, 9.80665}, {0, 0, 0});
}
}  // namespace

TEST_CASE("Pipeline: a late passing is applied at its own time (rewind and replay)", "[fusion][pipeline]") {
  const fusion::track t(rink);
  // GIVEN a skater seen at 0.79 m at t = 1 s, then at 56.0 m at t = 5.6 s (12 m/s)
  // WHEN one pipeline gets the second passing on time and another gets it after 0.05 s and
  // after 1.2 s of further IMU samples (the delays real decoders have)
  for (std::int64_t late_us : {50'000, 1'200'000}) {
    INFO("late by " << late_us << " us");
    fusion::skater_pipeline on_time(t, std::nullopt), late(t, std::nullopt);
    std::int64_t t1 = 0, t2 = 0;
    imu_until(on_time, t1, 1'000'000);
    imu_until(late, t2, 1'000'000);
    CHECK(on_time.add_passing(1'000'000, 0.79, 0.35) == fusion::skater_pipeline::passing_result::initialised);
    CHECK(late.add_passing(1'000'000, 0.79, 0.35) == fusion::skater_pipeline::passing_result::initialised);
    imu_until(on_time, t1, 5'600'000);
    CHECK(on_time.add_passing(5'600'000, 56.0, 0.35) == fusion::skater_pipeline::passing_result::accepted);
    imu_until(on_time, t1, 5'600'000 + late_us);
    imu_until(late, t2, 5'600'000 + late_us);
    CHECK(late.add_passing(5'600'000, 56.0, 0.35) == fusion::skater_pipeline::passing_result::accepted);
    // THEN both describe the same skater afterwards
    const auto a = on_time.state_at(7'000'000), b = late.state_at(7'000'000);
    CHECK_THAT(b.station_m, WithinAbs(a.station_m, 1e-6));
    CHECK_THAT(b.speed_mps, WithinAbs(a.speed_mps, 1e-6));
    CHECK_THAT(b.sigma_pos_m, WithinAbs(a.sigma_pos_m, 1e-6));
    CHECK_THAT(a.speed_mps, WithinAbs(12.0, 0.5));
  }
}

TEST_CASE("Pipeline: a passing older than the history is refused, not fused", "[fusion][pipeline]") {
  const fusion::track t(rink);
  fusion::skater_pipeline p(t, std::nullopt);
  std::int64_t tu = 0;
  imu_until(p, tu, 1'000'000);
  p.add_passing(1'000'000, 0.79, 0.35);
  imu_until(p, tu, 12'000'000);
  const auto before = p.state_at(12'000'000);
  CHECK(p.add_passing(2'000'000, 20.0, 0.35) == fusion::skater_pipeline::passing_result::too_old);
  const auto after = p.state_at(12'000'000);
  CHECK(after.station_m == before.station_m);
  CHECK(after.sigma_pos_m == before.sigma_pos_m);
}

TEST_CASE("Pipeline: a passing that arrives after a later one is fused in time order (the loops' rewind replays)",
          "[fusion][pipeline]") {
  const fusion::track t(rink);
  // GIVEN a skater at 12 m/s seen at three loops, at 1 s, 5.6 s and 9 s
  // WHEN one pipeline gets them in order, and another gets the one at 5.6 s only after the
  // one at 9 s (a decoder whose link was slow)
  fusion::skater_pipeline in_order(t, std::nullopt), shuffled(t, std::nullopt);
  std::int64_t t1 = 0, t2 = 0;
  imu_until(in_order, t1, 1'000'000);
  imu_until(shuffled, t2, 1'000'000);
  in_order.add_passing(1'000'000, 0.79, 0.35);
  shuffled.add_passing(1'000'000, 0.79, 0.35);
  imu_until(in_order, t1, 9'500'000);
  imu_until(shuffled, t2, 9'500'000);
  CHECK(in_order.add_passing(5'600'000, 56.0, 0.35) == fusion::skater_pipeline::passing_result::accepted);
  CHECK(in_order.add_passing(9'000'000, 96.79, 0.35) == fusion::skater_pipeline::passing_result::accepted);
  CHECK(shuffled.add_passing(9'000'000, 96.79, 0.35) == fusion::skater_pipeline::passing_result::accepted);
  const auto before_late = shuffled.state_at(10'000'000);
  CHECK(shuffled.add_passing(5'600'000, 56.0, 0.35) == fusion::skater_pipeline::passing_result::accepted);
  // THEN both describe the same skater, and the late passing changed the shuffled one's
  // state (it was applied before the 9 s one, whose correction was then replayed)
  const auto a = in_order.state_at(10'000'000), b = shuffled.state_at(10'000'000);
  CHECK_THAT(b.station_m, WithinAbs(a.station_m, 1e-6));
  CHECK_THAT(b.speed_mps, WithinAbs(a.speed_mps, 1e-6));
  CHECK_THAT(b.sigma_pos_m, WithinAbs(a.sigma_pos_m, 1e-6));
  CHECK(b.sigma_speed_mps < before_late.sigma_speed_mps);
  CHECK_THAT(a.station_m, WithinAbs(96.79 + 12.0, 1.0));
  CHECK_THAT(a.speed_mps, WithinAbs(12.0, 0.3));
}

TEST_CASE("Pipeline: the stroke rate is found in time, from a 100 Hz or a 30 Hz phone", "[fusion][pipeline][strokes]") {
  const fusion::track t(rink);
  // GIVEN a skater pushing 1.5 times a second: the force along her path swings 2 m/s² with
  // each push, across it 1 m/s² with every second push (the zig-zag), gravity on the phone's z
  for (const int rate_hz : {100, 30}) {
    INFO(rate_hz << " Hz");
    fusion::skater_pipeline p(t, std::nullopt);
    const double stroke_hz = 1.5;
    const std::int64_t step_us = 1'000'000 / rate_hz;
    // WHEN 6 s of samples arrive at the phone's rate
    for (std::int64_t t_us = 0; t_us <= 6'000'000; t_us += step_us) {
      const double ts = static_cast<double>(t_us) / 1e6;
      p.add_imu(t_us, {2.0 * std::sin(2 * M_PI * stroke_hz * ts), 1.0 * std::sin(M_PI * stroke_hz * ts), 9.80665},
                {0, 0, 0});
    }
    // THEN the stroke rate is the pushes' (a 30 Hz phone read as 50 Hz would give 5 Hz, or none)
    REQUIRE(p.stroke_rate_hz());
    CHECK_THAT(*p.stroke_rate_hz(), WithinAbs(stroke_hz, 0.05));
  }
}

TEST_CASE("Pipeline: a skater seen at one loop is shown moving on, unless her phone streams", "[fusion][pipeline]") {
  const fusion::track t(rink);
  const fusion::params defaults;
  const double pace_mps = defaults.loops.first_speed_mps;
  // GIVEN a skater without a phone seen once, at 0.79 m
  fusion::skater_pipeline no_phone(t, std::nullopt);
  no_phone.add_passing(1'000'000, 0.79, 0.35);
  // THEN she is shown going on at a training pace (a skater crossing a loop is moving) …
  const auto after_3s = no_phone.state_at(4'000'000);
  CHECK_THAT(after_3s.speed_mps, WithinAbs(pace_mps, 1e-9));
  CHECK_THAT(after_3s.path_m, WithinAbs(0.79 + 3 * pace_mps, 1e-6));
  // … for one lap at most: no loop has seen her since, she stands or has left the ice
  const double lap_s = t.lap_m() / pace_mps;
  const auto much_later = no_phone.state_at(1'000'000 + static_cast<std::int64_t>((lap_s + 5) * 1e6));
  CHECK(much_later.speed_mps == 0.0);
  CHECK_THAT(much_later.path_m, WithinAbs(0.79 + t.lap_m(), 1e-6));
  // GIVEN one whose phone streams (standing still: no EKF yet)
  fusion::skater_pipeline phone(t, std::nullopt);
  std::int64_t t_us = 0;
  imu_until(phone, t_us, 1'000'000);
  phone.add_passing(1'000'000, 0.79, 0.35);
  imu_until(phone, t_us, 4'000'000);
  // THEN the phone, not a guess, says when she moves: the loops alone stand at the loop
  CHECK(phone.state_at(4'000'000).speed_mps == 0.0);
  CHECK_THAT(phone.state_at(4'000'000).path_m, WithinAbs(0.79, 1e-6));
  // GIVEN one whose phone came on while she skated (shaking and turning from its first
  // sample: no rest, no standing start), seen once
  fusion::skater_pipeline joined(t, std::nullopt);
  std::mt19937 rng(5);
  std::normal_distribution<double> shake(0, 1.0);
  t_us = 0;
  const auto skate_until = [&](std::int64_t until_us) {
    for (; t_us <= until_us; t_us += 10'000)
      joined.add_imu(t_us, {shake(rng), shake(rng), 9.80665 + shake(rng)}, {0.3 * shake(rng), 0.3 * shake(rng), 0});
  };
  skate_until(1'000'000);
  joined.add_passing(1'000'000, 0.79, 0.35);
  skate_until(4'000'000);
  // THEN she is shown going on at the training pace, as without a phone, until a second
  // passing measures it (not standing at the loop: a false stop of a whole segment)
  REQUIRE_FALSE(joined.imu_active());
  CHECK_THAT(joined.state_at(4'000'000).speed_mps, WithinAbs(pace_mps, 1e-9));
  CHECK_THAT(joined.state_at(4'000'000).path_m, WithinAbs(0.79 + 3 * pace_mps, 1e-6));
}

TEST_CASE("Pipeline: before the EKF, a turn still short of the curve's rate moves no station (only well inside it)",
          "[fusion][pipeline]") {
  const fusion::track t(rink);
  const fusion::params defaults;
  // GIVEN a skater under way at 12 m/s on the straight (two passings) whose phone came on
  // while she skated (shaking from its first sample: no rest, no EKF yet) …
  fusion::skater_pipeline p(t, std::nullopt);
  std::mt19937 rng(7);
  std::normal_distribution<double> shake(0, 0.5);
  const double v_mps = 12.0, curve_rate_rad_s = v_mps / t.line_radius_m();
  const double s0_m = 0.79, t0_s = 1.0;
  const double curve_start_s = t0_s + (t.straight_m() - s0_m) / v_mps;  // when the loops reach the curve
  // … who turns into it gradually, from 3 s before it, as a skater does (the turn detector
  // calls it a curve 0.7 s before the loops' station reaches it; an arena phone that came on
  // 3 m before a curve read such a rising rate while its first windows filled)
  const auto yaw_rate = [&](double time_s) {
    const double ramp_s = 3.0, from_s = curve_start_s - 3.0;
    return curve_rate_rad_s * std::clamp((time_s - from_s) / ramp_s, 0.0, 1.0);
  };
  std::int64_t t_us = 0;
  const auto skate_until = [&](double until_s) {
    for (; t_us <= static_cast<std::int64_t>(until_s * 1e6); t_us += 10'000)
      p.add_imu(t_us, {shake(rng), v_mps * yaw_rate(t_us / 1e6) + shake(rng), 9.80665 + shake(rng)},
                {0.1 * shake(rng), 0.1 * shake(rng), yaw_rate(t_us / 1e6)});  // the force toward the centre
  };
  fusion::skater_pipeline loops_only(t, std::nullopt);
  skate_until(t0_s);
  p.add_passing(static_cast<std::int64_t>(t0_s * 1e6), s0_m, 0.35);
  loops_only.add_passing(static_cast<std::int64_t>(t0_s * 1e6), s0_m, 0.35);
  skate_until(t0_s + 4.6);
  p.add_passing(static_cast<std::int64_t>((t0_s + 4.6) * 1e6), s0_m + 4.6 * v_mps, 0.35);
  loops_only.add_passing(static_cast<std::int64_t>((t0_s + 4.6) * 1e6), s0_m + 4.6 * v_mps, 0.35);
  // WHEN she has gone on into the curve, past its entry by more than the margin
  const double end_s = curve_start_s + (defaults.turn.gyro_station_inside_m + 8.0) / v_mps;
  skate_until(end_s);
  // THEN she is shown where the loops' pace puts her: the turn while it rose (slower than the
  // curve's rate, the detector already in the curve) took nothing off (from the first tick
  // in the curve: 4.8 m here, 5.5 m at the arena's entry), and inside the curve, where its
  // rate holds, the gyro agrees with the loops
  const auto end_us = static_cast<std::int64_t>(end_s * 1e6);
  CHECK_THAT(p.state_at(end_us).station_m, WithinAbs(loops_only.state_at(end_us).station_m, 1.0));
}
