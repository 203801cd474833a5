// The estimator's parts on their own, each against values worked out by hand.
#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <numbers>
#include <optional>
#include <random>
#include <set>
#include <string>

#include "server/fusion/consistency.hpp"
#include "server/fusion/delayed_ekf.hpp"
#include "server/fusion/delayed_loops.hpp"
#include "server/fusion/divergence_guard.hpp"
#include "server/fusion/imu_history.hpp"
#include "server/fusion/odometer.hpp"
#include "server/fusion/params.hpp"
#include "server/fusion/ring_queue.hpp"
#include "server/fusion/start_alignment.hpp"
#include "server/fusion/still_detector.hpp"
#include "server/fusion/stroke_cycle.hpp"
#include "server/fusion/stroke_rate.hpp"
#include "server/fusion/track_filter.hpp"
#include "server/fusion/turn_detector.hpp"

using namespace rinknav;
using Catch::Matchers::WithinAbs;

namespace {
const config::rink_config rink{"T", 110.43, 26.0, 4.0};
const Eigen::Vector3d gravity_up{0, 0, 9.80665};

/// A phone lying still for 1.5 s (a rest, fixed at 10 Hz), then the rest's end: the standing
/// start's pushes begin at the returned time.
std::int64_t rest_then_start(fusion::start_alignment& start, fusion::imu_history& h) {
  std::int64_t t_us = 0;
  for (; t_us <= 1'500'000; t_us += 10'000) {
    const auto seq = h.push(t_us, gravity_up, Eigen::Vector3d::Zero());
    start.add(h.at(seq), 0.01, t_us % 100'000 == 0, h);
  }
  start.begin_start(t_us);
  return t_us;
}
}  // namespace

TEST_CASE("ring_queue: first in first out through wraps, growth while wrapped and truncation", "[fusion][parts]") {
  // GIVEN elements without a default constructor (as the EKF's snapshots are)
  struct item {
    explicit item(int v) : value(v) {}
    int value;
  };
  fusion::ring_queue<item> q;
  const auto holds = [&q](int first, int last) {  // exactly first … last, in order
    if (q.size() != static_cast<std::size_t>(last - first + 1)) return false;
    for (int i = first; i <= last; ++i)
      if (q[static_cast<std::size_t>(i - first)].value != i) return false;
    return q.front().value == first && q.back().value == last;
  };
  // WHEN 12 go in and 10 come out, so that the next ones wrap around the 16 slots
  for (int i = 0; i < 12; ++i) q.emplace_back(i);
  for (int i = 0; i < 10; ++i) q.pop_front();
  for (int i = 12; i < 26; ++i) q.emplace_back(i);
  // THEN 10 … 25 are held in order, their head no longer at slot 0
  CHECK(holds(10, 25));
  // AND one more grows it while wrapped: every element moved to its own new slot
  q.emplace_back(26);
  CHECK(holds(10, 26));
  // AND truncating keeps the first ones, and the next push follows them
  q.truncate(5);
  CHECK(holds(10, 14));
  q.emplace_back(15);
  CHECK(holds(10, 15));
  // AND emptied by popping, then cleared, it starts again
  while (!q.empty()) q.pop_front();
  q.emplace_back(7);
  CHECK(holds(7, 7));
  q.clear();
  CHECK(q.empty());
  // AND a queue sized for 3 (no power of two) wraps and grows the same way
  fusion::ring_queue<item> three(3);
  for (int i = 0; i < 3; ++i) three.emplace_back(i);
  for (int i = 3; i < 40; ++i) {
    three.pop_front();
    three.emplace_back(i);
    if (three.front().value != i - 2 || three.back().value != i || three.size() != 3) {
      FAIL_CHECK("after " << i << ": " << three.front().value << " … " << three.back().value);
      break;
    }
  }
  three.emplace_back(40);  // grown to 6 while its head is not at slot 0
  for (std::size_t i = 0; i < three.size(); ++i) CHECK(three[i].value == 37 + static_cast<int>(i));
}

TEST_CASE("imu_history: sequence numbers stay a sample's own while old ones are dropped", "[fusion][parts]") {
  // GIVEN a 1 s history fed 100 Hz samples for 3 s
  fusion::imu_history h(1'000'000);
  for (std::int64_t t = 0; t <= 3'000'000; t += 10'000) h.push(t, gravity_up, Eigen::Vector3d::Zero());
  // THEN it keeps the last second (101 samples: 2.0 s … 3.0 s), numbered 200 … 300
  CHECK(h.size() == 101);
  CHECK(h.first_seq() == 200);
  CHECK(h.newest_seq() == 300);
  CHECK(h.at(250).t_us == 2'500'000);
  // AND a window of 0.5 s back from 3.0 s holds the samples after 2.5 s
  CHECK(h.window_back(300, 500'000) == 251);
  // AND the sample at or before a time is found looking back, none before the history
  CHECK(h.at_or_before(300, 2'505'000) == std::optional<std::uint64_t>(250));
  CHECK(h.at_or_before(300, 3'500'000) == std::optional<std::uint64_t>(300));
  CHECK_FALSE(h.at_or_before(300, 1'000'000).has_value());
  // AND a window that wants more than is kept ends at the oldest sample
  CHECK(h.window_back(300, 10'000'000) == 200);
}

TEST_CASE("imu_history: a 100 Hz phone with a jittery, fast clock never grows it", "[fusion][parts]") {
  // GIVEN a 10 s history fed 10 minutes of a 100 Hz phone whose clock runs 0.5 % fast, each
  // sample's time off by up to ±2 ms (Wi-Fi, the clock's fit)
  fusion::imu_history h(10'000'000);
  const auto slots = h.capacity();
  std::mt19937 rng(11);
  std::uniform_int_distribution<std::int64_t> jitter_us(-2000, 2000);
  std::size_t most = 0;
  for (std::int64_t k = 0; k < 60'000; ++k) {
    h.push(k * 9'950 + jitter_us(rng), gravity_up, Eigen::Vector3d::Zero());
    most = std::max(most, h.size());
  }
  // THEN it holds the last 10 s (1006 samples at 100.5 Hz, a few more with the jitter) in the
  // slots it had at the start (it grew to twice when a sample went in before the oldest left)
  CHECK(most >= 1005);
  CHECK(most <= 1010);
  CHECK(h.capacity() == slots);
}

TEST_CASE("imu_history: a ring that grows and wraps keeps each sample and what was written into it",
          "[fusion][parts]") {
  // GIVEN a 10 s history fed 100 Hz samples for 50 s, each marked as the filters mark them
  fusion::imu_history h(10'000'000);
  for (std::int64_t t = 0; t < 50'000'000; t += 10'000) {
    const auto seq = h.push(t, gravity_up, Eigen::Vector3d::Zero());
    h.at(seq).station_m = static_cast<double>(seq);
    // THEN before and after it wraps (its slots are 10 s at 100 Hz and 6 %) the samples
    // held are the last 10 s, each with its own time and mark
    const auto wraps_at = fusion::imu_history::slots_for(10'000'000);
    if (seq % 97 == 0 || (seq >= 250 && seq <= 260) || (seq + 5 >= wraps_at && seq <= wraps_at + 5)) {
      INFO(seq);
      REQUIRE(h.newest_seq() == seq);
      CHECK(h.oldest().t_us == std::max<std::int64_t>(0, t - 10'000'000));
      for (std::uint64_t s = h.first_seq(); s <= seq; ++s) {
        if (h.at(s).t_us != static_cast<std::int64_t>(s) * 10'000 || h.at(s).station_m != static_cast<double>(s)) {
          FAIL_CHECK("sample " << s << " is another's");
          break;
        }
      }
    }
  }
  CHECK(h.size() == 1001);
  CHECK(h.first_seq() == 3999);                                       // 39.99 s … 49.99 s
  CHECK(h.capacity() == fusion::imu_history::slots_for(10'000'000));  // never grown at 100 Hz
  // AND a phone that goes from 100 Hz to 1 kHz: the ring grows while it has wrapped, its
  // oldest sample no longer in the first slot; right after each growth every sample is its own
  fusion::imu_history faster(1'000'000);
  std::int64_t t = 0;
  const auto mark = [&](std::uint64_t seq) { faster.at(seq).station_m = static_cast<double>(faster.at(seq).t_us); };
  for (; t < 5'000'000; t += 10'000) mark(faster.push(t, gravity_up, Eigen::Vector3d::Zero()));
  bool all_own = true;
  for (; t < 7'000'000 && all_own; t += 1000) {
    mark(faster.push(t, gravity_up, Eigen::Vector3d::Zero()));
    all_own = faster.oldest().t_us < t - 1'000'000 + 10'000;  // nothing of the last second lost
    for (std::uint64_t s = faster.first_seq(); s <= faster.newest_seq(); ++s)
      all_own = all_own && faster.at(s).station_m == static_cast<double>(faster.at(s).t_us) &&
                (s == faster.first_seq() || faster.at(s).t_us > faster.at(s - 1).t_us);
  }
  CHECK(all_own);
  CHECK(faster.size() == 1001);
  CHECK(faster.oldest().t_us == 5'999'000);  // the last second up to 6.999 s

  // AND samples a microsecond apart are capped by count (1 kHz over the span, and 64)
  fusion::imu_history flooded(1'000'000);
  for (std::int64_t t = 0; t < 5000; ++t) flooded.push(t, gravity_up, Eigen::Vector3d::Zero());
  CHECK(flooded.size() == 1064);
  CHECK(flooded.oldest().t_us == 5000 - 1064);
  CHECK(flooded.newest().t_us == 4999);
}

TEST_CASE("still_detector: a second without motion is a rest, and its end a start", "[fusion][parts]") {
  const fusion::params p;
  fusion::still_detector still(p.still);
  std::int64_t t = 0;
  // GIVEN 1.5 s lying still (gravity only; the tiny sample-to-sample change is no vibration)
  for (; t <= 1'500'000; t += 10'000) REQUIRE_FALSE(still.add(t, gravity_up, Eigen::Vector3d::Zero()));
  CHECK(still.still());
  CHECK(still.resting(t - 10'000));
  // WHEN the phone starts to move (a push: 3 m/s² forward)
  const bool start = still.add(t, gravity_up + Eigen::Vector3d(3, 0, 0), Eigen::Vector3d::Zero());
  // THEN that sample ends the rest: a start
  CHECK(start);
  CHECK_FALSE(still.still());
  // AND a box gliding on vibrating blades (±0.2 m/s² each sample) is never still
  fusion::still_detector gliding(p.still);
  for (int i = 0; i < 300; ++i)
    gliding.add(i * 10'000, gravity_up + Eigen::Vector3d(i % 2 ? 0.1 : -0.1, 0, 0), Eigen::Vector3d::Zero());
  CHECK_FALSE(gliding.still());
  CHECK_THAT(gliding.vibration_mps2(), WithinAbs(0.2, 0.01));
}

TEST_CASE("still_detector: a box's smooth push ends its rest, and its glide on quiet blades is no rest",
          "[fusion][parts]") {
  const fusion::params p;
  std::mt19937 rng(11);
  // A box's phone: 0.03 m/s² and 0.003 rad/s of noise a sample at rest (its vibration reads
  // 0.07 m/s², near where the limit once was), its blades' when gliding as an arena box's
  std::normal_distribution<double> phone_f(0, 0.03), phone_w(0, 0.003), blades_f(0, 0.04), blades_w(0, 0.012);
  const auto sample = [&](auto& nf, auto& nw) {
    return std::pair{Eigen::Vector3d(nf(rng), nf(rng), nf(rng)), Eigen::Vector3d(nw(rng), nw(rng), nw(rng))};
  };
  fusion::still_detector still(p.still);
  fusion::imu_history h(10'000'000);
  std::int64_t t = 0;
  // GIVEN 2 s at rest
  for (; t <= 2'000'000; t += 10'000) {
    const auto [df, w] = sample(phone_f, phone_w);
    h.push(t, gravity_up + df, w);
    REQUIRE_FALSE(still.add(t, gravity_up + df, w));
  }
  REQUIRE(still.resting(t - 10'000));
  REQUIRE(still.vibration_mps2() > 0.05);
  // WHEN it is pushed: the force ramps up smoothly to 1.5 m/s² over 0.5 s (|f| moves 0.11
  // m/s², the vibration not at all)
  const std::int64_t push_us = t;
  std::optional<std::int64_t> rest_end_us;
  for (; t <= push_us + 500'000 && !rest_end_us; t += 10'000) {
    const auto [df, w] = sample(phone_f, phone_w);
    const double ramp_mps2 = 3.0 * 1e-6 * static_cast<double>(t - push_us);
    h.push(t, gravity_up + Eigen::Vector3d(ramp_mps2, 0, 0) + df, w);
    if (still.add(t, gravity_up + Eigen::Vector3d(ramp_mps2, 0, 0) + df, w)) rest_end_us = t;
  }
  // THEN the rest ends within a tenth of a second or so, when the force has left the rest's mean
  // by 0.3 m/s²: the start is seen
  REQUIRE(rest_end_us.has_value());
  CHECK(*rest_end_us - push_us < 200'000);
  // AND the rest fix is the second before the push: its level has none of the ramp in it,
  // where the second up to the run's end has 0.11 s of it (0.02 m/s² along, 0.1° of tilt)
  const auto fix = fusion::rest_window(h, h.newest_seq(), p.still);
  fusion::still_params at_end = p.still;
  at_end.fix_lag_us = 0;
  const auto fix_at_end = fusion::rest_window(h, h.newest_seq(), at_end);
  REQUIRE(fix.has_value());
  REQUIRE(fix_at_end.has_value());
  INFO("along-track force of the fix " << fix->f_mps2.x() << ", of the second to the end " << fix_at_end->f_mps2.x());
  CHECK(std::abs(fix->f_mps2.x()) < 0.01);
  CHECK(fix_at_end->f_mps2.x() - fix->f_mps2.x() > 0.01);
  // AND a box gliding on blades whose vibration (0.08 m/s²) the accelerometer's limit lets
  // through shakes its gyro (0.027 rad/s): never still
  fusion::still_detector gliding(p.still);
  bool ever_still = false;
  for (int i = 0; i < 300; ++i) {
    const auto [df, w] = sample(blades_f, blades_w);
    gliding.add(i * 10'000, gravity_up + df, w);
    if (i > 30 && gliding.still()) ever_still = true;
  }
  CHECK(gliding.vibration_mps2() < p.still.max_vibration_mps2);
  CHECK_FALSE(ever_still);
}

TEST_CASE("rest_window: a still second with a slow bend in it is no rest fix", "[fusion][parts]") {
  const fusion::params p;
  // GIVEN a phone at rest with a gyro bias of 0.008 rad/s about x and white noise as a phone's
  // (σ 0.004 rad/s and 0.03 m/s² a sample: uniform, ±0.007 and ±0.05), 1.5 s at 100 Hz
  const Eigen::Vector3d bias(-0.008, 0, 0);
  std::uint64_t seed = 7;
  const auto noise = [&seed] {  // a small LCG, uniform in [-1, 1)
    seed = seed * 6364136223846793005ULL + 1442695040888963407ULL;
    return static_cast<double>(seed >> 11) / static_cast<double>(1ULL << 52) - 1.0;
  };
  fusion::imu_history resting(10'000'000);
  for (std::int64_t t = 0; t <= 1'500'000; t += 10'000)
    resting.push(t, gravity_up + 0.05 * Eigen::Vector3d(noise(), noise(), noise()),
                 bias + 0.007 * Eigen::Vector3d(noise(), noise(), noise()));
  // THEN its last second is a rest, and its mean rate is the bias within the noise's error
  const auto rest = fusion::rest_window(resting, resting.newest_seq(), p.still);
  REQUIRE(rest.has_value());
  CHECK_THAT(rest->w_rad_s.x(), WithinAbs(-0.008, 0.001));
  CHECK_THAT(rest->f_mps2.z(), WithinAbs(9.80665, 0.01));
  // WHEN the skater bends into her stance over its last 0.6 s: the pitch rate ramps to
  // 0.1 rad/s, under the still detector's 0.12 rad/s (an independent arena's phone did so)
  fusion::imu_history bending(10'000'000);
  for (std::int64_t t = 0; t <= 1'500'000; t += 10'000) {
    const double ramp = std::max(0.0, static_cast<double>(t - 900'000) / 600'000.0);
    bending.push(t, gravity_up, bias + Eigen::Vector3d(-0.1 * ramp, 0, 0) + 0.007 * Eigen::Vector3d(noise(), 0, 0));
  }
  // THEN the second up to its end is no rest (its mean would take the bias 0.03 rad/s off)
  CHECK_FALSE(fusion::rest_window(bending, bending.newest_seq(), p.still).has_value());
  // AND the second before the bend is
  CHECK(fusion::rest_window(bending, *bending.at_or_before(bending.newest_seq(), 900'000), p.still).has_value());
  // AND a noiseless phone's rest is a rest (the floors)
  fusion::imu_history noiseless(10'000'000);
  for (std::int64_t t = 0; t <= 1'500'000; t += 10'000) noiseless.push(t, gravity_up, bias);
  CHECK(fusion::rest_window(noiseless, noiseless.newest_seq(), p.still).has_value());
}

namespace {
/// A phone whose along-track force swings at `stroke_hz` (±2 m/s², the EKF's view), sampled at `rate_hz`.
fusion::imu_history stroking(double rate_hz, double stroke_hz, double seconds) {
  fusion::imu_history h(10'000'000);
  const auto step_us = static_cast<std::int64_t>(1e6 / rate_hz);
  for (std::int64_t t = 0; t <= static_cast<std::int64_t>(seconds * 1e6); t += step_us) {
    const auto seq = h.push(t, gravity_up, Eigen::Vector3d::Zero());
    h.at(seq).after_init = true;
    h.at(seq).view.along_mps2 = 2.0 * std::sin(2 * std::numbers::pi * stroke_hz * static_cast<double>(t) / 1e6);
  }
  return h;
}
}  // namespace

TEST_CASE("stroke_rate: the rate in strokes a second, at 100 Hz and at 30 Hz", "[fusion][parts]") {
  const fusion::params p;
  for (const double rate_hz : {100.0, 30.0}) {
    INFO(rate_hz << " Hz phone");
    // GIVEN 4 s of strokes at 1.6 a second
    const auto h = stroking(rate_hz, 1.6, 4.0);
    fusion::stroke_rate rate(p.stroke);
    // WHEN it estimates with the EKF at 12 m/s
    rate.add_sample(h.newest().t_us, h, 12.0);
    // THEN it finds 1.6 strokes a second, and a cycle of two strokes
    REQUIRE(rate.rate_hz().has_value());
    CHECK_THAT(*rate.rate_hz(), WithinAbs(1.6, 0.05));
    CHECK_THAT(rate.cycle_s(), WithinAbs(1.25, 0.05));
    // AND at a walk (the EKF under 3 m/s) none is sought
    rate.add_sample(h.newest().t_us + 1'000'000, h, 2.0);
    CHECK_FALSE(rate.rate_hz().has_value());
    CHECK(rate.cycle_s() == p.stroke.default_cycle_s);
  }
}

TEST_CASE("stroke_cycle: means over the cycle, none across a gap or before the EKF", "[fusion][parts]") {
  const fusion::params p;
  fusion::imu_history h(10'000'000);
  for (std::int64_t t = 0; t <= 3'000'000; t += 10'000) {
    const auto seq = h.push(t, gravity_up, Eigen::Vector3d::Zero());
    auto& e = h.at(seq);
    e.after_init = t >= 500'000;
    e.view.cross_mps2 = 4.0;
    e.view.yaw_rate_rad_s = 0.4;
    e.station_m = static_cast<double>(t) / 1e5;  // 10 m/s
  }
  // GIVEN a 1.5 s cycle ending at 3.0 s: the samples after 1.5 s, all in the EKF's frame
  const auto m = fusion::stroke_cycle_means(h, h.newest_seq(), 1.5, p.stroke);
  REQUIRE(m.has_value());
  CHECK_THAT(m->cross_mps2, WithinAbs(4.0, 1e-12));
  CHECK_THAT(m->yaw_rate_rad_s, WithinAbs(0.4, 1e-12));
  CHECK_THAT(m->station_start_m, WithinAbs(15.1, 1e-9));  // the first sample after 1.5 s
  // AND a window reaching back before the EKF started gives none
  CHECK_FALSE(fusion::stroke_cycle_means(h, 150, 1.5, p.stroke).has_value());
  // AND a window with most of its samples lost (20 a second left) gives none
  fusion::imu_history gappy(10'000'000);
  for (std::int64_t t = 0; t <= 3'000'000; t += 50'000) {
    const auto seq = gappy.push(t, gravity_up, Eigen::Vector3d::Zero());
    gappy.at(seq).after_init = true;
  }
  CHECK_FALSE(fusion::stroke_cycle_means(gappy, gappy.newest_seq(), 1.5, p.stroke).has_value());
}

TEST_CASE("turn_detector: a curve's start is placed where the yaw rate steps", "[fusion][parts]") {
  const fusion::params p;
  const fusion::track trk(rink);
  fusion::turn_detector turns(trk, p.turn, p.stroke);
  // GIVEN an EKF at 12 m/s in lane 1 m whose yaw rate steps from 0 to v/(R+l) at 10.0 s
  const double rate = 12.0 / (trk.line_radius_m() + 1.0);
  fusion::imu_history h(10'000'000);
  fusion::turn_detector::motion m;
  m.with_ekf = true;
  m.ekf_speed_mps = 12.0;
  m.ekf_lateral_m = 1.0;
  std::optional<fusion::turn_detector::event> entry;
  for (std::int64_t t = 0; t <= 14'000'000; t += 10'000) {
    const auto seq = h.push(t, gravity_up, Eigen::Vector3d::Zero());
    h.at(seq).after_init = true;
    h.at(seq).view.yaw_rate_rad_s = t >= 10'000'000 ? rate : 0.0;
    if (seq % 10 == 0)
      if (const auto e = turns.tick(h, seq, 1.5, m)) entry = e;
  }
  // THEN it reports one entry, within a sample of the step, and is in the curve
  REQUIRE(entry.has_value());
  CHECK(entry->entry);
  CHECK(std::abs(entry->t_us - 10'000'000) <= 15'000);
  CHECK(turns.in_curve());
  CHECK_THAT(turns.rate_rad_s(), WithinAbs(rate, 1e-9));
}

TEST_CASE("turn_detector: no curve's end is placed from a window with a gap in its samples", "[fusion][parts]") {
  const fusion::params p;
  const fusion::track trk(rink);
  // GIVEN an EKF at 12 m/s in a curve whose yaw rate steps to 0 at 10.0 s (the curve's end)
  const double rate = 12.0 / (trk.line_radius_m() + 1.0);
  fusion::turn_detector::motion m;
  m.with_ekf = true;
  m.ekf_speed_mps = 12.0;
  m.ekf_lateral_m = 1.0;
  const auto exit_of = [&](std::int64_t hole_from_us, std::int64_t hole_to_us) {
    fusion::turn_detector turns(trk, p.turn, p.stroke);
    fusion::imu_history h(20'000'000);
    std::optional<fusion::turn_detector::event> exit;
    for (std::int64_t t = 0; t <= 14'000'000; t += 10'000) {
      if (t >= hole_from_us && t < hole_to_us) continue;
      const auto seq = h.push(t, gravity_up, Eigen::Vector3d::Zero());
      h.at(seq).after_init = true;
      h.at(seq).view.yaw_rate_rad_s = t < 10'000'000 ? rate : 0.0;
      if (seq % 10 == 0)
        if (const auto e = turns.tick(h, seq, 1.5, m); e && !e->entry) exit = e;
    }
    return exit;
  };
  // THEN without a gap the end is placed within a sample of the step
  const auto whole = exit_of(0, 0);
  REQUIRE(whole.has_value());
  CHECK(std::abs(whole->t_us - 10'000'000) <= 15'000);
  // AND with the phone silent for the second before it (Wi-Fi), the windows that report the
  // change hold the gap: their mean rate lies in the samples before it, and the end would be
  // placed late (the time the station is taken at): none is placed
  CHECK_FALSE(exit_of(9'000'000, 10'000'000).has_value());
}

namespace {
/// A phone turning steadily at rate about the world's vertical on a radius, leaned into the
/// turn, mounted with a fixed tilt and an arbitrary yaw: its device-frame force and rate.
void push_turn(fusion::imu_history& h, std::int64_t from_us, std::int64_t to_us, double v_mps, double radius_m,
               const Eigen::Vector3d& gyro_bias) {
  const double rate = v_mps / radius_m, centripetal = v_mps * rate;
  // Body frame: x forward, y toward the centre, z up; the resultant through the blade is
  // gravity and the centripetal force, leaned by atan(a/g) about x.
  const Eigen::Quaterniond mount(Eigen::AngleAxisd(0.7, Eigen::Vector3d(0.3, -0.5, 0.8).normalized()));
  for (std::int64_t t = from_us; t <= to_us; t += 10'000) {
    const Eigen::Vector3d f_body(0, centripetal, 9.80665), w_body(0, 0, rate);
    h.push(t, mount.conjugate() * f_body, mount.conjugate() * w_body + gyro_bias);
  }
}
}  // namespace

TEST_CASE("turn_speed_mps: a steady turn shows the speed whatever the attitude, a straight or a wide turn none",
          "[fusion][parts]") {
  const fusion::params p;
  const fusion::track trk(rink);
  const Eigen::Vector3d bias(0.004, -0.003, 0.002);
  // GIVEN a phone at 12.5 m/s through a turn on the line's radius, its gyro biased
  fusion::imu_history h(10'000'000);
  push_turn(h, 0, 3'000'000, 12.5, trk.line_radius_m() + 1.0, bias);
  // THEN the turn shows 12.5 m/s with the bias removed, within its first-order error
  const auto v = fusion::turn_speed_mps(h, h.newest_seq(), 1'500'000, bias, trk, p.turn);
  REQUIRE(v.has_value());
  CHECK_THAT(*v, WithinAbs(12.5, 0.05));
  // AND with the bias not removed it is off by no more than the bias's share of the rate
  const auto biased = fusion::turn_speed_mps(h, h.newest_seq(), 1'500'000, Eigen::Vector3d::Zero(), trk, p.turn);
  REQUIRE(biased.has_value());
  CHECK(std::abs(*biased - 12.5) < 12.5 * 0.03);
  // AND a straight (no turn, no force across) shows none
  fusion::imu_history straight(10'000'000);
  push_turn(straight, 0, 3'000'000, 12.5, 1e9, Eigen::Vector3d::Zero());
  CHECK_FALSE(fusion::turn_speed_mps(straight, straight.newest_seq(), 1'500'000, Eigen::Vector3d::Zero(), trk, p.turn));
  // AND a turn on three times the curve's radius (a window taking in a curve's end) shows none
  fusion::imu_history wide(10'000'000);
  push_turn(wide, 0, 3'000'000, 22.0, 3 * trk.line_radius_m(), Eigen::Vector3d::Zero());
  CHECK_FALSE(fusion::turn_speed_mps(wide, wide.newest_seq(), 1'500'000, Eigen::Vector3d::Zero(), trk, p.turn));
  // AND a curve entered a second ago (the window before on the straight) shows none yet, and
  // the speed once two whole windows lie in it
  fusion::imu_history entering(10'000'000);
  push_turn(entering, 0, 2'000'000, 12.5, 1e9, Eigen::Vector3d::Zero());
  push_turn(entering, 2'010'000, 3'000'000, 12.5, trk.line_radius_m(), Eigen::Vector3d::Zero());
  CHECK_FALSE(fusion::turn_speed_mps(entering, entering.newest_seq(), 1'500'000, Eigen::Vector3d::Zero(), trk, p.turn));
  push_turn(entering, 3'010'000, 5'000'000, 12.5, trk.line_radius_m(), Eigen::Vector3d::Zero());
  const auto in_curve =
      fusion::turn_speed_mps(entering, entering.newest_seq(), 1'500'000, Eigen::Vector3d::Zero(), trk, p.turn);
  REQUIRE(in_curve.has_value());
  CHECK_THAT(*in_curve, WithinAbs(12.5, 0.05));
  // AND two windows that disagree (12.5 then 14.5 m/s on the same radius) show none: only a
  // steady turn is taken
  fusion::imu_history unsteady(10'000'000);
  push_turn(unsteady, 0, 1'500'000, 12.5, trk.line_radius_m(), Eigen::Vector3d::Zero());
  push_turn(unsteady, 1'510'000, 3'000'000, 14.5, trk.line_radius_m(), Eigen::Vector3d::Zero());
  CHECK_FALSE(fusion::turn_speed_mps(unsteady, unsteady.newest_seq(), 1'500'000, Eigen::Vector3d::Zero(), trk, p.turn));
  // AND a slow turn (9 m/s on the line, 3.1 m/s² toward the centre) shows none: a phone's
  // |g| 0.2 m/s² off would read it 20 % high
  fusion::imu_history slow(10'000'000);
  push_turn(slow, 0, 3'000'000, 9.0, trk.line_radius_m(), Eigen::Vector3d::Zero());
  CHECK_FALSE(fusion::turn_speed_mps(slow, slow.newest_seq(), 1'500'000, Eigen::Vector3d::Zero(), trk, p.turn));
  // AND a turn with a second's Wi-Fi gap in its last window (a part of a sway cycle) shows none
  fusion::imu_history gap(10'000'000);
  push_turn(gap, 0, 1'900'000, 12.5, trk.line_radius_m(), Eigen::Vector3d::Zero());
  push_turn(gap, 2'900'000, 3'000'000, 12.5, trk.line_radius_m(), Eigen::Vector3d::Zero());
  CHECK_FALSE(fusion::turn_speed_mps(gap, gap.newest_seq(), 1'500'000, Eigen::Vector3d::Zero(), trk, p.turn));
}

TEST_CASE("skater_ekf: a speed far off the turn's is moved to its band, one within it is left alone",
          "[fusion][parts]") {
  const fusion::params p;
  const fusion::track trk(rink);
  const auto at = [](fusion::measurement m) { return static_cast<std::size_t>(m); };
  fusion::skater_ekf ekf(trk, p.ekf);
  fusion::skater_ekf::start st;
  st.t_us = 1'000'000;
  st.s_m = 150.0;
  st.v_mps = 12.0;
  st.sigma_v_mps = 0.5;
  ekf.init(st);
  // GIVEN the EKF at 12 m/s: a turn showing 13 m/s (within the band) changes nothing
  CHECK_FALSE(ekf.fuse_turn_speed(13.0));
  CHECK(ekf.speed_mps() == 12.0);
  CHECK(ekf.gates().accepted[at(fusion::measurement::turn_speed)] == 1);
  // WHEN the EKF has sagged to 4 m/s, sure of it (0.5 m/s), while the turn shows 13
  st.v_mps = 4.0;
  ekf.init(st);
  CHECK(ekf.fuse_turn_speed(13.0));
  // THEN it is moved most of the way to the band's lower edge, and counted
  const double low = 13.0 / p.ekf.turn_speed_band;
  CHECK(ekf.speed_mps() > 4.0 + 0.4 * (low - 4.0));
  CHECK(ekf.speed_mps() <= low + 1e-9);
  CHECK(ekf.gates().rejected[at(fusion::measurement::turn_speed)] == 1);
  // AND one racing off at 19 m/s is moved down toward the upper edge
  st.v_mps = 19.0;
  ekf.init(st);
  CHECK(ekf.fuse_turn_speed(12.0));
  CHECK(ekf.speed_mps() < 19.0 - 0.4 * (19.0 - 12.0 * p.ekf.turn_speed_band));
  CHECK(ekf.speed_mps() >= 12.0 * p.ekf.turn_speed_band - 1e-9);
}

TEST_CASE("track: the heading alone is the point's heading, to the bit", "[fusion][parts]") {
  // GIVEN stations over five laps, backwards and forwards, every 7 cm (both curves and straights)
  const fusion::track trk(rink);
  int differ = 0, in_curves = 0;
  for (double s = -2 * trk.lap_m(); s < 3 * trk.lap_m(); s += 0.07) {
    // THEN heading_at gives exactly at()'s heading
    differ += trk.heading_at(s) != trk.at(s).heading_rad;
    in_curves += trk.at(s).in_curve;
  }
  CHECK(differ == 0);
  CHECK(in_curves > 1000);
}

TEST_CASE("track: the nearest curve boundary, ahead or behind", "[fusion][parts]") {
  const fusion::track trk(rink);
  const double c = trk.curve_m();
  CHECK_THAT(c, WithinAbs(std::numbers::pi * 26.5, 1e-9));
  // 5 m before the first curve's start: it is 5 m ahead
  auto b = trk.nearest_curve_boundary(true, 110.43 - 5.0);
  CHECK_THAT(b.station_m, WithinAbs(110.43, 1e-9));
  CHECK_THAT(b.ahead_m, WithinAbs(5.0, 1e-9));
  // 3 m past the finish (station 0 is the second curve's end): that end is 3 m behind
  b = trk.nearest_curve_boundary(false, 3.0);
  CHECK_THAT(b.station_m, WithinAbs(0.0, 1e-9));
  CHECK_THAT(b.ahead_m, WithinAbs(-3.0, 1e-9));
  // the second curve's start, half a lap on
  b = trk.nearest_curve_boundary(true, trk.lap_m() / 2 + 110.43 + 1.0);
  CHECK_THAT(b.station_m, WithinAbs(2 * 110.43 + c, 1e-9));
  CHECK_THAT(b.ahead_m, WithinAbs(-1.0, 1e-9));
}

TEST_CASE("delayed_loops: a passing that arrives late gives the filter it would have had", "[fusion][parts]") {
  const fusion::params p;
  const fusion::track trk(rink);
  fusion::delayed_loops in_order(trk, p.loops, p.history.loops_us), late(trk, p.loops, p.history.loops_us);
  const fusion::passing_input a{1'000'000, 0.79, 0.35}, b{5'600'000, 56.0, 0.35}, c{9'000'000, 96.79, 0.35};
  CHECK(in_order.insert(a));
  CHECK(in_order.insert(b));
  CHECK(in_order.insert(c));
  CHECK(late.insert(a));
  CHECK(late.insert(c));
  CHECK(late.insert(b));  // after the later one
  CHECK(late.filter().distance_m() == in_order.filter().distance_m());
  CHECK(late.filter().speed_mps() == in_order.filter().speed_mps());
  CHECK(late.inputs().size() == 3);
}

TEST_CASE("divergence_guard: an EKF far from sure loops restarts from them", "[fusion][parts]") {
  const fusion::params p;
  const fusion::track trk(rink);
  // GIVEN loops sure of the skater at 50 m, 12 m/s (passings 1 s and 12 m apart, 2 m … 50 m)
  fusion::track_filter loops(trk, p.loops);
  loops.init(0, 2.0);
  for (int i = 1; i <= 4; ++i) loops.fuse_passing(i * 1'000'000, 2.0 + 12.0 * i, 0.35);
  REQUIRE(loops.sigma_pos_m() < 3.0);
  fusion::skater_ekf ekf(trk, p.ekf);
  fusion::skater_ekf::start st;
  st.t_us = 4'000'000;
  st.v_mps = 12.0;
  fusion::divergence_guard guard(p.guard);
  // WHEN the EKF has her 5 m from the loops: THEN it is left alone
  st.s_m = 55.0;
  ekf.init(st);
  CHECK_FALSE(guard.check(4'000'000, ekf, loops, false, false, trk).has_value());
  // WHEN it has her 20 m off: THEN it restarts at the loops' station, its speed the loops'
  st.s_m = 70.0;
  ekf.init(st);
  const auto r = guard.check(4'000'000, ekf, loops, false, false, trk);
  REQUIRE(r.has_value());
  CHECK_THAT(r->station_error_m, WithinAbs(20.0, 0.5));
  CHECK_THAT(r->start.s_m, WithinAbs(loops.distance_m(), 1e-9));
  CHECK_THAT(r->start.v_mps, WithinAbs(loops.speed_mps(), 1e-9));
  // WHEN the EKF has her standing where the loops see her at 12 m/s: THEN it restarts …
  st.s_m = 50.0;
  st.v_mps = 0.0;
  ekf.init(st);
  CHECK(guard.check(4'000'000, ekf, loops, false, false, trk).has_value());
  // … but not when the loops are overdue (no passing where they expect one: she stopped),
  // however long she stands
  fusion::divergence_guard after_last_lap(p.guard);
  for (std::int64_t t_us = 4'000'000; t_us <= 8'000'000; t_us += 100'000)
    CHECK_FALSE(after_last_lap.check(t_us, ekf, loops, false, true, trk).has_value());
  // GIVEN loops with two passings, 50 m in 5 s, after a standing start: their 10 m/s is the
  // segment's mean, short of an accelerating skater's
  fusion::track_filter two(trk, p.loops);
  two.init(0, 2.0);
  two.fuse_passing(5'000'000, 52.0, 0.35);
  REQUIRE(two.sigma_pos_m() < p.guard.loops_sure_pos_m);
  REQUIRE(two.sigma_speed_mps() < p.guard.loops_sure_speed_mps);
  st.t_us = 5'000'000;
  st.s_m = 52.0;
  st.v_mps = 14.5;
  st.sigma_v_mps = 0.5;
  ekf.init(st);
  // THEN an EKF at her 14.5 m/s is left alone; with a third passing agreeing the loops are sure
  fusion::divergence_guard at_start(p.guard);
  CHECK_FALSE(at_start.check(5'000'000, ekf, two, false, false, trk).has_value());
  fusion::track_filter three = two;
  three.fuse_passing(10'000'000, 102.0, 0.35);
  st.t_us = 10'000'000;
  st.s_m = 102.0;
  ekf.init(st);
  CHECK(at_start.check(10'000'000, ekf, three, false, false, trk).has_value());
}

TEST_CASE("track_filter: the speed is unknown after the first passing, measured from the second", "[fusion][parts]") {
  const fusion::params p;
  const fusion::track trk(rink);
  fusion::track_filter loops(trk, p.loops);
  // GIVEN a first passing at 2 m: THEN the filter has no speed (what is shown assumes one)
  loops.init(0, 2.0);
  CHECK_FALSE(loops.speed_measured());
  loops.predict_to(3'000'000);
  CHECK_THAT(loops.distance_m(), WithinAbs(2.0, 1e-9));
  // WHEN a second passing 60 m on comes 5 s after the first: THEN her speed is the loops'
  CHECK(loops.fuse_passing(5'000'000, 62.0, 0.35));
  CHECK(loops.speed_measured());
  CHECK(loops.fused_passings() == 2);
  CHECK_THAT(loops.speed_mps(), WithinAbs(12.0, 0.5));
}

TEST_CASE("skater_ekf: every gate result is counted by measurement kind", "[fusion][parts]") {
  const fusion::params p;
  const fusion::track trk(rink);
  fusion::skater_ekf ekf(trk, p.ekf);
  fusion::skater_ekf::start st;
  st.t_us = 1'000'000;
  st.s_m = 20.0;
  st.v_mps = 10.0;
  ekf.init(st);
  // A loop where the filter has the skater is fused; one 60 m away is refused by the gate
  CHECK(ekf.fuse_passing(1'000'000, 20.2, 0.35));
  CHECK_FALSE(ekf.fuse_passing(1'000'000, 80.0, 0.35));
  // A landmark beyond the gate is fused softly, and counted as refused
  CHECK(ekf.fuse_passing(1'000'000, 60.0, 0.7, fusion::skater_ekf::outlier::soften, fusion::measurement::landmark));
  const auto& g = ekf.gates();
  const auto at = [](fusion::measurement m) { return static_cast<std::size_t>(m); };
  CHECK(g.accepted[at(fusion::measurement::passing)] == 1);
  CHECK(g.rejected[at(fusion::measurement::passing)] == 1);
  CHECK(g.rejected[at(fusion::measurement::landmark)] == 1);
  CHECK(g.accepted[at(fusion::measurement::landmark)] == 0);
}

TEST_CASE("skater_ekf: a still second is refused while the filter has the skater moving fast", "[fusion][parts]") {
  const fusion::params p;
  const fusion::track trk(rink);
  const auto at = [](fusion::measurement m) { return static_cast<std::size_t>(m); };
  const Eigen::Vector3d gravity_dev = fusion::skater_ekf::gravity() * -1.0, no_rate = Eigen::Vector3d::Zero();
  // GIVEN an EKF sure the skater glides at 12 m/s (0.3 m/s)
  fusion::skater_ekf ekf(trk, p.ekf);
  fusion::skater_ekf::start st;
  st.t_us = 1'000'000;
  st.v_mps = 12.0;
  st.sigma_v_mps = 0.3;
  ekf.init(st);
  // WHEN a phone that looks still is fused: THEN it is refused, nothing changes, it is counted
  CHECK_FALSE(ekf.fuse_still(gravity_dev, no_rate));
  CHECK(ekf.speed_mps() == 12.0);
  CHECK(ekf.gates().rejected[at(fusion::measurement::still)] == 1);
  // AND a skater the filter has gliding to a stop (2 m/s, under the 3 m/s it always takes)
  // is stopped
  st.v_mps = 2.0;
  ekf.init(st);
  CHECK(ekf.fuse_still(gravity_dev, no_rate));
  CHECK(ekf.speed_mps() < 0.1);
  CHECK(ekf.gates().accepted[at(fusion::measurement::still)] == 1);
}

TEST_CASE("start_alignment: a box keeps its rest's tilt while its gyro's bias walks, a skater's phone turns with it",
          "[fusion][parts]") {
  const fusion::params p;
  // GIVEN a phone lying 1° tilted about x, still for 1.5 s with a gyro bias of 0.002 rad/s
  // about x, then pushed forward at 1 m/s² for 4 s and gliding for 13 s, its bias 0.0035
  // rad/s since the rest (a bias that walks: an arena's box, 0.32° off at its first loop)
  const Eigen::AngleAxisd device_from_level(0.017, Eigen::Vector3d::UnitX());
  const auto run = [&](bool box) {
    fusion::start_alignment start(p.start, p.still, box);
    fusion::imu_history h(30'000'000);
    std::int64_t t_us = 0;
    for (; t_us <= 1'500'000; t_us += 10'000) {
      const auto seq = h.push(t_us, device_from_level * gravity_up, Eigen::Vector3d(0.002, 0, 0));
      start.add(h.at(seq), 0.01, t_us % 100'000 == 0, h);
    }
    start.begin_start(t_us);
    Eigen::Vector3d level_accel = Eigen::Vector3d::Zero();
    for (; t_us <= 18'500'000; t_us += 10'000) {
      const double forward_mps2 = t_us < 5'500'000 ? 1.0 : 0.0;
      const auto seq = h.push(t_us, device_from_level * (gravity_up + Eigen::Vector3d(0, forward_mps2, 0)),
                              Eigen::Vector3d(0.0035, 0, 0));
      start.add(h.at(seq), 0.01, false, h);
      level_accel = h.at(seq).level_accel;
    }
    return std::pair{level_accel, start.push_speed_mps()};
  };
  // WHEN the phone rides a box
  const auto [box_accel, box_speed] = run(true);
  // THEN the gliding box shows no acceleration and holds the 4 m/s pushed: the gyro's turn is
  // its heading's alone
  CHECK(box_accel.norm() < 0.005);
  REQUIRE(box_speed.has_value());
  CHECK_THAT(*box_speed, WithinAbs(4.0, 0.03));
  // AND on a skater (her phone does tilt) the walk is taken as a turn: 0.0015 rad/s for 17 s
  // tilts gravity 0.25 m/s² into the horizontal
  const auto [skater_accel, skater_speed] = run(false);
  CHECK_THAT(Eigen::Vector2d(skater_accel.x(), skater_accel.y()).norm(), WithinAbs(9.80665 * 0.0015 * 17.0, 0.02));
}

TEST_CASE("start_alignment: a hole in the samples while she pushes off gives the standing start up",
          "[fusion][parts]") {
  const fusion::params p;
  // GIVEN a phone still for 1.5 s, then pushed forward at 2 m/s² with a hole in its samples
  // 0.5 s into the pushes (Wi-Fi lost it), of `hole_s`
  const auto run = [&](double hole_s) {
    fusion::start_alignment start(p.start, p.still);
    fusion::imu_history h(30'000'000);
    std::int64_t t_us = rest_then_start(start, h);
    std::int64_t prev_us = t_us - 10'000;
    const auto hole_from_us = t_us + 500'000, hole_to_us = hole_from_us + static_cast<std::int64_t>(hole_s * 1e6);
    for (; t_us <= 5'000'000; t_us += 10'000) {
      if (t_us > hole_from_us && t_us < hole_to_us) continue;
      const auto seq = h.push(t_us, gravity_up + Eigen::Vector3d(2, 0, 0), Eigen::Vector3d::Zero());
      start.add(h.at(seq), 1e-6 * static_cast<double>(t_us - prev_us), false, h);
      prev_us = t_us;
    }
    return start;
  };
  // WHEN the hole is a second
  const auto lost = run(1.0);
  // THEN no standing start is under way: its speed would lack what the pushes gained over the
  // hole (she is a phone joining a skater under way instead)
  CHECK_FALSE(lost.pushed());
  CHECK_FALSE(lost.push_speed_mps().has_value());
  CHECK_FALSE(lost.starting(5'000'000));
  // AND a tenth of a second (a few datagrams lost) is coasted over: the start stands, its
  // speed short by what that tenth gained (3.5 s of pushes at 2 m/s², 7 m/s, less 0.2)
  const auto kept = run(0.1);
  REQUIRE(kept.pushed());
  CHECK_THAT(*kept.push_speed_mps(), WithinAbs(7.0 - 0.2, 0.1));
}

TEST_CASE("start_alignment: pushes carried through a curve keep their speed", "[fusion][parts]") {
  const fusion::params p;
  // GIVEN a phone still for 1.5 s, pushed forward (device x) at 2 m/s² for 5 s to 10 m/s, then
  // through a half turn to the left of radius 25 m at that speed (0.4 rad/s, 4 m/s² toward the
  // centre, device y) and 2 s of straight: her first loop comes after her first curve
  fusion::start_alignment start(p.start, p.still);
  fusion::imu_history h(30'000'000);
  const std::int64_t rest_end_us = rest_then_start(start, h);
  const double rate_rad_s = 0.4, curve_s = std::numbers::pi / rate_rad_s;
  const std::int64_t curve_from_us = rest_end_us + 5'000'000;
  const auto curve_to_us = curve_from_us + static_cast<std::int64_t>(curve_s * 1e6);
  std::optional<double> curve_end_speed;
  for (std::int64_t t_us = rest_end_us; t_us <= curve_to_us + 2'000'000; t_us += 10'000) {
    const bool pushing = t_us < curve_from_us, turning = t_us >= curve_from_us && t_us < curve_to_us;
    const Eigen::Vector3d f = gravity_up + Eigen::Vector3d(pushing ? 2.0 : 0.0, turning ? 10.0 * rate_rad_s : 0.0, 0);
    const auto seq = h.push(t_us, f, Eigen::Vector3d(0, 0, turning ? rate_rad_s : 0.0));
    start.add(h.at(seq), 0.01, false, h);
    if (!turning && !curve_end_speed && t_us >= curve_to_us) curve_end_speed = start.push_speed_mps();
  }
  // THEN at the curve's end she is at nearly her 10 m/s (read along a direction of travel
  // that lags 0.7 s of the turn: 3 % short), and on the straight after it at 10 (the
  // acceleration read along that direction lost the centripetal force times the lag: 8 m/s)
  REQUIRE(start.pushed());
  REQUIRE(curve_end_speed.has_value());
  CHECK(*curve_end_speed > 9.5);
  CHECK_THAT(*start.push_speed_mps(), WithinAbs(10.0, 0.05));
}

TEST_CASE("start_alignment: a first second pushed too little to give a direction keeps the speed it gained",
          "[fusion][parts]") {
  const fusion::params p;
  // GIVEN a phone still for 1.5 s, then a second of 0.4 m/s² forward (the skater settling
  // into her stance and setting off: too little for a direction), then pushes of 2 m/s²
  fusion::start_alignment start(p.start, p.still);
  fusion::imu_history h(30'000'000);
  const std::int64_t rest_end_us = rest_then_start(start, h);
  for (std::int64_t t_us = rest_end_us; t_us <= rest_end_us + 3'000'000; t_us += 10'000) {
    const double forward_mps2 = t_us < rest_end_us + 1'000'000 ? 0.4 : 2.0;
    const auto seq = h.push(t_us, gravity_up + Eigen::Vector3d(forward_mps2, 0, 0), Eigen::Vector3d::Zero());
    start.add(h.at(seq), 0.01, false, h);
  }
  // THEN the start is under way at what all of it gained, 0.4 + 2 × 2 m/s: the second that
  // gave no direction is waited out, not dropped (dropped, an arena skater's EKF began 0.44
  // m/s slow and was 3.6 m behind at his second loop: 1.50 -> 0.69 m over his session)
  REQUIRE(start.pushed());
  CHECK_THAT(*start.push_speed_mps(), WithinAbs(4.4, 0.05));
}

TEST_CASE("skater_ekf: a box levelled at rest is sure of its accelerometer's bias across its up, not along it",
          "[fusion][parts]") {
  const fusion::track trk(rink);
  // GIVEN a phone on a box whose up in the device frame is its y axis (lying on its side)
  fusion::skater_ekf box(trk), skater(trk);
  fusion::skater_ekf::start st{.sigma_acc_bias = 0.25};
  skater.init(st);
  st.level_up_dev = Eigen::Vector3d(0, 9.8, 0);
  st.sigma_acc_bias_level = 0.01;
  box.init(st);
  using E = fusion::skater_ekf;
  // THEN across its up (x, z) the bias is within 0.01 m/s², along it within the phone's 0.25
  CHECK_THAT(box.sigma(E::BA + 0), WithinAbs(0.01, 1e-9));
  CHECK_THAT(box.sigma(E::BA + 1), WithinAbs(0.25, 1e-9));
  CHECK_THAT(box.sigma(E::BA + 2), WithinAbs(0.01, 1e-9));
  // AND a skater's phone (no level) is unsure of it on every axis
  for (int i = 0; i < 3; ++i) CHECK_THAT(skater.sigma(E::BA + i), WithinAbs(0.25, 1e-9));
}

TEST_CASE("delayed_ekf: a still second refused while she moves leaves the cycle's means to be taken",
          "[fusion][parts]") {
  const fusion::params p;
  const fusion::track trk(rink);
  const auto at = [](fusion::measurement m) { return static_cast<std::size_t>(m); };
  // GIVEN a phone that looks still (gravity alone, no rate, no shake) on a skater the filter
  // has gliding at 12 m/s down a straight, sure of her station
  fusion::imu_history h(p.history.imu_us);
  fusion::delayed_ekf d(trk, p, false);
  const Eigen::Vector3d f(0, 0, 9.80665), w = Eigen::Vector3d::Zero();
  std::int64_t t_us = 1'000'000;
  for (int i = 0; i < 100; ++i) h.push(t_us += 10'000, f, w);
  d.start({.t_us = t_us, .s_m = 20.0, .sigma_s_m = 0.3, .v_mps = 12.0, .sigma_v_mps = 0.3}, h.newest_seq(), h, {}, 1.3);
  // WHEN 3 s of its samples are stepped, every 10 Hz tick a still second
  for (int i = 0; i < 300; ++i) {
    const std::int64_t prev_us = t_us;
    const auto seq = h.push(t_us += 10'000, f, w);
    h.at(seq).still_fix = seq % fusion::delayed_ekf::fix_every == 0;
    d.step(h, seq, prev_us, 1.3);
  }
  // THEN each still second is refused (she moves), and the cycles' means are taken at those
  // ticks all the same (they were not: a glide with a quiet phone took nothing from it)
  const auto& g = d.ekf().gates();
  CHECK(g.rejected[at(fusion::measurement::still)] == 30);
  CHECK(g.accepted[at(fusion::measurement::vertical_force)] >= 15);
  CHECK(g.accepted[at(fusion::measurement::straight_rate)] >= 15);
}

TEST_CASE("prediction_monitor: what is shown gives way to the loops when the phone's path disagrees",
          "[fusion][parts]") {
  const fusion::consistency_params p;  // 5 passings, 3 before any share, prior odds 10
  fusion::prediction_monitor m(p);
  // GIVEN two passings with the EKF 3 m off and the loops 1 m: too few to say
  m.add(3.0, 1.0, 5.0);
  m.add(-3.0, -1.0, 5.0);
  CHECK(m.ekf_weight(1.0) == 1.0);
  // WHEN three more are so: THEN the loops have nearly all of it ((1/3)^5 against odds 10:1)
  for (int i = 0; i < 3; ++i) m.add(3.0, 1.0, 5.0);
  CHECK_THAT(m.ekf_weight(1.0), WithinAbs(1.0 / (1.0 + 243.0 / 10.0), 1e-9));
  CHECK_THAT(m.ekf_rms_m(), WithinAbs(3.0, 1e-9));
  CHECK_THAT(m.loops_rms_m(), WithinAbs(1.0, 1e-9));
  // AND beyond 1.5 times the longest gap the loops were checked over (a skater stopping after
  // the last loop, the loops running on) they have none of it
  CHECK(m.ekf_weight(7.6) == 1.0);
  // WHEN both are as good: THEN the prior odds decide (10 : 1 for the EKF)
  for (int i = 0; i < 5; ++i) m.add(0.5, 0.5, 5.0);
  CHECK_THAT(m.ekf_weight(1.0), WithinAbs(10.0 / 11.0, 1e-9));
  // AND only the last five count: the EKF right again for five has it back
  for (int i = 0; i < 5; ++i) m.add(0.4, 2.0, 5.0);
  CHECK(m.ekf_weight(1.0) > 0.9999);
  // AND errors under the floor (a loop's own ±0.3 m) decide nothing
  for (int i = 0; i < 5; ++i) m.add(0.01, 0.2, 5.0);
  CHECK_THAT(m.ekf_weight(1.0), WithinAbs(10.0 / 11.0, 1e-9));
}

TEST_CASE("odometer: the distance shown takes a correction of the path over seconds, not at once", "[fusion][parts]") {
  // GIVEN a skater at 12 m/s shown at 100 Hz, the counter taking corrections with a 2 s time
  // constant
  fusion::odometer odo(2.0);
  constexpr std::int64_t step_us = 10'000;
  std::int64_t t_us = 5'000'000;
  double path_m = 100.0;
  CHECK(odo.show(t_us, 12.0, path_m) == 100.0);
  // WHEN the path moves at her speed THEN the counter is the path
  for (int i = 0; i < 100; ++i) {
    t_us += step_us;
    path_m += 12.0 * 0.01;
    REQUIRE_THAT(odo.show(t_us, 12.0, path_m), WithinAbs(path_m, 1e-9));
  }
  // WHEN a loop moves her 14 m on (the loops' first lap handed to the EKF)
  t_us += step_us;
  path_m += 14.12;
  double shown_m = odo.show(t_us, 12.0, path_m);
  // THEN the counter takes 0.5 % of it an estimate (7 cm beyond her 12 cm), all but 0.7 % in 10 s
  CHECK_THAT(shown_m, WithinAbs(path_m - 14.0 + 0.07, 1e-9));
  for (int i = 1; i < 1000; ++i) {
    t_us += step_us;
    path_m += 0.12;
    const double next_m = odo.show(t_us, 12.0, path_m);
    REQUIRE(next_m - shown_m <= 0.12 + 0.07 + 1e-9);
    shown_m = next_m;
  }
  CHECK_THAT(path_m - shown_m, WithinAbs(14.0 * std::exp(-5.0), 0.005));
  // WHEN a correction takes 2 m off a skater gliding to a stop at 1 m/s THEN the counter
  // slows down by as much, and has taken it at the end
  path_m -= 2.0;
  for (int i = 0; i < 2000; ++i) {
    t_us += step_us;
    path_m += 0.01;
    const double next_m = odo.show(t_us, 1.0, path_m);
    REQUIRE(next_m - shown_m <= 0.01 + 1e-9);
    shown_m = next_m;
  }
  CHECK_THAT(shown_m, WithinAbs(path_m, 0.01));
  // WHEN an estimate older than the last comes (the ticks and a phone interleave) THEN it is held
  CHECK(odo.show(t_us - 50'000, 1.0, path_m + 3.0) == shown_m);
  // WHEN the time goes back by seconds (a new clock) THEN the counter goes on from there
  CHECK(odo.show(t_us - 5'000'000, 1.0, shown_m) == shown_m);
  CHECK_THAT(odo.show(t_us - 4'000'000, 1.0, shown_m + 1.0), WithinAbs(shown_m + 1.0, 1e-9));
  // AND with no time constant a correction is taken at once
  fusion::odometer at_once(0.0);
  CHECK(at_once.show(t_us, 12.0, 100.0) == 100.0);
  CHECK(at_once.show(t_us + step_us, 12.0, 114.12) == 114.12);
}

TEST_CASE("params: one list of names, each unique, each within its range", "[fusion][parts]") {
  fusion::params p;
  std::set<std::string> names;
  std::size_t n = 0;
  bool in_range = true;
  fusion::visit_params(p, [&](const char* section, const char* key, auto& value, auto min, auto max) {
    names.insert(std::string(section) + "." + key);
    ++n;
    if (!(value >= min && value <= max)) {
      UNSCOPED_INFO(section << "." << key << " = " << value << " outside its range");
      in_range = false;
    }
  });
  CHECK(names.size() == n);  // no name twice
  CHECK(n > 100);
  CHECK(in_range);  // every default is allowed by its own range
}
