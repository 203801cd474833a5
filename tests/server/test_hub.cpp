#include "server/core/hub.hpp"

#include <spdlog/spdlog.h>
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <optional>
#include <utility>

#include "clients/calibrate/six_position.hpp"
#include "clients/sim/arena.hpp"
#include "clients/sim/hub_driver.hpp"
#include "protocol/messages.hpp"
#include "server/fusion/track.hpp"

using namespace rinknav;

namespace {
struct captured_outputs final : core::outputs {
  std::vector<std::string> published;
  void publish(core::message_kind, const std::string&, std::shared_ptr<const std::string> json) override {
    published.push_back(*json);
  }
  void send_to(const std::string&, std::vector<std::uint8_t>) override {}
};
std::span<const std::uint8_t> bytes(const std::string& s) {
  return {reinterpret_cast<const std::uint8_t*>(s.data()), s.size()};
}
/// The rink the simulator's scenarios are laid out on.
config::config sormarka() {
  std::string err;
  auto cfg = config::load(std::string(RINKNAV_SOURCE_DIR) + "/config/sormarka.json", err);
  REQUIRE(cfg);
  return *cfg;
}
/// The benchmark's "phone joins moving" session: a training skater in the inner lane whose
/// phone streams from 45 s, and a race skater (outer lane first) whose phone streams from 30 s.
sim::scenario joining_phones(std::uint64_t seed, double duration_s = 240) {
  sim::scenario sc;
  sc.seed = seed;
  sc.duration_s = duration_s;
  sc.skaters = {{"s1", sim::pattern::training, sim::mounting::back_pouch, 12.6, 1.5, 3, 0.2, true, 45},
                {"s2", sim::pattern::race, sim::mounting::armband, 13.2, 1.4, 3, 0.2, true, 30}};
  return sc;
}
/// The lane an estimate shows: its distance from the measurement line at its station.
double shown_lateral_m(const fusion::track& track, const protocol::msg::estimate& e) {
  const auto on_line = track.at(e.s);
  return std::hypot(e.x - on_line.x_m, e.y - on_line.y_m);
}
/// The estimates a dashboard is shown that rest on a phone (not the loops alone), read back.
struct phone_estimates final : core::outputs {
  std::vector<protocol::msg::estimate> fused;
  void publish(core::message_kind kind, const std::string&, std::shared_ptr<const std::string> json) override {
    protocol::msg::estimate e;
    if (kind == core::message_kind::estimate && protocol::msg::parse(*json, e) == protocol::errc::ok &&
        e.src != protocol::msg::source::loops)
      fused.push_back(std::move(e));
  }
  sim::hub_driver::requests sent;  ///< what the hub sent the decoders
  void send_to(const std::string& source, std::vector<std::uint8_t> bytes) override {
    sent.emplace_back(source, std::move(bytes));
  }
};
/// Feeds the simulated arena to the hub in simulated time for `seconds` from its start, its
/// decoders answering what the hub sends them (`sent`, filled by the test's outputs), or
/// answering nothing without it.
void drive(core::hub& h, sim::arena& arena, const config::config& cfg, std::int64_t start_us, double seconds,
           std::vector<sim::truth_sample>& truth, sim::hub_driver::requests* sent) {
  sim::hub_driver driver(h, arena, cfg, start_us, sent);
  driver.run_until(start_us + static_cast<std::int64_t>(seconds * 1e6), &truth);
}
}  // namespace

TEST_CASE("Hub: a flood of senders cannot grow memory without bound", "[server][hub]") {
  spdlog::set_level(spdlog::level::warn);  // one info line per new device is 256 lines here
  std::string err;
  auto cfg = config::parse(R"({"skaters":[{"id":"s1","imu_device":"ada"}]})", err);
  REQUIRE(cfg);
  captured_outputs out;
  core::hub h(*cfg, out, nullptr, false);
  const std::string csv =
      "gyroTimestamp_sinceReboot(s),gyroRotationX(rad/s),gyroRotationY(rad/s),gyroRotationZ(rad/s),deviceID(txt)\n";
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

TEST_CASE("Hub: the fused 100 m splits of a simulated skater are the truth's, each mark once",
          "[server][hub][splits]") {
  spdlog::set_level(spdlog::level::warn);
  // GIVEN the Sørmarka config and the simulated arena: one training skater with a phone in an
  // armband, its decoders answering GET_TIME, fed to the hub in simulated time for 100 s
  const auto cfg = sormarka();
  sim::scenario sc;
  sc.duration_s = 100;
  sc.skaters = {{"s2", sim::pattern::training, sim::mounting::armband, 11.6, 1.7, 3.0, 0.2, true, 0}};
  const std::int64_t start_us = 1'765'650'000'000'000;
  sim::arena arena(cfg, sc, start_us);
  struct split_capture final : core::outputs {
    std::vector<nlohmann::json> fused_splits;
    sim::hub_driver::requests sent;  ///< what the hub sent the decoders
    void publish(core::message_kind kind, const std::string&, std::shared_ptr<const std::string> json) override {
      auto j = nlohmann::json::parse(*json);
      if (kind == core::message_kind::split && j["source"] == "fused") fused_splits.push_back(j);
    }
    void send_to(const std::string& source, std::vector<std::uint8_t> bytes) override {
      sent.emplace_back(source, std::move(bytes));
    }
  } out;
  core::hub h(cfg, out, nullptr, true);
  std::vector<sim::truth_sample> truth;
  drive(h, arena, cfg, start_us, 100, truth, &out.sent);
  // WHEN each split's crossing time is compared with the truth's crossing of that mark
  const fusion::track track(cfg.rink);
  const auto truth_crossing_s = [&](double mark_m, double near_s) {
    double best = 1e18;
    for (std::size_t i = 1; i < truth.size(); ++i) {
      const double a = track.circular_diff(truth[i - 1].station_m, mark_m),
                   b = track.circular_diff(truth[i].station_m, mark_m);
      const double t_s = static_cast<double>(truth[i].t_us) / 1e6;
      if (a < 0 && b >= 0 && b - a < 5 && std::abs(t_s - near_s) < std::abs(best - near_s)) best = t_s;
    }
    return best;
  };
  // THEN about one split per 100 m skated arrived (about 1000 m after the EKF starts), in
  // order, no mark twice, each within 0.3 s of the truth and its split time within 0.4 s
  REQUIRE(out.fused_splits.size() >= 7);
  double prev_t = 0, prev_truth_s = 0;
  for (const auto& s : out.fused_splits) {
    const double t = s["t"], mark = std::stod(s["loop"].get<std::string>()),
                 from = std::stod(s["from_loop"].get<std::string>());
    INFO("split " << s.dump());
    CHECK(t > prev_t);
    CHECK(std::fmod(from + 100.0, 400.0) == mark);  // the previous 100 m mark of the lap
    const double truth_s = truth_crossing_s(mark, t);
    CHECK(std::abs(t - truth_s) < 0.3);
    if (prev_truth_s > 0) CHECK(std::abs(s["split_time"].get<double>() - (truth_s - prev_truth_s)) < 0.4);
    prev_t = t;
    prev_truth_s = truth_s;
  }
}

TEST_CASE("Hub: a phone that joins a stroking skater starts from the truth's speed and lane", "[server][hub][join]") {
  spdlog::set_level(spdlog::level::warn);
  // GIVEN the simulated arena with sensors free of errors, and two skaters whose phones start
  // streaming when they are under way: a training skater in the inner lane and a race skater
  // who is in the outer lane when the phone joins. Their bodies lean with each stroke's
  // lateral push and sway every second stroke: a curve's device-frame means lean with them.
  const auto cfg = sormarka();
  auto sc = joining_phones(11, 120);  // the glide at the end is not in the 60 s run
  sc.perfect_phones = true;
  const std::int64_t start_us = 1'765'650'000'000'000;
  sim::arena arena(cfg, sc, start_us);
  phone_estimates out;
  core::hub h(cfg, out, nullptr, true);
  std::vector<sim::truth_sample> truth;
  drive(h, arena, cfg, start_us, 60, truth, nullptr);  // clocks from the arrival
  // WHEN the first estimate from each phone's EKF is compared with the truth at its time
  // THEN its speed is within 2.5 % and it is within 1.5 m of the skater (the device-frame
  // means gave the speed and the radius 6–7 % low: 1.8 m and 2.6 m off)
  for (const std::size_t who : {0u, 1u}) {
    const std::string id = sc.skaters[who].id;
    INFO(id);
    const auto first = std::find_if(out.fused.begin(), out.fused.end(), [&](const auto& e) { return e.skater == id; });
    REQUIRE(first != out.fused.end());
    const auto& e = *first;
    const sim::truth_sample* at = nullptr;
    for (const auto& ts : truth)
      if (ts.skater == who && static_cast<double>(ts.t_us) / 1e6 <= e.t) at = &ts;
    REQUIRE(at);
    INFO("t " << e.t - static_cast<double>(start_us) / 1e6 << " truth t "
              << static_cast<double>(at->t_us - start_us) / 1e6 << " speed " << e.speed << " truth " << at->speed_mps
              << ", lateral " << at->lateral_m);
    CHECK(e.t > static_cast<double>(start_us) / 1e6 + sc.skaters[who].phone_join_s);
    CHECK(std::abs(e.speed - at->speed_mps) < 0.025 * at->speed_mps);
    CHECK(std::hypot(e.x - at->x_m, e.y - at->y_m) < 1.5);
  }
}

/// A simulated session fed to a hub on `cfg` in simulated time: what it published and, for
/// each fused estimate, the truth of its skater at its time.
struct sim_run {
  std::int64_t start_us = 0;  ///< the session's start
  phone_estimates out;
  std::vector<sim::truth_sample> truth;
  std::vector<std::size_t> truth_at;  ///< per out.fused: index of its skater's truth sample at or before it
  /// RMS of error(estimate, truth) over the estimates while their skater moves (1 m/s or
  /// more) and the error is a number (NaN leaves an estimate out), and how many there were.
  template <class Error>
  std::pair<double, std::size_t> moving_rms(Error error) const {
    double sum_sq = 0;
    std::size_t n = 0;
    for (std::size_t i = 0; i < out.fused.size(); ++i) {
      const auto& at = truth[truth_at[i]];
      if (at.speed_mps < 1.0) continue;
      const double e = error(out.fused[i], at);
      if (std::isnan(e)) continue;
      sum_sq += e * e;
      ++n;
    }
    return {n ? std::sqrt(sum_sq / static_cast<double>(n)) : NAN, n};
  }
  std::string metrics;  ///< the hub's /metrics at the end
  /// A sample's value in `metrics` ("name{labels}" exactly), or none.
  std::optional<double> metric(const std::string& name_and_labels) const {
    const auto at = metrics.find("\n" + name_and_labels + " ");
    if (at == std::string::npos) return std::nullopt;
    return std::stod(metrics.substr(at + name_and_labels.size() + 2));
  }
  /// The distance a skater is shown from her first fused estimate to her last against the path
  /// she skated between them: (shown m, skated m), or nothing without two estimates.
  std::optional<std::pair<double, double>> shown_and_skated_m(const std::string& skater) const {
    std::optional<std::size_t> first, last;
    for (std::size_t i = 0; i < out.fused.size(); ++i)
      if (out.fused[i].skater == skater) {
        if (!first) first = i;
        last = i;
      }
    if (!first || *first == *last) return std::nullopt;
    return std::pair{out.fused[*last].distance_m - out.fused[*first].distance_m,
                     truth[truth_at[*last]].path_m - truth[truth_at[*first]].path_m};
  }
};
/// The scenario on one of the benchmark's seeds (its start time too), for `seconds` of it or
/// its whole duration.
sim_run simulate(const config::config& cfg, const sim::scenario& sc, std::optional<double> seconds = std::nullopt) {
  sim_run run;
  run.start_us = 1'765'650'000'000'000 + static_cast<std::int64_t>(sc.seed) * 1'000'000'000LL;
  sim::arena arena(cfg, sc, run.start_us);
  core::hub h(cfg, run.out, nullptr, true);
  drive(h, arena, cfg, run.start_us, seconds.value_or(sc.duration_s), run.truth, &run.out.sent);
  run.metrics = h.metrics_text();
  std::size_t ti = 0;
  for (const auto& e : run.out.fused) {
    while (ti + 1 < run.truth.size() && static_cast<double>(run.truth[ti + 1].t_us) / 1e6 <= e.t) ++ti;
    const std::size_t who = arena.skater_index(e.skater);
    std::size_t at = ti;
    while (at > 0 && run.truth[at].skater != who) --at;
    REQUIRE(run.truth[at].skater == who);
    run.truth_at.push_back(at);
  }
  return run;
}
/// The study's pushed box at 5 m/s (up to 26 s between loops) for 240 s with the phone's
/// errors, on one of the benchmark's seeds.
sim::scenario box_session(std::uint64_t seed) {
  sim::scenario sc;
  sc.seed = seed;
  sc.duration_s = 240;
  sc.skaters = {{"s3", sim::pattern::box, sim::mounting::box_flat, 5.0, 1.0, 3, 0.2, true, 0}};
  return sc;
}
sim_run push_box(const config::config& cfg, std::uint64_t seed) { return simulate(cfg, box_session(seed)); }

TEST_CASE("Hub: an EKF that has a moving skater standing restarts from the loops", "[server][hub][guard]") {
  spdlog::set_level(spdlog::level::warn);
  // GIVEN the study's pushed box, seed 19 of the benchmark: late in the run its EKF let the
  // speed run down over 12 s to 0 m/s, its sigmas growing with it, and held it there while
  // the box kept going (9.2 m, against 3.3 m for the loops alone). Its config does not say it
  // is on a box: nothing holds its tilt level. (With the gyro's noise at a still phone's, as
  // then: at twice it, since #17, this seed's tilt no longer runs away; nor with the straights'
  // mean along-track force fused, which holds the tilt about the cross axis: off, as then.)
  auto cfg = sormarka();
  cfg.skaters[2].carrier = config::carrier::skater;
  cfg.fusion.ekf.gyro_noise_rad_s_per_rthz = 0.0015;
  cfg.fusion.ekf.straight_along_sigma_mps2 = 1e3;
  const auto run = push_box(cfg, 19);
  // WHEN its published speed is compared with the truth
  // THEN it never has the box standing (under 1 m/s) for more than 3 s while it moves at 2 m/s
  // or more
  REQUIRE(run.out.fused.size() > 1000);
  double standing_s = 0, longest_s = 0, prev_t = run.out.fused.front().t;
  for (std::size_t i = 0; i < run.out.fused.size(); ++i) {
    const auto& e = run.out.fused[i];
    const bool wrongly_standing = e.speed < 1.0 && run.truth[run.truth_at[i]].speed_mps > 2.0;
    standing_s = wrongly_standing ? standing_s + (e.t - prev_t) : 0.0;
    longest_s = std::max(longest_s, standing_s);
    prev_t = e.t;
  }
  CHECK(longest_s < 3.0);
  // AND /metrics says the guard restarted it
  CHECK(run.metric("rinknav_ekf_restarts_total{skater=\"s3\"}").value_or(0) >= 1);
}

TEST_CASE("Hub: /metrics counts each skater's gate results and curve landmarks", "[server][hub][metrics]") {
  spdlog::set_level(spdlog::level::warn);
  // GIVEN two skaters whose phones join them under way, for 150 s (about four laps with phones)
  const auto run = simulate(sormarka(), joining_phones(5, 150));
  for (const std::string who : {"s1", "s2"}) {
    INFO("skater " << who);
    const auto gate = [&](const char* kind, const char* result) {
      return run.metric("rinknav_ekf_gate_total{skater=\"" + who + "\",measurement=\"" + kind + "\",result=\"" +
                        result + "\"}");
    };
    // THEN every kind is exported, accepted and rejected
    for (const char* kind : fusion::measurement_names) {
      CHECK(gate(kind, "accepted").has_value());
      CHECK(gate(kind, "rejected").has_value());
    }
    // AND loops, curve windows and landmarks were fused (five loops a lap, four boundaries)
    CHECK(gate("passing", "accepted").value_or(0) >= 10);
    CHECK(gate("curve_rate", "accepted").value_or(0) >= 50);
    CHECK(gate("straight_force", "accepted").value_or(0) >= 50);
    CHECK(gate("landmark", "accepted").value_or(0) + gate("landmark", "rejected").value_or(0) >= 8);
    CHECK(run.metric("rinknav_curve_landmarks_total{skater=\"" + who + "\"}").value_or(0) >= 8);
    // AND nearly every passing passed the gate (a skater the filter follows)
    CHECK(gate("passing", "rejected").value_or(99) <= gate("passing", "accepted").value_or(0) / 5);
    CHECK(run.metric("rinknav_ekf_restarts_total{skater=\"" + who + "\"}").has_value());
    // AND the loops were checked against both estimators before each was fused, and on the
    // project's own simulator the EKF predicted them better than the loops alone
    CHECK(run.metric("rinknav_prediction_checks_total{skater=\"" + who + "\"}").value_or(0) >= 8);
    const auto rms = [&](const char* estimator) {
      return run.metric("rinknav_prediction_rms_meters{skater=\"" + who + "\",estimator=\"" + estimator + "\"}");
    };
    REQUIRE(rms("ekf").has_value());
    REQUIRE(rms("loops").has_value());
    CHECK(*rms("ekf") > 0);
    CHECK(*rms("ekf") < *rms("loops"));
  }
  // AND a skater without a phone has none of them
  CHECK_FALSE(run.metric("rinknav_curve_landmarks_total{skater=\"s4\"}").has_value());
}

TEST_CASE("Hub: a phone on a box the config calls a box keeps within a metre of it", "[server][hub][box]") {
  spdlog::set_level(spdlog::level::warn);
  // GIVEN the pushed box, seed 2, and the shipped config, which says that Cato's phone rides
  // on a box
  const auto cfg = sormarka();
  REQUIRE(cfg.skaters[2].carrier == config::carrier::box);
  const auto run = push_box(cfg, 2);
  // WHEN its published positions are compared with the truth while it moves
  // THEN the RMSE is under 1 m: the box's tilt is held level, so the gyro's walk does not
  // tilt gravity into its speed between loops (without it: 1.9 m)
  const auto [rmse_m, n] =
      run.moving_rms([](const auto& e, const auto& at) { return std::hypot(e.x - at.x_m, e.y - at.y_m); });
  REQUIRE(n > 1000);
  INFO("position RMSE " << rmse_m << " m over " << n << " estimates");
  CHECK(rmse_m < 1.0);
}

TEST_CASE("Hub: a joining phone's first crossing straight follows the race's lane change",
          "[server][hub][join][lane]") {
  spdlog::set_level(spdlog::level::warn);
  // GIVEN the benchmark's joining phones, seed 1, with the phones' errors: the race skater's
  // phone starts streaming at 30 s in the outer lane, and on the crossing straight (stations
  // 194–304 m) at about 55 s she changes into the inner lane, 4 m across. Her EKF has seen one
  // curve by then, so its yaw is still 2° unsure (its sigma).
  const auto cfg = sormarka();
  const auto run = simulate(cfg, joining_phones(1), 62);
  // WHEN the lane she is shown in at the end of that straight (58–60 s, stations 275–300 m)
  // is compared with the truth
  // THEN it is within 1.5 m: the change is measured against the heading the straight began
  // with, which carries the yaw's error too (against the tangent, that error hid the change
  // below its threshold and the lane stayed 4.3 m out)
  const fusion::track track(cfg.rink);
  std::size_t n = 0;
  double worst_m = 0;
  for (std::size_t i = 0; i < run.out.fused.size(); ++i) {
    const auto& e = run.out.fused[i];
    const double t_s = e.t - static_cast<double>(run.start_us) / 1e6;
    if (e.skater != "s2" || t_s < 58.0 || t_s > 60.0) continue;
    worst_m = std::max(worst_m, std::abs(shown_lateral_m(track, e) - run.truth[run.truth_at[i]].lateral_m));
    ++n;
  }
  REQUIRE(n > 10);
  INFO("worst lane error " << worst_m << " m over " << n << " estimates");
  CHECK(worst_m < 1.5);
}

TEST_CASE("Hub: skaters who hold their line through the curves are shown in it", "[server][hub][lane]") {
  spdlog::set_level(spdlog::level::warn);
  // GIVEN the benchmark's training session, seed 1, with the phones' errors: two skaters with
  // phones in the inner lane, 0.8 m off the measurement line, holding it through the curves
  const auto cfg = sormarka();
  sim::scenario sc;
  sc.seed = 1;
  sc.duration_s = 240;
  sc.skaters = {{"s1", sim::pattern::training, sim::mounting::back_pouch, 12.4, 1.45, 3, 0.2, true, 0},
                {"s2", sim::pattern::training, sim::mounting::armband, 11.6, 1.7, 4, 0.2, true, 0}};
  const auto run = simulate(cfg, sc);
  // WHEN the lane they are shown in within the curves (3 m clear of their ends) is compared
  // with the truth
  // THEN it is within 0.215 m rms (0.20 m): in a curve the lane walks 0.15 m/√s, so every
  // stroke cycle's rate and force add to one lane (walking 0.35 m/√s, as on a straight
  // without a heading, each curve read its own: 0.23 m)
  const fusion::track track(cfg.rink);
  const auto [lane_rms_m, n] = run.moving_rms([&](const auto& e, const auto& at) {
    const auto seg = track.segment_at(e.s);
    const double w = track.wrap(e.s);
    if (!seg.curve || w < seg.start_m + 3 || w > seg.end_m - 3) return double(NAN);
    return shown_lateral_m(track, e) - at.lateral_m;
  });
  REQUIRE(n > 1000);
  INFO("lane RMS error in the curves " << lane_rms_m << " m over " << n << " estimates");
  CHECK(lane_rms_m < 0.215);
}

TEST_CASE("Hub: a joining phone that first sees a curve's end starts its EKF in that curve", "[server][hub][join]") {
  spdlog::set_level(spdlog::level::warn);
  // GIVEN the benchmark's joining phones, seeds 1-4, with the phones' errors: the race
  // skater's phone starts streaming at 30 s just before a curve, too late to see its start,
  // so the first landmark it sees is the curve's end; its gyro bias is unknown (no still
  // period), up to 0.5 °/s on each axis
  const auto cfg = sormarka();
  double sum_sq = 0;
  std::size_t n = 0;
  for (std::uint64_t seed = 1; seed <= 4; ++seed) {
    const auto run = simulate(cfg, joining_phones(seed));
    const auto [rms_mps, count] = run.moving_rms(
        [](const auto& e, const auto& at) { return e.skater == "s2" ? e.speed - at.speed_mps : double(NAN); });
    INFO("seed " << seed << ": speed RMS error " << rms_mps << " m/s over " << count << " estimates");
    CHECK(count > 1000);
    sum_sq += rms_mps * rms_mps * static_cast<double>(count);
    n += count;
  }
  // WHEN her published speed is compared with the truth while she moves
  // THEN it is within 0.33 m/s rms over the four runs (0.29 m/s): the EKF starts early in
  // that curve, from the samples kept, and its turn shows it the tilt and the gyro's bias
  // (started at the curve's end: 0.41 m/s, 0.36-0.50 on each seed)
  const double rms_mps = std::sqrt(sum_sq / static_cast<double>(n));
  INFO("speed RMS error " << rms_mps << " m/s over " << n << " estimates");
  CHECK(rms_mps < 0.33);
}

TEST_CASE("Hub: a joining phone whose lane comes in late counts the path on the lane found",
          "[server][hub][join][distance]") {
  spdlog::set_level(spdlog::level::warn);
  // GIVEN the benchmark's joining phones, seed 5, with the phones' errors: the training
  // skater's phone starts streaming at 45 s in a curve, and the radius it first reads there
  // (force / rate², the accelerometer's bias in it) puts her lane 1.7 m out; it takes 20-50 s
  // of curves to come in
  const auto cfg = sormarka();
  const auto run = simulate(cfg, joining_phones(5));
  // WHEN the distance she is shown from her first fused estimate to her last is compared with
  // the path she skated between them
  const auto distances = run.shown_and_skated_m("s1");
  REQUIRE(distances);
  const auto [shown_m, skated_m] = *distances;
  REQUIRE(skated_m > 1500);
  // THEN it is within 0.4 % (0.25 %): the distance is a state of the EKF, so the lane found
  // later corrects the path already counted on the wrong one (counted from the speed alone:
  // +0.56 %)
  const double error_pct = 100.0 * (shown_m - skated_m) / skated_m;
  INFO("shown " << shown_m << " m, skated " << skated_m << " m: " << error_pct << " %");
  CHECK(std::abs(error_pct) < 0.4);
}

TEST_CASE("Hub: a box whose phone was calibrated in the six positions counts its path within 0.4 %",
          "[server][hub][box][distance]") {
  spdlog::set_level(spdlog::level::warn);
  // GIVEN the pushed box, seed 7: its accelerometer reads 0.22 m/s² off and 1.4 % short across
  // the track. At 5 m/s the curve's centripetal force is 0.9 m/s², so 0.01 m/s² of it is 0.3 m
  // of lane, and 0.3 m of lane is 0.5 % of the path. Uncalibrated, its distance is −0.84 %.
  auto cfg = sormarka();
  const auto sc = box_session(7);
  // WHEN its phone was first laid still in the six positions (the recording the simulated
  // phone makes, read as rinknav-calibrate reads it) and the calibration is in the config
  const sim::arena phone(cfg, sc, 0);
  std::size_t skipped = 0;
  const auto samples = calibrate::read_sensorlog(phone.calibration_recording(0), skipped);
  CHECK(skipped == 0);
  std::string error;
  const auto cal = calibrate::six_position(calibrate::still_phases(samples), error);
  REQUIRE(cal);
  REQUIRE(cfg.skaters[2].id == "s3");
  cfg.skaters[2].calibration = cal;
  const auto run = simulate(cfg, sc);
  // THEN the distance it is shown from its first fused estimate to its last is within 0.4 %
  // of the path it was pushed between them (−0.20 %)
  REQUIRE(run.out.fused.size() > 1000);
  const auto distances = run.shown_and_skated_m("s3");
  REQUIRE(distances);
  const auto [shown_m, skated_m] = *distances;
  REQUIRE(skated_m > 1000);
  const double error_pct = 100.0 * (shown_m - skated_m) / skated_m;
  INFO("shown " << shown_m << " m, skated " << skated_m << " m: " << error_pct << " %");
  CHECK(std::abs(error_pct) < 0.4);
}

TEST_CASE("Hub: a box that keeps its lane is not moved across by its yaw's wander", "[server][hub][box][lane]") {
  spdlog::set_level(spdlog::level::warn);
  // GIVEN the pushed box, seed 6: 22 s straights at 5 m/s, its yaw 2.3° unsure and wandering
  // 1.7° over a straight against the heading the straight began with
  const auto cfg = sormarka();
  const auto run = push_box(cfg, 6);
  // WHEN the lane it is shown in is compared with the truth while it moves
  // THEN it is within 0.6 m rms (0.24 m; 0.47 m on 2026-12-16): the lane moves only for a
  // heading beyond four times what the yaw has wandered since the straight began (with the
  // gyro's bias alone counted: 0.66 m, 1.0–1.3 m late in the run)
  const fusion::track track(cfg.rink);
  const auto [lane_rms_m, n] =
      run.moving_rms([&](const auto& e, const auto& at) { return shown_lateral_m(track, e) - at.lateral_m; });
  REQUIRE(n > 1000);
  INFO("lane RMS error " << lane_rms_m << " m over " << n << " estimates");
  CHECK(lane_rms_m < 0.6);
}

TEST_CASE("Hub: every field of a fused estimate agrees with the simulator's truth", "[server][hub][fields]") {
  spdlog::set_level(spdlog::level::warn);
  // GIVEN a training skater with an armband phone, 1.7 strokes a second at cruise, seed 1,
  // 90 s of the session
  const auto cfg = sormarka();
  sim::scenario sc;
  sc.seed = 1;
  sc.duration_s = 240;
  sc.skaters = {{"s2", sim::pattern::training, sim::mounting::armband, 11.6, 1.7, 3.0, 0.2, true, 0}};
  const auto run = simulate(cfg, sc, 90);
  const fusion::track track(cfg.rink);
  // WHEN each published field is compared with the truth at the estimate's time
  const auto truth_heading = [&](const sim::truth_sample& at) {
    return track.at(at.station_m, at.lateral_m).heading_rad;
  };
  const auto [velocity_rms, n] = run.moving_rms([&](const auto& e, const auto& at) {
    return std::hypot(e.vx - at.speed_mps * std::cos(truth_heading(at)),
                      e.vy - at.speed_mps * std::sin(truth_heading(at)));
  });
  const auto [heading_rms, n_heading] = run.moving_rms(
      [&](const auto& e, const auto& at) { return std::remainder(e.heading - truth_heading(at), 2 * M_PI); });
  const auto [station_rms, n_station] =
      run.moving_rms([&](const auto& e, const auto& at) { return track.circular_diff(e.s, track.wrap(at.station_m)); });
  // The stroke rate once the start's quick strokes have settled (the simulator's rate decays
  // from 2.6 Hz to the cruise rate with 4 s: within 1 % after 20 s)
  const auto [stroke_rms, n_stroke] = run.moving_rms([&](const auto& e, const auto& at) {
    if (static_cast<double>(at.t_us - run.start_us) / 1e6 < sc.skaters[0].start_s + 20 || !e.stroke_rate_hz)
      return std::nan("");
    return *e.stroke_rate_hz - sc.skaters[0].stroke_hz;
  });
  // The published sigmas against the errors they claim to bound: the share of estimates whose
  // error is within 2 sigma, and the RMS error over the RMS sigma
  double pos_err_sq = 0, pos_sigma_sq = 0, speed_err_sq = 0, speed_sigma_sq = 0;
  std::size_t within_2sigma = 0, counted = 0;
  for (std::size_t i = 0; i < run.out.fused.size(); ++i) {
    const auto& e = run.out.fused[i];
    const auto& at = run.truth[run.truth_at[i]];
    if (at.speed_mps < 1.0) continue;
    const double pos_err = std::hypot(e.x - at.x_m, e.y - at.y_m);
    pos_err_sq += pos_err * pos_err;
    pos_sigma_sq += e.sigma_pos * e.sigma_pos;
    speed_err_sq += (e.speed - at.speed_mps) * (e.speed - at.speed_mps);
    speed_sigma_sq += e.sigma_speed * e.sigma_speed;
    within_2sigma += pos_err <= 2 * e.sigma_pos;
    ++counted;
  }
  REQUIRE(n > 3000);
  REQUIRE(n_stroke > 2000);
  // The station is given within the lap, [0, lap) (the skater has gone round twice and more).
  std::size_t outside_lap = 0;
  for (const auto& e : run.out.fused) outside_lap += !(e.s >= 0 && e.s < track.lap_m());
  CHECK(outside_lap == 0);
  CHECK(run.out.fused.back().lap >= 2);
  const double pos_ratio = std::sqrt(pos_err_sq / pos_sigma_sq), speed_ratio = std::sqrt(speed_err_sq / speed_sigma_sq);
  const double share_2sigma = static_cast<double>(within_2sigma) / static_cast<double>(counted);
  INFO("velocity " << velocity_rms << " m/s, heading " << heading_rms << " rad, station " << station_rms
                   << " m, stroke rate " << stroke_rms << " Hz; position error / sigma " << pos_ratio
                   << ", within 2 sigma " << share_2sigma << ", speed error / sigma " << speed_ratio << " (" << counted
                   << " estimates)");
  // THEN the velocity points along the truth's path, the heading is the path's, the station
  // the truth's and the stroke rate the skater's (measured: 0.23 m/s, 0.008 rad, 0.69 m,
  // 0.015 Hz). The sigmas bound the errors: on this simulator they are about 4.5 times the
  // RMS error (0.22 and 0.24; conservative, every error within 2 sigma); the bounds fail a
  // sigma that claims more certainty than the errors allow, or one grown tenfold.
  CHECK(velocity_rms < 0.4);
  CHECK(heading_rms < 0.03);
  CHECK(station_rms < 1.0);
  CHECK(stroke_rms < 0.1);
  CHECK(pos_ratio > 0.1);
  CHECK(pos_ratio < 1.0);
  CHECK(share_2sigma > 0.95);
  CHECK(speed_ratio > 0.1);
  CHECK(speed_ratio < 1.0);
}
