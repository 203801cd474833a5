// The EKF pipeline on an analytic skater (a glider with a flat phone: no strokes, no sensor
// errors): it must start from the first pushes, follow the track through a curve, and give
// the same state whether a passing arrives on time or 1.2 s late (rewind and replay).
#include <catch2/catch.hpp>

#include <cmath>
#include <optional>
#include <random>
#include <vector>

#include "server/fusion/skater_pipeline.hpp"

using namespace rinknav;
using Catch::Matchers::WithinAbs;

namespace {

const config::rink_config rink{"T", 110.43, 26.0, 4.0};
constexpr double g = 9.80665, lateral_m = 1.0;

struct truth {
  std::int64_t t_us;
  double s, v;
  std::array<double, 3> f, w;
};

/// Still for 3 s, then 3 m/s² up to 12 m/s, then steady, at 1 m (or `lateral`) outside the
/// measurement line.
/// Moving blades vibrate (0.15 m/s² here): without it, gliding at constant speed and standing
/// still look the same to an IMU.
/// With `stride_yaw_rad`, the body's heading (and the phone's) swings that much either side of
/// the direction of travel with each stride, at 1.3 Hz, as in a start's first strides.
std::vector<truth> glide(const fusion::track& track, double seconds, double dt = 0.01, double lateral = lateral_m,
                         double stride_yaw_rad = 0) {
  std::vector<truth> out;
  std::mt19937 rng(3);
  std::normal_distribution<double> vib(0, 0.15);
  double s = 0.2, v = 0;
  const double R = track.line_radius_m();
  for (int k = 0; k * dt <= seconds; ++k) {
    const double t = k * dt;
    const double a_along = t > 3.0 && v < 12.0 ? 3.0 : 0.0;
    const bool curve = track.segment_at(s).curve;
    const double yaw_rate = curve ? v / (R + lateral) : 0.0;
    const double a_cross = v * yaw_rate;  // toward the centre, i.e. to the left
    // Specific force in the phone (= body: x forward, y left, z up) frame: a − g_world.
    const double shake = v > 0.5 ? 1.0 : 0.05;
    const double stride_w = 2 * M_PI * 1.3, moving_s = std::max(0.0, t - 3.0);
    // The strides straighten as the speed builds: gone after 6 s.
    const double amp = stride_yaw_rad * std::max(0.0, 1.0 - moving_s / 6.0),
                 amp_rate = moving_s < 6.0 ? -stride_yaw_rad / 6.0 : 0.0;
    const double yaw = amp * std::sin(stride_w * moving_s);
    const double yaw_rate_stride =
        amp * stride_w * std::cos(stride_w * moving_s) + amp_rate * std::sin(stride_w * moving_s);
    const double fx = a_along + shake * vib(rng), fy = a_cross + shake * vib(rng);  // travel frame
    out.push_back(
        {static_cast<std::int64_t>(std::llround(t * 1e6)),
         s,
         v,
         {std::cos(yaw) * fx + std::sin(yaw) * fy, -std::sin(yaw) * fx + std::cos(yaw) * fy, g + shake * vib(rng)},
         {0, 0, yaw_rate + (t > 3.0 ? yaw_rate_stride : 0.0)}});
    v = std::min(12.0, v + a_along * dt);
    s += v * (curve ? R / (R + lateral) : 1.0) * dt;
  }
  return out;
}

/// Crossing time of station `loop` (first after t0).
std::int64_t crossing_us(const std::vector<truth>& tr, double loop) {
  for (std::size_t i = 1; i < tr.size(); ++i)
    if (tr[i - 1].s < loop && tr[i].s >= loop) return tr[i].t_us;
  return -1;
}

}  // namespace

TEST_CASE("EKF: starts from the pushes, follows a curve, and a late passing gives the same state", "[fusion][ekf]") {
  const fusion::track t(rink);
  const auto tr = glide(t, 26.0);
  const double loops[] = {0.79, 56.0, 100.79, 152.06};
  for (std::int64_t late_us : {0LL, 1'200'000LL}) {
    INFO("the 100.79 m passing " << late_us / 1000 << " ms late");
    fusion::skater_pipeline p(t, std::nullopt);
    const auto history_slots = p.history_slots(), snapshot_slots = p.snapshot_slots();
    std::vector<std::pair<std::int64_t, double>> pending;  // (deliver at, loop)
    for (double loop : loops) {
      const auto at = crossing_us(tr, loop);
      REQUIRE(at > 0);
      pending.emplace_back(at + (loop == 100.79 ? late_us : 0), loop);
    }
    for (const auto& x : tr) {
      p.add_imu(x.t_us, x.f, x.w);
      for (auto& [deliver, loop] : pending)
        if (deliver >= 0 && deliver <= x.t_us) {
          p.add_passing(crossing_us(tr, loop), loop, 0.2);
          deliver = -1;
        }
    }
    // THEN the EKF runs, and at the end (in the right curve) station and speed are right
    REQUIRE(p.imu_active());
    const auto& last = tr.back();
    const auto st = p.state_at(last.t_us);
    CHECK_THAT(st.speed_mps, WithinAbs(12.0, 0.3));
    CHECK_THAT(t.circular_diff(t.wrap(st.station_m), t.wrap(last.s)), WithinAbs(0.0, 1.0));
    CHECK_THAT(st.lateral_m, WithinAbs(lateral_m, 0.8));
    // AND at the loops only predictions were weighed: the loops filter had her standing at
    // the first loop until the second (no speed yet), which is not one (55 m "off"); at the
    // third and fourth they are 7.5 m rms behind (her start's mean speed on the first segment)
    const auto m = p.metrics();
    CHECK(m.checked_passings == 2);
    CHECK(m.loops_rms_m < 15.0);
    CHECK(m.ekf_rms_m < 2.0);
    // AND her history and snapshots (26 s at 100 Hz, 10 s kept) never grew: memory stays flat
    CHECK(p.history_slots() == history_slots);
    CHECK(p.snapshot_slots() == snapshot_slots);
    static double on_time_station = 0, on_time_speed = 0;
    if (late_us == 0) {
      on_time_station = st.station_m;
      on_time_speed = st.speed_mps;
    } else {
      // AND the late delivery ends in the state of the on-time one
      CHECK_THAT(st.station_m, WithinAbs(on_time_station, 1e-6));
      CHECK_THAT(st.speed_mps, WithinAbs(on_time_speed, 1e-6));
    }
  }
}

TEST_CASE("EKF: at the first passing of a standing start she is shown moving on before the EKF's next tick",
          "[fusion][ekf]") {
  // GIVEN a standing start whose first passing (at 56 m, at about 10 m/s) reaches the pipeline
  // 0.5 s late, between two of its 10 Hz ticks (the EKF starts on a tick)
  const fusion::track t(rink);
  const auto tr = glide(t, 12.0);
  const auto crossing = crossing_us(tr, 56.0);
  REQUIRE(crossing > 0);
  fusion::skater_pipeline p(t, std::nullopt);
  bool delivered = false;
  for (const auto& x : tr) {
    p.add_imu(x.t_us, x.f, x.w);
    if (delivered || x.t_us < crossing + 500'000 || x.t_us / 10'000 % 10 != 3) continue;
    p.add_passing(crossing, 56.0, 0.2);
    delivered = true;
    REQUIRE_FALSE(p.imu_active());
    // THEN until the EKF starts she is shown on from the loop at the pace her pushes give (she
    // was shown standing at the loop: a false stop and a 6 m step at the tick)
    const auto st = p.state_at(x.t_us);
    CHECK(st.imu);
    CHECK_THAT(st.speed_mps, WithinAbs(x.v, 1.0));
    CHECK_THAT(t.circular_diff(t.wrap(st.station_m), x.s), WithinAbs(0.0, 1.0));
  }
  REQUIRE(delivered);
  // AND at the tick the EKF takes over from about there
  REQUIRE(p.imu_active());
}

TEST_CASE("EKF: a race that starts at a loop is shown moving from it in the pushes' first second", "[fusion][ekf]") {
  // GIVEN a standing start 0.6 m before a loop: she crosses it 0.6 s into her first push, before
  // that second has shown the direction of travel (the EKF waits for it)
  const fusion::track t(rink);
  const auto tr = glide(t, 6.0);
  const auto crossing = crossing_us(tr, 0.79);
  REQUIRE(crossing > 3'300'000);
  REQUIRE(crossing < 3'900'000);
  fusion::skater_pipeline p(t, std::nullopt);
  int checked = 0;
  bool delivered = false;
  for (const auto& x : tr) {
    p.add_imu(x.t_us, x.f, x.w);
    if (!delivered && x.t_us >= crossing + 50'000) {
      p.add_passing(crossing, 0.79, 0.2);
      delivered = true;
    }
    if (!delivered || p.imu_active()) continue;
    // THEN until the EKF starts she is shown moving on from the loop at the speed pushed so far
    // (she was shown standing at it for the rest of the second: a false stop)
    const auto st = p.state_at(x.t_us);
    CHECK(st.imu);
    CHECK_THAT(st.speed_mps, WithinAbs(x.v, 0.5));
    CHECK_THAT(t.circular_diff(t.wrap(st.station_m), x.s), WithinAbs(0.0, 0.5));
    ++checked;
  }
  CHECK(checked >= 20);  // 0.2 s and more of it
  REQUIRE(p.imu_active());
}

TEST_CASE("Pipeline: an EKF unsure beyond the loops gives way to them, by the two variances", "[fusion][pipeline]") {
  // GIVEN an EKF whose speed wanders at 3 m/s/√s (a lost one: its σ grows to tens of metres
  // between the loops), with what is shown not weighed by the errors at the loops (min_passings
  // out of reach), one with the loops' σ floor out of reach too, and the loops alone
  const fusion::track t(rink);
  const auto tr = glide(t, 40.0);
  fusion::params lost;
  lost.ekf.speed_walk_mps_per_rts = 3.0;
  lost.consistency.min_passings = 1000;
  fusion::params ekf_alone = lost;
  ekf_alone.consistency.sigma_floor_m = 1e3;
  fusion::skater_pipeline shown(t, std::nullopt, config::carrier::skater, lost),
      ekf(t, std::nullopt, config::carrier::skater, ekf_alone), loops(t, std::nullopt);
  std::vector<std::int64_t> crossings;
  for (const double loop : {0.79, 56.0, 100.79, 152.06, 257.06}) crossings.push_back(crossing_us(tr, loop));
  const double loop_m[] = {0.79, 56.0, 100.79, 152.06, 257.06};
  std::size_t next = 0;
  int unsure = 0;
  for (const auto& x : tr) {
    shown.add_imu(x.t_us, x.f, x.w);
    ekf.add_imu(x.t_us, x.f, x.w);
    while (next < crossings.size() && crossings[next] > 0 && crossings[next] <= x.t_us) {
      for (auto* p : {&shown, &ekf, &loops}) p->add_passing(crossings[next], loop_m[next], 0.2);
      ++next;
    }
    // (Until the loops are overdue at the lap's first loop: then their share fades anyway.)
    if (!ekf.imu_active() || x.t_us % 500'000 != 0 || x.t_us > crossings.back() + 10'000'000) continue;
    // THEN what is shown is the EKF's, moved toward the loops by 1 − σ_loops²/σ_ekf² (σ_loops
    // at least sigma_floor_m) once its σ is beyond theirs, and is the loops' when far beyond
    const auto e = ekf.state_at(x.t_us), l = loops.state_at(x.t_us), s = shown.state_at(x.t_us);
    const double loops_sigma_m = std::max(l.sigma_pos_m, lost.consistency.sigma_floor_m);
    const double share = std::min(1.0, loops_sigma_m * loops_sigma_m / (e.sigma_pos_m * e.sigma_pos_m));
    INFO("t " << x.t_us / 1e6 << " s: σ EKF " << e.sigma_pos_m << " m, loops " << l.sigma_pos_m << " m");
    CHECK_THAT(t.circular_diff(t.wrap(s.station_m), t.wrap(e.station_m)),
               WithinAbs((1 - share) * t.circular_diff(t.wrap(l.station_m), t.wrap(e.station_m)), 1e-6));
    CHECK(s.imu == (share >= 0.5));
    if (share < 0.5) ++unsure;
  }
  CHECK(next == crossings.size());
  CHECK(unsure >= 3);  // the case arises
}

TEST_CASE("EKF: a passing tens of metres off is refused however unsure the filter is", "[fusion][ekf]") {
  // GIVEN a filter 20 m unsure of its station (a gate of 5 σ is 100 m)
  const fusion::track t(rink);
  const fusion::params p;
  fusion::skater_ekf::start st;
  st.t_us = 1'000'000;
  st.s_m = 100.0;
  st.sigma_s_m = 20.0;
  st.v_mps = 10.0;
  const auto passing = static_cast<std::size_t>(fusion::measurement::passing);
  for (const double off_m : {p.ekf.passing_gate_max_m - 5.0, p.ekf.passing_gate_max_m + 10.0}) {
    INFO("a loop " << off_m << " m ahead of the filter's station");
    fusion::skater_ekf ekf(t, p.ekf);
    ekf.init(st);
    const bool fused = ekf.fuse_passing(st.t_us, 100.0 + off_m, 0.3);
    if (off_m < p.ekf.passing_gate_max_m) {
      // THEN one within passing_gate_max_m is fused: the station goes most of the way
      CHECK(fused);
      CHECK_THAT(ekf.station_m(), WithinAbs(100.0 + off_m, 0.5));
      CHECK(ekf.gates().accepted[passing] == 1);
    } else {
      // AND one beyond it is refused (a Kalman step would spread it into the tilt and biases)
      CHECK_FALSE(fused);
      CHECK(ekf.station_m() == 100.0);
      CHECK(ekf.gates().rejected[passing] == 1);
    }
  }
}

TEST_CASE("EKF: a phone streaming at 30 Hz is followed too (no 100 Hz assumption)", "[fusion][ekf]") {
  const fusion::track t(rink);
  const auto tr = glide(t, 26.0, 1.0 / 30);
  fusion::skater_pipeline p(t, std::nullopt);
  std::vector<std::pair<std::int64_t, double>> pending;
  for (double loop : {0.79, 56.0, 100.79, 152.06}) pending.emplace_back(crossing_us(tr, loop), loop);
  for (const auto& x : tr) {
    p.add_imu(x.t_us, x.f, x.w);
    for (auto& [at, loop] : pending)
      if (at >= 0 && at <= x.t_us) {
        p.add_passing(at, loop, 0.2);
        at = -1;
      }
  }
  REQUIRE(p.imu_active());
  const auto st = p.state_at(tr.back().t_us);
  CHECK_THAT(st.speed_mps, WithinAbs(12.0, 0.5));
  CHECK_THAT(t.circular_diff(t.wrap(st.station_m), t.wrap(tr.back().s)), WithinAbs(0.0, 1.5));
}

TEST_CASE("EKF: a phone that joins a skater under way, mounted askew, starts in the middle of a curve",
          "[fusion][ekf]") {
  // GIVEN the glider, but the phone streams only from 9 s (12 m/s on the straight) and is
  // mounted turned 100° about one axis and 35° about another: no rest, no pushes to learn from
  const double dt = GENERATE(0.01, 1.0 / 30);
  INFO("sample interval " << dt << " s");
  const fusion::track t(rink);
  const auto tr = glide(t, 26.0, dt);
  const Eigen::Matrix3d mount =
      (Eigen::AngleAxisd(1.745, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(0.61, Eigen::Vector3d::UnitX()))
          .toRotationMatrix();
  fusion::skater_pipeline p(t, std::nullopt);
  std::vector<std::pair<std::int64_t, double>> pending;
  for (double loop : {0.79, 56.0, 100.79, 152.06}) pending.emplace_back(crossing_us(tr, loop), loop);
  bool imu_before_curve_middle = false;
  for (const auto& x : tr) {
    if (x.t_us >= 9'000'000) {
      const Eigen::Vector3d f = mount.transpose() * Eigen::Vector3d(x.f[0], x.f[1], x.f[2]);
      const Eigen::Vector3d w = mount.transpose() * Eigen::Vector3d(x.w[0], x.w[1], x.w[2]);
      p.add_imu(x.t_us, {f.x(), f.y(), f.z()}, {w.x(), w.y(), w.z()});
    }
    for (auto& [at, loop] : pending)
      if (at >= 0 && at <= x.t_us) {
        p.add_passing(at, loop, 0.2);
        at = -1;
      }
    if (p.imu_active() && t.wrap(x.s) < 120.0) imu_before_curve_middle = true;
  }
  // THEN the EKF started only once the curve showed the attitude, and follows the skater
  CHECK_FALSE(imu_before_curve_middle);
  REQUIRE(p.imu_active());
  const auto st = p.state_at(tr.back().t_us);
  CHECK_THAT(st.speed_mps, WithinAbs(12.0, 0.4));
  CHECK_THAT(t.circular_diff(t.wrap(st.station_m), t.wrap(tr.back().s)), WithinAbs(0.0, 1.5));
  CHECK_THAT(st.lateral_m, WithinAbs(lateral_m, 1.0));
}

TEST_CASE("EKF: a phone that joins far from the last loop takes the station from the curve's start or end in the gyro",
          "[fusion][ekf]") {
  // GIVEN the glider in the outer lane (4.4 m out: the loops filter runs 14 % ahead through a
  // curve) with the loops after 56 m dead, so the loops are metres off and unsure in the curve;
  // the phone streams from 9 s (the curve's start at 14 s is seen) or from 16 s (in the curve:
  // only its end at 22 s is seen)
  const double join_s = GENERATE(9.0, 16.0);
  INFO("phone from " << join_s << " s");
  const double outer_m = 4.4;
  const fusion::track t(rink);
  const auto tr = glide(t, 26.0, 0.01, outer_m);
  fusion::skater_pipeline p(t, std::nullopt);
  std::vector<std::pair<std::int64_t, double>> pending;
  for (double loop : {0.79, 56.0}) pending.emplace_back(crossing_us(tr, loop), loop);
  std::optional<double> start_station_error_m;
  for (const auto& x : tr) {
    if (x.t_us >= static_cast<std::int64_t>(join_s * 1e6)) p.add_imu(x.t_us, x.f, x.w);
    for (auto& [at, loop] : pending)
      if (at >= 0 && at <= x.t_us) {
        p.add_passing(at, loop, 0.2);
        at = -1;
      }
    if (p.imu_active() && !start_station_error_m)
      start_station_error_m = t.circular_diff(t.wrap(p.state_at(x.t_us).station_m), t.wrap(x.s));
  }
  // THEN the EKF started (no loop could have placed it) where the skater was, and follows
  REQUIRE(start_station_error_m);
  CHECK_THAT(*start_station_error_m, WithinAbs(0.0, 2.0));  // the loops alone: 6 m
  const auto st = p.state_at(tr.back().t_us);
  CHECK_THAT(st.speed_mps, WithinAbs(12.0, 0.4));
  CHECK_THAT(t.circular_diff(t.wrap(st.station_m), t.wrap(tr.back().s)), WithinAbs(0.0, 1.5));
  CHECK_THAT(st.lateral_m, WithinAbs(outer_m, 1.0));
}

TEST_CASE("Pipeline: before its EKF starts, a phone in a curve gives the loops the station rate of the turn",
          "[fusion][ekf]") {
  // GIVEN the glider in the outer lane with the loops after 100.79 m dead (the last one on the
  // straight at full speed), and the phone streaming from 16 s, in the middle of the curve (its
  // start unseen: the EKF waits for the curve's end)
  const double outer_m = 4.4;
  const fusion::track t(rink);
  const auto tr = glide(t, 22.0, 0.01, outer_m);
  fusion::skater_pipeline with_phone(t, std::nullopt), loops_only(t, std::nullopt);
  std::vector<std::pair<std::int64_t, double>> pending;
  for (double loop : {0.79, 56.0, 100.79}) pending.emplace_back(crossing_us(tr, loop), loop);
  for (const auto& x : tr) {
    if (x.t_us >= 16'000'000) with_phone.add_imu(x.t_us, x.f, x.w);
    for (auto& [at, loop] : pending)
      if (at >= 0 && at <= x.t_us) {
        with_phone.add_passing(at, loop, 0.2);
        loops_only.add_passing(at, loop, 0.2);
        at = -1;
      }
  }
  // WHEN both are asked at 22 s, still in the curve (8 s of it, 14 % too fast for the loops)
  const auto& last = tr.back();
  REQUIRE(t.segment_at(last.s).curve);
  REQUIRE_FALSE(with_phone.imu_active());
  const double loops_error = t.circular_diff(t.wrap(loops_only.state_at(last.t_us).station_m), t.wrap(last.s));
  const double phone_error = t.circular_diff(t.wrap(with_phone.state_at(last.t_us).station_m), t.wrap(last.s));
  INFO("station error: loops alone " << loops_error << " m, with the phone " << phone_error << " m");
  // THEN the loops alone are metres ahead, and the turn rate took back what it saw (6 s of it)
  CHECK(loops_error > 6.0);
  CHECK(std::abs(phone_error) < loops_error - 4.0);
}

TEST_CASE("EKF: a filter unsure whether the skater is in a curve does not weigh the curve's yaw rate",
          "[fusion][ekf]") {
  const fusion::track t(rink);
  // GIVEN a filter that has the skater 25 m into the curve at 15 m/s, 20 m unsure of the
  // station (a long stretch without loops), and a stroke cycle in which the phone did not
  // turn: the skater is still on the straight
  fusion::skater_ekf::start st;
  st.s_m = 135.0;
  st.sigma_s_m = 20.0;
  st.v_mps = 15.0;
  st.sigma_v_mps = 4.0;
  fusion::stroke_means no_turn;
  no_turn.station_start_m = 120.0;
  no_turn.vertical_ba = Eigen::Vector3d::UnitZ();
  fusion::skater_ekf unsure(t);
  unsure.init(st);
  // WHEN the cycle's means are fused
  unsure.fuse_stroke_means(no_turn);
  // THEN the curve's model (yaw rate v/(R+l)) is not applied: it would have her standing
  CHECK_THAT(unsure.speed_mps(), WithinAbs(15.0, 0.5));
  // while a filter sure of the station does weigh the same cycle against the curve
  st.sigma_s_m = 0.5;
  fusion::skater_ekf sure(t);
  sure.init(st);
  sure.fuse_stroke_means(no_turn);
  CHECK(sure.speed_mps() < 13.0);
}

TEST_CASE("EKF: a box's level takes out the tilt error, a leaning skater's tilt is refused", "[fusion][ekf]") {
  const fusion::track t(rink);
  // GIVEN a phone flat on a box, up along the device's z, whose estimate the gyro has tilted
  // 1.5° about the lateral axis (on a straight: 0.26 m/s² of false acceleration)
  fusion::skater_ekf::start st;
  st.s_m = 30.0;
  st.v_mps = 5.0;
  st.q_world_phone = Eigen::Quaterniond(Eigen::AngleAxisd(1.5 * M_PI / 180, Eigen::Vector3d::UnitY()));
  st.sigma_tilt_rad = 0.03;
  fusion::skater_ekf box(t);
  box.init(st);
  // WHEN the box's level is fused a few times (the pipeline does it at 10 Hz)
  for (int i = 0; i < 5; ++i) CHECK(box.fuse_level(Eigen::Vector3d::UnitZ(), 0.005));
  // THEN the device's up is the world's within 0.2°, and the heading is not touched
  const Eigen::Vector3d up = box.attitude() * Eigen::Vector3d::UnitZ();
  CHECK(std::acos(std::min(1.0, up.z())) < 0.2 * M_PI / 180);
  const Eigen::Vector3d forward = box.attitude() * Eigen::Vector3d::UnitX();
  CHECK_THAT(std::atan2(forward.y(), forward.x()), WithinAbs(0.0, 1e-3));
  // while a phone leaning 30° into a curve (a skater configured as a box) is refused, and its
  // attitude left as it was
  st.q_world_phone = Eigen::Quaterniond(Eigen::AngleAxisd(30 * M_PI / 180, Eigen::Vector3d::UnitX()));
  fusion::skater_ekf leaning(t);
  leaning.init(st);
  CHECK_FALSE(leaning.fuse_level(Eigen::Vector3d::UnitZ(), 0.005));
  CHECK(leaning.attitude().angularDistance(st.q_world_phone) < 1e-9);
}

/// A stroke cycle whose means are the world-frame force and rate given, as the filter sees
/// them now (device frame from its attitude), starting 12 m back.
fusion::stroke_means cycle_of(const fusion::skater_ekf& ekf, const Eigen::Vector3d& f_world,
                              const Eigen::Vector3d& w_world) {
  const auto view = ekf.view(ekf.attitude().conjugate() * f_world, ekf.attitude().conjugate() * w_world);
  fusion::stroke_means m;
  m.cross_mps2 = view.cross_mps2;
  m.vertical_mps2 = view.vertical_mps2;
  m.yaw_rate_rad_s = view.yaw_rate_rad_s;
  m.along_th = view.along_th;
  m.speed.mean_along_mps2 = view.along_mps2;
  m.cross_th = view.cross_th;
  m.cross_ba = view.cross_ba;
  m.vertical_th = view.vertical_th;
  m.vertical_ba = view.vertical_ba;
  m.tangent_dev = view.tangent_dev;
  m.station_start_m = ekf.station_m() - 12.0;
  return m;
}
/// A stroke cycle in the middle of a curve whose mean yaw rate and centripetal force are
/// exactly those of `v_mean_mps` in the filter's lane, as the filter sees it.
fusion::stroke_means curve_cycle(const fusion::track& t, const fusion::skater_ekf& ekf, double v_mean_mps) {
  const double radius = t.line_radius_m() + ekf.lateral_m(), psi = t.at(ekf.station_m()).heading_rad;
  const Eigen::Vector3d to_centre(-std::sin(psi), std::cos(psi), 0);
  return cycle_of(ekf, v_mean_mps * v_mean_mps / radius * to_centre + Eigen::Vector3d(0, 0, g),
                  Eigen::Vector3d(0, 0, v_mean_mps / radius));
}

TEST_CASE("EKF: a stroke cycle is weighed against the window's mean speed, not the swing's top", "[fusion][ekf]") {
  const fusion::track t(rink);
  // GIVEN a filter in the middle of a curve at 12.75 m/s, the top of a stroke's swing of
  // ±0.25 m/s around 12.5, and a stroke cycle whose mean yaw rate and centripetal force are
  // exactly those of 12.5 m/s in its lane
  const fusion::skater_ekf::start st{.s_m = 152.0, .sigma_s_m = 0.5, .v_mps = 12.75, .sigma_v_mps = 0.3};
  fusion::skater_ekf with_swing(t), without(t);
  with_swing.init(st);
  without.init(st);
  // WHEN the cycle is fused with the swing the speed has now (+0.25 m/s)
  auto cycle = curve_cycle(t, with_swing, 12.5);
  cycle.speed.swing_now_mps = 0.25;
  with_swing.fuse_stroke_means(cycle);
  // THEN the cycle agrees with the filter: its speed, lane and tilt stay
  CHECK_THAT(with_swing.speed_mps(), WithinAbs(12.75, 0.01));
  CHECK_THAT(with_swing.lateral_m(), WithinAbs(st.l_m, 0.01));
  CHECK(with_swing.attitude().angularDistance(st.q_world_phone) < 1e-4);
  // while weighed against the current speed, the same cycle pulls the speed down and turns the
  // frame: at 10 Hz, in step with the strokes, that tilted the frame and widened the lane
  without.fuse_stroke_means(curve_cycle(t, without, 12.5));
  CHECK(without.speed_mps() < 12.72);
  CHECK(without.attitude().angularDistance(st.q_world_phone) > 1e-3);
}

TEST_CASE("EKF: a skater slowing down is weighed against the window's mean, which lies behind", "[fusion][ekf]") {
  const fusion::track t(rink);
  // GIVEN a filter sure of its tilt (0.3°) in a curve at 12 m/s, gliding to a stop at 1 m/s²:
  // the cycle's samples lie 0.7 s behind on average, so its means are those of 12.7 m/s
  const fusion::skater_ekf::start st{
      .s_m = 152.0, .sigma_s_m = 0.5, .v_mps = 12.0, .sigma_v_mps = 0.3, .sigma_tilt_rad = 0.005};
  fusion::skater_ekf slowing(t), creeping(t);
  slowing.init(st);
  creeping.init(st);
  auto cycle = curve_cycle(t, slowing, 12.7);
  cycle.speed.mean_along_mps2 = -1.0;
  cycle.speed.lag_s = 0.7;
  // WHEN the cycle is fused
  slowing.fuse_stroke_means(cycle);
  // THEN it agrees with the filter: the speed stays
  CHECK_THAT(slowing.speed_mps(), WithinAbs(12.0, 0.02));
  // while a mean acceleration the tilt's uncertainty could explain (0.1 m/s², 5σ of 0.3° is
  // 0.35 m/s²) is not taken as a trend: the same cycle then pulls the speed up
  cycle.speed.mean_along_mps2 = -0.1;
  creeping.fuse_stroke_means(cycle);
  CHECK(creeping.speed_mps() > 12.1);
}

TEST_CASE("EKF: a start whose strides swing the body's heading starts from the direction of travel", "[fusion][ekf]") {
  const fusion::track t(rink);
  // GIVEN a standing start whose first strides swing the body's heading, and the phone's, ±12°
  // either side of the direction of travel at 1.3 Hz, straightening over 6 s, and the start
  // loop's passing delivered 0.3–1.2 s late (the EKF starts then, at whatever point of a stride)
  const double stride_yaw_rad = 12.0 * M_PI / 180;
  const auto tr = glide(t, 12.0, 0.01, lateral_m, stride_yaw_rad);
  for (std::int64_t late_us : {300'000LL, 600'000LL, 900'000LL, 1'200'000LL}) {
    INFO("the start loop's passing " << late_us / 1000 << " ms late");
    fusion::skater_pipeline p(t, std::nullopt);
    const std::int64_t crossed_us = crossing_us(tr, 0.79);
    std::optional<double> heading_error_rad;
    for (std::size_t i = 0; i < tr.size() && !heading_error_rad; ++i) {
      p.add_imu(tr[i].t_us, tr[i].f, tr[i].w);
      if (tr[i].t_us == crossed_us + late_us) p.add_passing(crossed_us, 0.79, 0.2);
      if (!p.imu_active()) continue;
      // WHEN its EKF starts
      // THEN the phone's heading in it is the phone's heading at that moment (the direction
      // of travel, the track's, plus the stride's swing then), not the one at the end of the
      // first second of pushes carried forward by the swing since
      const Eigen::Vector3d x_world = p.ekf().attitude() * Eigen::Vector3d::UnitX();
      const double moving_s = static_cast<double>(tr[i].t_us) / 1e6 - 3.0;
      const double swing = stride_yaw_rad * std::max(0.0, 1.0 - moving_s / 6.0) * std::sin(2 * M_PI * 1.3 * moving_s);
      heading_error_rad =
          std::remainder(std::atan2(x_world.y(), x_world.x()) - (t.at(tr[i].s).heading_rad + swing), 2 * M_PI);
    }
    REQUIRE(heading_error_rad);
    INFO("heading " << *heading_error_rad * 180 / M_PI << "° off");
    CHECK(std::abs(*heading_error_rad) < 3.0 * M_PI / 180);
  }
}

namespace {
/// Samples at 100 Hz for `seconds` of a skater at the filter's speed and lane who follows the
/// track and, on a straight, also turns at `turn_rad_s` (the crossing); the filter's own
/// attitude gives the device frame, so what it predicts is what the samples show.
void skate(fusion::skater_ekf& ekf, const fusion::track& t, double seconds, double turn_rad_s = 0) {
  for (int k = 0; k < static_cast<int>(seconds * 100); ++k) {
    const auto seg = t.segment_at(ekf.station_m());
    const double psi = t.at(ekf.station_m()).heading_rad, v = ekf.speed_mps();
    const double rate = seg.curve ? v / (t.line_radius_m() + ekf.lateral_m()) : turn_rad_s;
    const Eigen::Vector3d left(-std::sin(psi), std::cos(psi), 0);
    const Eigen::Vector3d f_world = v * rate * left + Eigen::Vector3d(0, 0, g), w_world(0, 0, rate);
    ekf.predict(ekf.time_us() + 10'000, ekf.attitude().conjugate() * f_world, ekf.attitude().conjugate() * w_world);
  }
}

/// A filter started 150 m round (in the first curve) at 12 m/s from `st`, that has learned the
/// direction of travel there (45 cycles, 4.5 s at 10 Hz), then skated 6 s onto the straight and
/// past a loop there (the station sure, the cycles' window clear of the curve's end).
fusion::skater_ekf onto_straight(const fusion::track& t, fusion::skater_ekf::start st, fusion::ekf_params p = {}) {
  const double psi0 = t.at(150.0).heading_rad;
  st.s_m = 150.0;
  st.v_mps = 12.0;
  st.q_world_phone = Eigen::Quaterniond(Eigen::AngleAxisd(psi0, Eigen::Vector3d::UnitZ()));
  fusion::skater_ekf ekf(t, p);
  ekf.init(st);
  const double rate_curve = 12.0 / (t.line_radius_m() + ekf.lateral_m());
  const Eigen::Vector3d left0(-std::sin(psi0), std::cos(psi0), 0);
  for (int i = 0; i < 45; ++i)
    ekf.fuse_stroke_means(cycle_of(ekf, 12.0 * rate_curve * left0 + Eigen::Vector3d(0, 0, g), {0, 0, rate_curve}));
  REQUIRE(ekf.travel_axis_known());
  skate(ekf, t, 6.0);
  REQUIRE(ekf.station_m() - 12.0 > t.lap_m() / 2 + 3.0);                   // the window clear of the curve's end
  REQUIRE(ekf.fuse_passing(ekf.time_us(), t.wrap(ekf.station_m()), 0.3));  // a loop: the station is sure
  REQUIRE(ekf.sigma(fusion::skater_ekf::S) < 1.0);  // (cycles are weighed only well inside a segment)
  return ekf;
}

/// How many of a filter's straights' along-track means were taken.
std::uint64_t straight_along_taken(const fusion::skater_ekf& ekf) {
  return ekf.gates().accepted[static_cast<std::size_t>(fusion::measurement::straight_along)];
}
}  // namespace

TEST_CASE("EKF: a skater crossing the lanes does not teach the gyro a bias", "[fusion][ekf]") {
  const fusion::track t(rink);
  // GIVEN a filter that has learned the direction of travel in a curve, then skated onto the
  // crossing straight at 12 m/s and taken its first cycle there
  fusion::skater_ekf ekf = onto_straight(t, {.sigma_s_m = 0.5, .sigma_v_mps = 0.3});
  fusion::skater_ekf control = ekf;
  ekf.fuse_stroke_means(cycle_of(ekf, {0, 0, g}, {0, 0, 0}));  // the straight's first cycle: its heading
  // WHEN she turns 4.8° across the lanes over 1.2 s (0.07 rad/s) and the cycle of that turn
  // is fused
  const double turn = 0.07;
  skate(ekf, t, 1.2, turn);
  const double psi = t.at(ekf.station_m()).heading_rad;
  const Eigen::Vector3d crossing_force =
      12.0 * turn * Eigen::Vector3d(-std::sin(psi), std::cos(psi), 0) + Eigen::Vector3d(0, 0, g);
  ekf.fuse_stroke_means(cycle_of(ekf, crossing_force, {0, 0, turn}));
  // THEN the straight's model (no turn) is not fused: the gyro's bias stays 0
  CHECK(ekf.gyro_bias().norm() < 1e-6);
  // while a skater whose straight began with that heading, not crossing, takes the same turn
  // as the gyro's bias (the straight's yaw rate passes its gate: 1.4σ)
  skate(control, t, 1.2, turn);
  control.fuse_stroke_means(cycle_of(control, {0, 0, g}, {0, 0, 0}));
  control.fuse_stroke_means(cycle_of(control, crossing_force, {0, 0, turn}));
  CHECK(control.gyro_bias().norm() > 1e-3);
}

TEST_CASE("EKF: on a straight, the cycles' mean along-track force takes out the tilt about the cross axis",
          "[fusion][ekf]") {
  const fusion::track t(rink);
  // GIVEN a filter that has learned the direction of travel in a curve and skated onto the
  // straight at 12 m/s past a loop, whose attitude is 1.5° off about the cross-track axis
  // (0.26 m/s² of false acceleration along the track: 3 m/s lost over a 110 m straight) and
  // 0.6° unsure of its tilt, its gyro's bias known from a still second
  fusion::skater_ekf ekf =
      onto_straight(t, {.sigma_s_m = 0.5, .sigma_v_mps = 0.3, .sigma_tilt_rad = 0.01, .sigma_gyro_bias = 0.0015});
  const double psi = t.at(ekf.station_m()).heading_rad;
  const Eigen::Vector3d left(-std::sin(psi), std::cos(psi), 0);
  const Eigen::Quaterniond truth = Eigen::Quaterniond(Eigen::AngleAxisd(1.5 * M_PI / 180, left)) * ekf.attitude();
  // What the phone measures of a skater holding her pace (gravity alone), as the filter sees it
  const auto holding_pace = [&](const fusion::skater_ekf& f) {
    const Eigen::Vector3d f_dev = truth.conjugate() * Eigen::Vector3d(0, 0, g);
    return cycle_of(f, f.attitude() * f_dev, {0, 0, 0});
  };
  const double false_along_mps2 = holding_pace(ekf).speed.mean_along_mps2;
  REQUIRE(std::abs(false_along_mps2) > 0.2);
  fusion::skater_ekf control = ekf;
  // WHEN ten such cycles (1 s at 10 Hz) are fused
  for (int i = 0; i < 10; ++i) ekf.fuse_stroke_means(holding_pace(ekf));
  // THEN the false acceleration is mostly gone, and the speed is left as the loop had it
  CHECK(std::abs(holding_pace(ekf).speed.mean_along_mps2) < 0.3 * std::abs(false_along_mps2));
  CHECK_THAT(ekf.speed_mps(), WithinAbs(12.0, 0.5));
  CHECK(straight_along_taken(ekf) == 10);
  // while a change of pace (a sprint off the curve, 2 m/s²) is not weighed against holding it
  auto sprint = cycle_of(control, Eigen::Vector3d(2.0 * std::cos(psi), 2.0 * std::sin(psi), g), {0, 0, 0});
  const Eigen::Quaterniond before = control.attitude();
  control.fuse_stroke_means(sprint);
  CHECK(straight_along_taken(control) == 0);
  CHECK(control.attitude().angularDistance(before) < 1e-3);
  // nor braking at 1 m/s² by a filter 3° unsure of its tilt (which could explain it)
  fusion::skater_ekf unsure = onto_straight(t, {.sigma_s_m = 0.5, .sigma_v_mps = 0.3, .sigma_tilt_rad = 0.05});
  REQUIRE(std::hypot(unsure.sigma(fusion::skater_ekf::TH), unsure.sigma(fusion::skater_ekf::TH + 1)) > 0.05);
  const double psi_u = t.at(unsure.station_m()).heading_rad;
  unsure.fuse_stroke_means(cycle_of(unsure, Eigen::Vector3d(-std::cos(psi_u), -std::sin(psi_u), g), {0, 0, 0}));
  CHECK(straight_along_taken(unsure) == 0);
  // nor picking up the pace at 0.4 m/s² by a filter sure of its tilt within 0.3° (a quiet gyro):
  // more than its tilt could put there
  fusion::ekf_params quiet;
  quiet.gyro_noise_rad_s_per_rthz = 0.0005;
  fusion::skater_ekf sure = onto_straight(
      t, {.sigma_s_m = 0.5, .sigma_v_mps = 0.3, .sigma_tilt_rad = 0.003, .sigma_gyro_bias = 0.0003}, quiet);
  REQUIRE(std::hypot(sure.sigma(fusion::skater_ekf::TH), sure.sigma(fusion::skater_ekf::TH + 1)) < 0.006);
  const double psi_s = t.at(sure.station_m()).heading_rad;
  sure.fuse_stroke_means(cycle_of(sure, Eigen::Vector3d(0.4 * std::cos(psi_s), 0.4 * std::sin(psi_s), g), {0, 0, 0}));
  CHECK(straight_along_taken(sure) == 0);
}

TEST_CASE("EKF: a phone that joined her under way holds the straight's pace before a curve has shown the travel",
          "[fusion][ekf]") {
  const fusion::track t(rink);
  // GIVEN filters started on a straight at 12 m/s (no curve since: the direction of travel in
  // the phone is not learned), past a loop, their attitude 1.5° off about the cross-track axis
  // (0.26 m/s² of false acceleration), 1.7° unsure of the tilt: one a phone that joined her
  // under way, one a standing start's; and a standing start's begun 15 m before the end of the
  // curve before that straight (her first passing came late), too little of it for the travel
  const auto started = [&](bool under_way, double s_m, double skated_s) {
    fusion::skater_ekf::start st{.sigma_s_m = 0.5, .sigma_v_mps = 0.3};
    st.s_m = s_m;
    st.v_mps = 12.0;
    st.q_world_phone = Eigen::Quaterniond(Eigen::AngleAxisd(t.at(st.s_m).heading_rad, Eigen::Vector3d::UnitZ()));
    st.under_way = under_way;
    fusion::skater_ekf ekf(t);
    ekf.init(st);
    skate(ekf, t, skated_s);
    REQUIRE(!ekf.travel_axis_known());
    return ekf;
  };
  const double straight_m = t.lap_m() / 2 + 30.0;
  fusion::skater_ekf joined = started(true, straight_m, 1.0), standing = started(false, straight_m, 1.0),
                     late = started(false, t.lap_m() / 2 - 15.0, 4.75);
  REQUIRE(std::abs(late.station_m() - joined.station_m()) < 1.0);
  const double psi = t.at(joined.station_m()).heading_rad;
  const Eigen::Vector3d left(-std::sin(psi), std::cos(psi), 0);
  const Eigen::Quaterniond truth = Eigen::Quaterniond(Eigen::AngleAxisd(1.5 * M_PI / 180, left)) * joined.attitude();
  const auto holding_pace = [&](const fusion::skater_ekf& f, double along_mps2 = 0) {
    const Eigen::Vector3d f_dev =
        truth.conjugate() * Eigen::Vector3d(along_mps2 * std::cos(psi), along_mps2 * std::sin(psi), g);
    return cycle_of(f, f.attitude() * f_dev, {0, 0, 0});
  };
  const double false_along_mps2 = holding_pace(joined).speed.mean_along_mps2;
  REQUIRE(std::abs(false_along_mps2) > 0.2);
  // WHEN ten cycles of her holding her pace are fused into each
  for (int i = 0; i < 10; ++i) {
    joined.fuse_stroke_means(holding_pace(joined));
    standing.fuse_stroke_means(holding_pace(standing));
    late.fuse_stroke_means(holding_pace(late));
  }
  // THEN the joined phone's false acceleration is mostly gone; a standing start's first
  // straight (she accelerates there) is left to the loops; but a curve behind a standing
  // start's filter ends her start as well as a learned travel does (an arena skater's, begun
  // with 43 m of a curve left, ran to 15-18 m/s down the next straight, its pitch unwatched)
  CHECK(straight_along_taken(joined) == 10);
  CHECK(std::abs(holding_pace(joined).speed.mean_along_mps2) < 0.3 * std::abs(false_along_mps2));
  CHECK(straight_along_taken(standing) == 0);
  CHECK(straight_along_taken(late) == 10);
  CHECK(std::abs(holding_pace(late).speed.mean_along_mps2) < 0.3 * std::abs(false_along_mps2));
  // and with its tilt that unsure, 0.8 m/s² more (beyond the cap a converged filter has for a
  // change of pace) is still taken as the tilt it can be
  fusion::skater_ekf joined_far = started(true, straight_m, 1.0);
  joined_far.fuse_stroke_means(holding_pace(joined_far, -0.8));
  REQUIRE(std::abs(holding_pace(joined_far, -0.8).speed.mean_along_mps2) > 0.5);
  CHECK(straight_along_taken(joined_far) == 1);
  // while once a curve has shown the direction of travel, the cap holds for it too
  fusion::skater_ekf::start st_curve{.sigma_s_m = 0.5, .sigma_v_mps = 0.3};
  st_curve.under_way = true;
  fusion::skater_ekf curved = onto_straight(t, st_curve);
  const double psi_c = t.at(curved.station_m()).heading_rad;
  curved.fuse_stroke_means(
      cycle_of(curved, Eigen::Vector3d(-0.8 * std::cos(psi_c), -0.8 * std::sin(psi_c), g), {0, 0, 0}));
  CHECK(straight_along_taken(curved) == 0);
}

TEST_CASE("EKF: the covariance step from the moved rows equals the dense F·P·Fᵀ", "[fusion][ekf]") {
  using ekf = fusion::skater_ekf;
  std::mt19937 rng(3);
  std::normal_distribution<double> n01(0, 1);
  for (int trial = 0; trial < 20; ++trial) {
    // GIVEN a covariance and a transition moved where predict() moves it
    ekf::mat A = ekf::mat::NullaryExpr([&](Eigen::Index, Eigen::Index) { return n01(rng); });
    const ekf::mat P = A * A.transpose();
    ekf::mat F = ekf::mat::Identity();
    for (const int r : {ekf::S, ekf::D, ekf::V, ekf::TH, ekf::TH + 1, ekf::TH + 2, ekf::L})
      for (int c = 0; c < ekf::N; ++c)
        if (n01(rng) > 0) F(r, c) += 0.01 * n01(rng);
    // THEN the structured product is the dense one
    const ekf::mat dense = F * P * F.transpose();
    CHECK((ekf::propagate_covariance(F, P) - dense).cwiseAbs().maxCoeff() < 1e-12 * dense.cwiseAbs().maxCoeff());
  }
}

TEST_CASE("EKF: over a gap without samples the phone turns with the track and the curve's lean", "[fusion][ekf]") {
  const fusion::track t(rink);
  // GIVEN a skater at 12 m/s leaning into a curve 8 m before its end, the phone's frame her
  // body's (x forward, y left, z up) and the filter sure of its attitude
  const double curve_end_m = t.straight_m() + t.curve_m();  // the first curve's
  REQUIRE_FALSE(t.segment_at(curve_end_m).curve);
  REQUIRE(t.segment_at(curve_end_m - 0.1).curve);
  const double v = 12.0, s0 = curve_end_m - 8.0;
  const double lean_rad = std::atan(v * v / (g * (t.line_radius_m() + lateral_m)));
  const auto body = [&](double s, double lean) {
    const double psi = t.heading_at(s);
    return Eigen::Quaterniond(Eigen::AngleAxisd(-lean, Eigen::Vector3d(std::cos(psi), std::sin(psi), 0))) *
           Eigen::Quaterniond(Eigen::AngleAxisd(psi, Eigen::Vector3d::UnitZ()));
  };
  fusion::skater_ekf::start st;
  st.s_m = s0;
  st.v_mps = v;
  st.l_m = lateral_m;
  st.q_world_phone = body(s0, lean_rad);
  st.sigma_tilt_rad = 0.01;
  st.sigma_yaw_rad = 0.01;
  fusion::skater_ekf ekf(t);
  ekf.init(st);
  // (the lean is the curve's: along her body's up the phone feels gravity and the centripetal
  // force together, which the filter reads as the force toward the curve's centre, level)
  const double centripetal_mps2 = v * v / (t.line_radius_m() + lateral_m);
  const auto leaning = ekf.view(Eigen::Vector3d(0, 0, std::hypot(g, centripetal_mps2)), Eigen::Vector3d::Zero());
  CHECK_THAT(leaning.cross_mps2, WithinAbs(centripetal_mps2, 0.01));
  CHECK_THAT(leaning.vertical_mps2, WithinAbs(0.0, 0.01));
  // WHEN her phone's datagrams are lost for 3 s, and the next sample comes upright on the
  // straight after the curve (gravity alone, no turn)
  const Eigen::Vector3d upright_f(0, 0, g), no_turn(0, 0, 0);
  ekf.predict(3'000'000, upright_f, no_turn);
  // THEN she is on the straight, and the attitude is hers there: the straight's heading, no
  // lean (kept as it was, 17° of heading and 28° of lean off, the curve's force would read
  // along and across the track)
  REQUIRE_FALSE(t.segment_at(ekf.station_m()).curve);
  CHECK(ekf.attitude().angularDistance(body(ekf.station_m(), 0)) < 0.5 * M_PI / 180);
  // AND its heading is as sure as the track's is of it, to within a lane change: 3 s of
  // coast_yaw_sigma_rad_per_s more, the tilt as sure as before
  CHECK_THAT(ekf.sigma(fusion::skater_ekf::TH + 2), WithinAbs(std::hypot(0.01, 0.05 * 2.95), 0.01));
  CHECK(ekf.sigma(fusion::skater_ekf::TH) < 0.02);
  // AND a second upright on the straight is neither a push nor a fall: no speed gained or lost
  for (int i = 1; i <= 100; ++i) ekf.predict(3'000'000 + i * 10'000, upright_f, no_turn);
  CHECK_THAT(ekf.speed_mps(), WithinAbs(v, 0.05));
}
