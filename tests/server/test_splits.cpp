// A skater's laps and splits on their own: passings and fused states in, messages out,
// against times worked out by hand.
#include "server/core/splits.hpp"

#include <catch2/catch.hpp>

using namespace rinknav;
using Catch::Matchers::WithinAbs;

namespace {
const config::rink_config rink{"T", 110.43, 26.0, 4.0};  // lap 2·110.43 + 2π·26.5 = 387.36441 m
const std::vector<config::loop_config> loops{{"finish", 0.79, "d1"}, {"curve", 152.06, "d2"}, {"back", 250.0, "d3"}};
constexpr std::int64_t t0_us = 1'765'000'000'000'000;
constexpr std::uint64_t rtc0_us = 1'000'000'000;  ///< the decoders' clock at t0 (unrelated to UTC)

fusion::skater_state fused_at(std::int64_t t_us, double station_m) {
  fusion::skater_state st;
  st.t_us = t_us;
  st.station_m = station_m;
  st.imu = true;
  return st;
}
}  // namespace

TEST_CASE("Splits: laps from decoder time, the first read of a crossing counts", "[server][splits]") {
  const fusion::track track(rink);
  core::skater_splits sp(track, loops, "s1");
  // GIVEN the finish crossed at 0 s: no lap yet
  CHECK_FALSE(sp.on_passing(0, rtc0_us, t0_us).lap);
  // WHEN it reads her again 0.4 s later (a double read), then at 33.517 s
  CHECK_FALSE(sp.on_passing(0, rtc0_us + 400'000, t0_us + 400'000).lap);
  const auto lap = sp.on_passing(0, rtc0_us + 33'517'000, t0_us + 33'517'250).lap;
  // THEN one lap of 33.517 s (decoder time, not UTC), at the crossing's UTC
  REQUIRE(lap);
  CHECK(lap->skater == "s1");
  CHECK(lap->lap == 1);
  CHECK(lap->lap_time == 33.517);
  CHECK_THAT(lap->t, WithinAbs(static_cast<double>(t0_us + 33'517'250) / 1e6, 1e-6));
  CHECK(sp.laps() == 1);
  // AND a passing delivered late that is older than the last (a RESEND) is not a lap
  CHECK_FALSE(sp.on_passing(0, rtc0_us + 20'000'000, t0_us + 20'000'000).lap);
  const auto lap2 = sp.on_passing(0, rtc0_us + 66'000'000, t0_us + 66'000'000).lap;
  REQUIRE(lap2);
  CHECK(lap2->lap == 2);
  CHECK_THAT(lap2->lap_time, WithinAbs(66.0 - 33.517, 1e-9));
}

TEST_CASE("Splits: loop to loop, on one time base, named by the loops", "[server][splits]") {
  const fusion::track track(rink);
  core::skater_splits sp(track, loops, "s2");
  // GIVEN her first passing (finish): nothing to split from
  CHECK_FALSE(sp.on_passing(0, rtc0_us, t0_us).split);
  // WHEN she reaches the curve loop 12.25 s later, and the back loop 8.5 s after that
  const auto to_curve = sp.on_passing(1, 5, t0_us + 12'250'000).split;  // another decoder: its own clock
  const auto to_back = sp.on_passing(2, 7, t0_us + 20'750'000).split;
  // THEN each split is named by both loops and timed in UTC
  REQUIRE(to_curve);
  CHECK(to_curve->skater == "s2");
  CHECK(to_curve->from_loop == "finish");
  CHECK(to_curve->loop == "curve");
  CHECK_THAT(to_curve->split_time, WithinAbs(12.25, 1e-9));
  CHECK_FALSE(to_curve->fused);
  REQUIRE(to_back);
  CHECK(to_back->from_loop == "curve");
  CHECK_THAT(to_back->split_time, WithinAbs(8.5, 1e-9));
  // AND a second read of the back loop 0.2 s on is no split and moves nothing
  CHECK_FALSE(sp.on_passing(2, 9, t0_us + 20'950'000).split);
  const auto to_finish = sp.on_passing(0, rtc0_us + 40'000'000, t0_us + 40'000'000).split;
  REQUIRE(to_finish);
  CHECK_THAT(to_finish->split_time, WithinAbs(40.0 - 20.75, 1e-9));
}

TEST_CASE("Splits: fused 100 m marks, crossing times interpolated, each mark once", "[server][splits]") {
  const fusion::track track(rink);
  core::skater_splits sp(track, loops, "s1");
  // GIVEN fused states every 0.1 s of a skater at 10 m/s from station 50 m
  std::vector<protocol::msg::split> splits;
  for (int k = 0; k <= 400; ++k) {
    auto out = sp.on_state(fused_at(t0_us + k * 100'000, 50.0 + k * 1.0));
    splits.insert(splits.end(), out.begin(), out.end());
  }
  // THEN the marks 100, 200, 300 m and the next lap's 0 m (at 387.36441 m) are crossed: the
  // first gives no split (nothing before it), each next one the time since the previous
  REQUIRE(splits.size() == 3);
  CHECK(splits[0].from_loop == "100 m");
  CHECK(splits[0].loop == "200 m");
  CHECK_THAT(splits[0].split_time, WithinAbs(10.0, 1e-5));
  CHECK_THAT(splits[0].t, WithinAbs(static_cast<double>(t0_us) / 1e6 + 15.0, 1e-5));  // 200 m at 15 s
  CHECK(splits[0].fused);
  CHECK(splits[1].loop == "300 m");
  CHECK(splits[2].from_loop == "300 m");
  CHECK(splits[2].loop == "0 m");
  CHECK_THAT(splits[2].split_time, WithinAbs(8.736441, 1e-5));  // 2·110.43 + 2π·26.5 − 300 m at 10 m/s
  // WHEN the station is corrected back across the last mark and she crosses it again
  CHECK(sp.on_state(fused_at(t0_us + 40'100'000, 380.0 + 5.0)).empty());
  CHECK(sp.on_state(fused_at(t0_us + 40'200'000, 392.0)).empty());
  // THEN it is not split twice; the next mark is
  std::vector<protocol::msg::split> later;
  for (int k = 1; k <= 100; ++k) {
    auto out = sp.on_state(fused_at(t0_us + 40'200'000 + k * 100'000, 392.0 + k * 1.0));
    later.insert(later.end(), out.begin(), out.end());
  }
  REQUIRE(later.size() == 1);
  CHECK(later[0].from_loop == "0 m");
  CHECK(later[0].loop == "100 m");
  // AND a state from the loops alone ends the run: the first mark after it starts a new one
  fusion::skater_state loops_only = fused_at(t0_us + 60'000'000, 500.0);
  loops_only.imu = false;
  CHECK(sp.on_state(loops_only).empty());
  std::vector<protocol::msg::split> resumed;
  for (int k = 0; k <= 150; ++k) {
    auto out = sp.on_state(fused_at(t0_us + 61'000'000 + k * 100'000, 505.0 + k * 1.0));
    resumed.insert(resumed.end(), out.begin(), out.end());
  }
  // 505 → 655 m crosses 587.36 m (200 m) and nothing else: no split yet (no mark before it)
  CHECK(resumed.empty());
}

TEST_CASE("Splits: the last events_kept laps and splits are kept, written as they were returned", "[server][splits]") {
  const fusion::track track(rink);
  core::skater_splits sp(track, loops, "s3");
  // GIVEN laps of the finish and the back loop, and fused states crossing the 100 m marks,
  // until she has returned more events than are kept
  std::vector<std::string> returned;  // each message's text, as the hub publishes it
  auto text = [](const auto& m) {
    std::string s;
    protocol::msg::write(s, m);
    return s;
  };
  std::int64_t t_us = t0_us;
  double station_m = 0.79;
  for (int lap = 0; returned.size() < core::skater_splits::events_kept + 40; ++lap) {
    for (int k = 0; k < 320; ++k) {  // 32 s a lap at 12.1 m/s, a state every 0.1 s
      t_us += 100'000;
      station_m += 1.21;
      for (const auto& m : sp.on_state(fused_at(t_us, station_m))) returned.push_back(text(m));
      if (k == 0 || k == 200) {  // the finish, then the back loop (another decoder's clock)
        const std::size_t loop = k == 0 ? 0 : 2;
        const auto out = sp.on_passing(loop, loop == 0 ? rtc0_us + static_cast<std::uint64_t>(t_us - t0_us) : 7, t_us);
        if (out.lap) returned.push_back(text(*out.lap));
        if (out.split) returned.push_back(text(*out.split));
      }
    }
  }
  // THEN the last events_kept of them are kept, in order, each the bytes it was returned as
  REQUIRE(sp.kept_size() == core::skater_splits::events_kept);
  std::string expected;
  for (std::size_t i = returned.size() - core::skater_splits::events_kept; i < returned.size(); ++i) {
    if (!expected.empty()) expected += ',';
    expected += returned[i];
  }
  std::string kept;
  sp.write_kept(kept);
  CHECK(kept == expected);
  // AND all three kinds are among them
  CHECK(kept.find("\"type\":\"lap\"") != std::string::npos);
  CHECK(kept.find("\"source\":\"loops\"") != std::string::npos);
  CHECK(kept.find("\"from_loop\":\"200 m\"") != std::string::npos);
}
