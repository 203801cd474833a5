// rinknav-bench: what the estimator and the daemon achieve, measured, not asserted.
//   rinknav-bench accuracy [--quick] [--seeds N] [--duration S] [--only NAME]
//                          [--set SECTION.NAME=VALUE]... [--check POS_RMSE,POS_P95,SPEED_RMSE,DIST_PCT]
//   rinknav-bench load [--phones N] [--seconds S]
//   rinknav-bench holdout SESSION --config CONFIG [--loop NAME] [--json]   (clients/bench/holdout.cpp)
// accuracy: simulated sessions (rinknav_sim) through the daemon's hub in simulated time, the
// estimates taken as published (what the WebSocket shows), against the truth and against the
// loops-only live baseline (last passing extrapolated with the last segment's mean speed).
// A skater whose phone joins later is a skater without a phone until it streams: that part is
// its own row ("s2<*"), scored with the skaters without a phone; so is its distance until the
// phone's fused estimate begins (the whole session's is printed under the phone's row).
// Development aids (environment): RINKNAV_BENCH_TRACE prints each scored estimate against the
// truth, RINKNAV_BENCH_DEBUG the hub's metrics and the phones' hidden errors,
// RINKNAV_BENCH_PERFECT removes the phones' errors, RINKNAV_BENCH_SKATERS=s1,s2 keeps only those.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <fstream>
#include <map>
#include <string>
#include <type_traits>
#include <vector>

#include <spdlog/spdlog.h>
#include <nlohmann/json.hpp>

#include "clients/bench/holdout.hpp"
#include "clients/bench/load_daemon.hpp"
#include "clients/bench/stats.hpp"
#include "clients/calibrate/six_position.hpp"
#include "clients/sim/arena.hpp"
#include "clients/sim/hub_driver.hpp"
#include "config/config.hpp"
#include "protocol/messages.hpp"
#include "protocol/p3.hpp"
#include "server/core/hub.hpp"
#include "server/net/send_queue.hpp"

using namespace rinknav;

namespace {

const char* embedded_config = R"({
  "listen": {"http": "127.0.0.1:0", "imu_udp": "127.0.0.1:0", "bridge_tcp": "127.0.0.1:0"},
  "rink": {"name": "Sørmarka Arena", "straight_m": 110.43, "inner_radius_m": 26.0, "lane_width_m": 4.0},
  "loops": [
    {"name": "500m start", "s_m": 0.79, "decoder": "d1"}, {"name": "1000m finish", "s_m": 56.0, "decoder": "d2"},
    {"name": "500m finish", "s_m": 100.79, "decoder": "d3"}, {"name": "mid north curve", "s_m": 152.06, "decoder": "d4"},
    {"name": "1000m start", "s_m": 257.06, "decoder": "d5"}],
  "decoders": [
    {"id": "d1", "host": "127.0.0.1", "port": 15403, "decoder_id": 786641}, {"id": "d2", "host": "127.0.0.1", "port": 15404, "decoder_id": 786642},
    {"id": "d3", "host": "127.0.0.1", "port": 15405, "decoder_id": 786643}, {"id": "d4", "host": "127.0.0.1", "port": 15406, "decoder_id": 786644},
    {"id": "d5", "host": "127.0.0.1", "port": 15407, "decoder_id": 786645}],
  "skaters": [
    {"id": "s1", "name": "Ada", "transponder": 102758186, "imu_device": "ada-iphone"},
    {"id": "s2", "name": "Bjørn", "transponder": 102758187, "imu_device": "bjorn-iphone"},
    {"id": "s3", "name": "Cato", "transponder": 102758188, "imu_device": "cato-iphone"},
    {"id": "s4", "name": "Dina", "transponder": 102758189}],
  "record_dir": "/nonexistent"
})";

struct estimate_point {
  double t, x, y, speed, distance, s;
  std::string source;
};
struct passing_point {
  double t, deliver, s;
};

/// Collects what the hub publishes, as a dashboard would receive it.
struct capture final : core::outputs {
  std::map<std::string, std::vector<estimate_point>> estimates;
  std::map<std::string, std::vector<passing_point>> passings;
  std::map<std::string, double> loop_station;
  std::vector<std::pair<std::string, std::vector<std::uint8_t>>> requests;
  double now_s = 0;
  std::uint64_t unreadable = 0;  ///< published text that does not read back: a server bug
  void publish(core::message_kind kind, const std::string&, std::shared_ptr<const std::string> json) override {
    namespace msg = protocol::msg;
    if (kind == core::message_kind::estimate) {
      msg::estimate m;
      if (msg::parse(*json, m) != protocol::errc::ok) {
        ++unreadable;
        return;
      }
      estimates[m.skater].push_back({m.t, m.x, m.y, m.speed, m.distance_m, m.s, std::string(msg::source_name(m.src))});
    } else if (kind == core::message_kind::passing) {
      msg::passing m;
      if (msg::parse(*json, m) != protocol::errc::ok) {
        ++unreadable;
        return;
      }
      if (m.skater) passings[*m.skater].push_back({m.t, now_s, loop_station[m.loop]});
    }
  }
  void send_to(const std::string& source, std::vector<std::uint8_t> bytes) override {
    requests.emplace_back(source, std::move(bytes));
  }
};

struct errors {
  std::vector<double> pos, speed;
  double dist_pct = NAN;
  void add(double p, double s) {
    pos.push_back(p);
    speed.push_back(s);
  }
};

struct scenario_def {
  std::string name;
  std::vector<sim::skater_spec> skaters;
  std::vector<std::string> dead;
  double straight_m = 110.43, inner_radius_m = 26.0;
  /// The phones were calibrated before the session (rinknav-calibrate's six positions, from
  /// the simulated phone's own recording), as the study did before pushing its box.
  bool calibrated_phones = false;
};

std::vector<scenario_def> scenarios() {
  using sim::mounting;
  using sim::pattern;
  return {
      {"training",
       {{"s1", pattern::training, mounting::back_pouch, 12.4, 1.45, 3, 0.2, true, 0},
        {"s2", pattern::training, mounting::armband, 11.6, 1.7, 4, 0.2, true, 0},
        {"s4", pattern::training, mounting::back_pouch, 12.0, 1.5, 5, 0.2, false, 0}},
       {}},
      {"race",
       {{"s1", pattern::race, mounting::back_pouch, 14.0, 1.35, 3, 0.2, true, 0},
        {"s2", pattern::race, mounting::armband, 13.4, 1.4, 3.5, 0.2, true, 0}},
       {}},
      {"box (the study)",
       {{"s3", pattern::box, mounting::box_flat, 5.0, 1.0, 3, 0.2, true, 0}},
       {},
       110.43,
       26.0,
       true},
      {"box uncalibrated", {{"s3", pattern::box, mounting::box_flat, 5.0, 1.0, 3, 0.2, true, 0}}, {}},
      {"phone joins moving",
       {{"s1", pattern::training, mounting::back_pouch, 12.6, 1.5, 3, 0.2, true, 45},
        {"s2", pattern::race, mounting::armband, 13.2, 1.4, 3, 0.2, true, 30}},
       {}},
      {"dead loops d3 d4",
       {{"s1", pattern::training, mounting::armband, 12.2, 1.6, 3, 0.2, true, 0},
        {"s2", pattern::race, mounting::back_pouch, 13.6, 1.4, 4, 0.2, true, 0},
        {"s4", pattern::training, mounting::back_pouch, 12.0, 1.5, 5, 0.2, false, 0}},
       {"d3", "d4"}},
      {"ISU rink r=25 m",
       {{"s1", pattern::race, mounting::back_pouch, 13.8, 1.4, 3, 0.2, true, 0},
        {"s2", pattern::training, mounting::armband, 12.0, 1.6, 3, 0.2, true, 0}},
       {},
       111.945,
       25.0},
  };
}

struct row {
  std::string scenario, skater;
  bool phone;
  errors fused, base;
  double session_dist_pct = NAN;  ///< a joining phone: the whole session's, the loops' part before it too
};

double interp_truth(const std::vector<sim::truth_sample>& tr, double t_s, std::int64_t start_us,
                    sim::truth_sample& out) {
  const double idx = (t_s * 1e6 - static_cast<double>(start_us)) / 1e4 - 3;  // truth at 10 ms steps from start + 30 ms
  if (idx < 0 || idx + 1 >= static_cast<double>(tr.size())) return -1;
  const auto i = static_cast<std::size_t>(idx);
  const double f = idx - static_cast<double>(i);
  out = tr[i];
  out.x_m += f * (tr[i + 1].x_m - tr[i].x_m);
  out.y_m += f * (tr[i + 1].y_m - tr[i].y_m);
  out.speed_mps += f * (tr[i + 1].speed_mps - tr[i].speed_mps);
  out.path_m += f * (tr[i + 1].path_m - tr[i].path_m);
  return f;
}

std::vector<row> run_one(const scenario_def& def, std::uint64_t seed, double duration_s, const fusion::params& tuning) {
  std::string err;
  auto cfg = config::parse(embedded_config, err);
  if (!cfg) {
    std::fprintf(stderr, "rinknav-bench: %s\n", err.c_str());
    std::exit(2);
  }
  cfg->fusion = tuning;
  cfg->rink.straight_m = def.straight_m;
  cfg->rink.inner_radius_m = def.inner_radius_m;
  if (def.inner_radius_m != 26.0 || def.straight_m != 110.43) {  // loops at the same fractions of the lap
    const double old_lap = config::lap_length_m(config::rink_config{"", 110.43, 26.0, 4.0});
    for (auto& l : cfg->loops) l.s_m *= config::lap_length_m(cfg->rink) / old_lap;
  }
  for (const auto& spec : def.skaters)  // the rink says what carries each phone
    for (auto& c : cfg->skaters)
      if (c.id == spec.id) c.carrier = spec.kind == sim::pattern::box ? config::carrier::box : config::carrier::skater;
  sim::scenario sc;
  sc.seed = seed;
  sc.duration_s = duration_s;
  sc.skaters = def.skaters;
  if (const char* keep = std::getenv("RINKNAV_BENCH_SKATERS"))  // development: one skater's trace
    std::erase_if(sc.skaters,
                  [&](const sim::skater_spec& k) { return std::string(keep).find(k.id) == std::string::npos; });
  sc.dead_decoders = def.dead;
  sc.perfect_phones = std::getenv("RINKNAV_BENCH_PERFECT") != nullptr;
  const std::int64_t start_us = 1'765'650'000'000'000 + static_cast<std::int64_t>(seed) * 1'000'000'000;
  sim::arena arena(*cfg, sc, start_us);
  if (def.calibrated_phones)
    for (const auto& spec : sc.skaters) {
      if (!spec.phone) continue;
      std::size_t skipped = 0;
      const auto samples = calibrate::read_sensorlog(arena.calibration_recording(arena.skater_index(spec.id)), skipped);
      const auto cal = calibrate::six_position(calibrate::still_phases(samples), err);
      if (!cal) {
        std::fprintf(stderr, "rinknav-bench: calibrating %s: %s\n", spec.id.c_str(), err.c_str());
        std::exit(2);
      }
      for (auto& c : cfg->skaters)
        if (c.id == spec.id) c.calibration = cal;
    }
  capture out;
  for (const auto& l : cfg->loops) out.loop_station[l.name] = l.s_m;
  core::hub hub(*cfg, out, nullptr, true);
  const fusion::track track(cfg->rink);
  sim::hub_driver driver(hub, arena, *cfg, start_us, &out.requests);

  std::vector<sim::truth_sample> truth;
  std::map<std::string, std::vector<passing_point>> delivered;  // for the baseline
  const std::int64_t end_us = start_us + static_cast<std::int64_t>(duration_s * 1e6);
  std::map<std::string, std::vector<std::pair<double, estimate_point>>> shown;  // (grid time, latest estimate)
  for (std::int64_t t = start_us; t <= end_us; t += 10'000) {
    out.now_s = static_cast<double>(t) / 1e6;
    driver.step(t, &truth);
    if ((t - start_us) % 100'000 == 0) {  // what a dashboard shows, sampled at 10 Hz
      for (auto& [id, v] : out.estimates)
        if (!v.empty()) shown[id].emplace_back(static_cast<double>(t) / 1e6, v.back());
      for (auto& [id, v] : out.passings) delivered[id] = v;
    }
  }

  if (std::getenv("RINKNAV_BENCH_DEBUG")) {
    std::fprintf(stderr, "%s\n", hub.metrics_text().c_str());
    for (std::size_t i = 0; i < def.skaters.size(); ++i)
      std::fprintf(stderr, "%s: %s\n", def.skaters[i].id.c_str(), arena.describe_phone(i).c_str());
  }
  std::vector<row> rows;
  for (const auto& spec : sc.skaters) {
    const std::size_t si = arena.skater_index(spec.id);
    std::vector<sim::truth_sample> tr;
    for (const auto& ts : truth)
      if (ts.skater == si) tr.push_back(ts);
    row r{def.name, spec.id, spec.phone, {}, {}, NAN};
    // A phone that joins later: until it streams, this is a skater without a phone (scored
    // with them, against the same baseline); the phone's figures start when it streams.
    row before{def.name, spec.id + "<", false, {}, {}, NAN};
    const double phone_from_s = static_cast<double>(start_us) / 1e6 + (spec.phone ? spec.phone_join_s : 0.0);
    const auto& ps = out.passings[spec.id];
    if (ps.empty()) continue;
    const double first_passing_t = ps.front().t;
    // Baseline: last delivered passing extrapolated with the previous segment's mean speed.
    // Both are scored at the grid times where the baseline exists (after two passings).
    std::map<long, std::pair<double, double>> base_at;  // grid index → (pos error, speed error)
    for (double T = first_passing_t; T < static_cast<double>(end_us) / 1e6; T += 0.1) {
      const passing_point* last = nullptr;
      const passing_point* prev = nullptr;
      for (const auto& p : ps) {
        if (p.deliver > T) continue;
        if (!last || p.t > last->t) {
          prev = last;
          last = &p;
        }
      }
      if (!last || !prev) continue;
      double ds = track.wrap(last->s - prev->s);
      if (ds < 1) ds += track.lap_m();
      const double v = ds / (last->t - prev->t);
      sim::truth_sample at;
      if (interp_truth(tr, T, start_us, at) < 0 || at.speed_mps < 1.0) continue;
      const auto pt = track.at(last->s + v * (T - last->t));
      base_at[std::lround(T * 10)] = {std::hypot(pt.x_m - at.x_m, pt.y_m - at.y_m), v - at.speed_mps};
    }
    // Fused (what rinknavd shows): each grid time's latest estimate against the truth at its time.
    for (const auto& [grid_t, e] : shown[spec.id]) {
      const auto b = base_at.find(std::lround(grid_t * 10));
      if (b == base_at.end()) continue;
      sim::truth_sample at;
      if (interp_truth(tr, e.t, start_us, at) < 0 || at.speed_mps < 1.0) continue;
      row& scored = grid_t < phone_from_s ? before : r;
      scored.fused.add(std::hypot(e.x - at.x_m, e.y - at.y_m), e.speed - at.speed_mps);
      scored.base.add(b->second.first, b->second.second);
      if (std::getenv("RINKNAV_BENCH_TRACE")) {
        const auto on_line = track.at(e.s);  // the estimate's lateral: its distance from the line at its station
        const double l_est = std::hypot(e.x - on_line.x_m, e.y - on_line.y_m);
        std::fprintf(stderr, "%s %.3f s=%.2f l=%.2f ds=%.2f l_est=%.2f v=%.2f/%.2f err=%.2f %s\n", spec.id.c_str(),
                     e.t - start_us / 1e6, track.wrap(at.station_m), at.lateral_m,
                     track.circular_diff(e.s, track.wrap(at.station_m)), l_est, e.speed, at.speed_mps,
                     std::hypot(e.x - at.x_m, e.y - at.y_m), e.source.c_str());
      }
    }
    // Distance: the last estimate within the truth against the path travelled since the first
    // passing. A phone that joins: from its first fused estimate on, and the distance before
    // it (the loops', which know no lane) goes to the row of the skater without a phone. Her
    // fused part is counted from 10 s after that: the distance shown takes the handover's
    // correction (what the loops had wrong) over its first seconds (output.distance_catch_up_s,
    // 2 s: 0.7 % of it is left after 10 s).
    const estimate_point* fused_from = nullptr;
    const estimate_point* fused_settled = nullptr;
    constexpr double handover_settle_s = 10.0;
    if (spec.phone && spec.phone_join_s > 0)
      for (const auto& [grid_t, e] : shown[spec.id]) {
        if (!fused_from && grid_t >= phone_from_s && e.source != "loops") fused_from = &e;
        if (fused_from && e.t >= fused_from->t + handover_settle_s) {
          fused_settled = &e;
          break;
        }
      }
    const auto dist_pct = [](double estimated_m, double true_m) { return 100.0 * (estimated_m - true_m) / true_m; };
    for (auto it = shown[spec.id].rbegin(); it != shown[spec.id].rend(); ++it) {
      sim::truth_sample a0, a1, a_from;
      if (interp_truth(tr, it->second.t, start_us, a1) < 0) continue;
      if (interp_truth(tr, first_passing_t, start_us, a0) < 0) break;
      // (A session that ends within those 10 s: from the handover itself.)
      const estimate_point* counted_from = fused_settled ? fused_settled : fused_from;
      sim::truth_sample a_counted;
      if (fused_from && interp_truth(tr, fused_from->t, start_us, a_from) >= 0 &&
          interp_truth(tr, counted_from->t, start_us, a_counted) >= 0) {
        before.fused.dist_pct = dist_pct(fused_from->distance, a_from.path_m - a0.path_m);
        r.fused.dist_pct = dist_pct(it->second.distance - counted_from->distance, a1.path_m - a_counted.path_m);
        r.session_dist_pct = dist_pct(it->second.distance, a1.path_m - a0.path_m);
      } else {
        r.fused.dist_pct = dist_pct(it->second.distance, a1.path_m - a0.path_m);
      }
      break;
    }
    if (!before.fused.pos.empty()) rows.push_back(std::move(before));
    rows.push_back(std::move(r));
  }
  if (out.unreadable > 0) {  // the figures would be from part of what a dashboard sees
    std::fprintf(stderr, "rinknav-bench: %llu published messages do not read back\n",
                 static_cast<unsigned long long>(out.unreadable));
    std::exit(1);
  }
  return rows;
}

/// "SECTION.NAME=VALUE" into the estimator's parameters (the config's `fusion` names); an
/// error message if it is not one of them or out of its range.
std::optional<std::string> set_param(fusion::params& p, const std::string& arg) {
  const auto eq = arg.find('=');
  if (eq == std::string::npos) return "expected SECTION.NAME=VALUE";
  const std::string name = arg.substr(0, eq);
  char* end = nullptr;
  const double v = std::strtod(arg.c_str() + eq + 1, &end);
  if (end == arg.c_str() + eq + 1 || *end != '\0') return "not a number";
  std::optional<std::string> error = "no such parameter (see server/fusion/params.hpp)";
  fusion::visit_params(p, [&](const char* section, const char* key, auto& value, auto min, auto max) {
    if (name != std::string(section) + "." + key) return;
    if (!(v >= static_cast<double>(min) && v <= static_cast<double>(max))) {
      error = "out of its range";
      return;
    }
    value = static_cast<std::remove_reference_t<decltype(value)>>(v);
    error.reset();
  });
  return error;
}

/// The headline figures over a family of runs: the skaters with a phone (boxes apart), their
/// loops-only baseline, the pushed boxes per scenario, the skaters without a phone.
struct family {
  struct box_summary {
    errors fused;
    double worst_dist = 0;
  };
  errors fused, base, nophone_fused, nophone_base;
  double worst_dist = 0, worst_session_dist = 0;
  std::map<std::string, box_summary> boxes;  // per box scenario: calibrated as the study's, and not

  void add(const row& r) {
    const bool box = r.phone && r.scenario.rfind("box", 0) == 0;
    auto& dst_f = box ? boxes[r.scenario].fused : r.phone ? fused : nophone_fused;
    dst_f.pos.insert(dst_f.pos.end(), r.fused.pos.begin(), r.fused.pos.end());
    dst_f.speed.insert(dst_f.speed.end(), r.fused.speed.begin(), r.fused.speed.end());
    if (box && std::isfinite(r.fused.dist_pct))
      boxes[r.scenario].worst_dist = std::max(boxes[r.scenario].worst_dist, std::abs(r.fused.dist_pct));
    if (box) return;
    auto& dst_b = r.phone ? base : nophone_base;
    dst_b.pos.insert(dst_b.pos.end(), r.base.pos.begin(), r.base.pos.end());
    dst_b.speed.insert(dst_b.speed.end(), r.base.speed.begin(), r.base.speed.end());
    if (r.phone && std::isfinite(r.fused.dist_pct)) worst_dist = std::max(worst_dist, std::abs(r.fused.dist_pct));
    if (std::isfinite(r.session_dist_pct))
      worst_session_dist = std::max(worst_session_dist, std::abs(r.session_dist_pct));
  }
  /// The boxes' position RMSE, all box scenarios together.
  double box_pos_rmse() const {
    std::vector<double> pos;
    for (const auto& [name, b] : boxes) pos.insert(pos.end(), b.fused.pos.begin(), b.fused.pos.end());
    return bench::rmse(pos);
  }
};

int accuracy(int argc, char** argv) {
  bool quick = false;
  int seeds = 3, first_seed = 1;
  double duration_s = 240;
  std::string only;
  std::optional<std::array<double, 4>> check;
  fusion::params tuning;
  for (int i = 2; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--quick") {
      quick = true;
      seeds = 1;
      duration_s = 150;
    } else if (a == "--seeds" && i + 1 < argc) {
      seeds = std::atoi(argv[++i]);
    } else if (a == "--duration" && i + 1 < argc) {
      duration_s = std::atof(argv[++i]);
    } else if (a == "--seed" && i + 1 < argc) {  // one seed only (to look at one run)
      first_seed = std::atoi(argv[++i]);
      seeds = first_seed;
    } else if (a == "--only" && i + 1 < argc) {
      only = argv[++i];
    } else if (a == "--set" && i + 1 < argc) {
      if (const auto e = set_param(tuning, argv[++i])) {
        std::fprintf(stderr, "rinknav-bench: --set %s: %s\n", argv[i], e->c_str());
        return 2;
      }
    } else if (a == "--check" && i + 1 < argc) {
      std::array<double, 4> c{};
      if (std::sscanf(argv[++i], "%lf,%lf,%lf,%lf", &c[0], &c[1], &c[2], &c[3]) != 4) {
        std::fprintf(stderr, "rinknav-bench: --check wants POS_RMSE,POS_P95,SPEED_RMSE,DIST_PCT\n");
        return 2;
      }
      check = c;
    } else {
      std::fprintf(stderr, "rinknav-bench accuracy: unknown argument %s\n", a.c_str());
      return 2;
    }
  }
  spdlog::set_level(spdlog::level::err);
  std::printf("%-20s %-4s %-5s | %8s %8s %9s %8s | %8s %8s %9s | %6s %6s\n", "scenario", "seed", "who", "pos_rmse",
              "pos_p95", "spd_rmse", "dist_%", "base_pos", "base_p95", "base_spd", "x_pos", "x_spd");
  family fam;
  int failures = 0;
  for (const auto& def : scenarios()) {
    if (!only.empty() && def.name.find(only) == std::string::npos) continue;
    for (int seed = first_seed; seed <= seeds; ++seed) {
      for (auto& r : run_one(def, static_cast<std::uint64_t>(seed) + (quick ? 100 : 0), duration_s, tuning)) {
        const double pr = bench::rmse(r.fused.pos), pp = bench::p95(r.fused.pos), sr = bench::rmse(r.fused.speed);
        const double bpr = bench::rmse(r.base.pos), bpp = bench::p95(r.base.pos), bsr = bench::rmse(r.base.speed);
        std::printf("%-20s %-4d %-5s | %8.2f %8.2f %9.3f %8.2f | %8.2f %8.2f %9.3f | %6.1f %6.1f\n", r.scenario.c_str(),
                    seed, (r.skater + (r.phone ? "" : "*")).c_str(), pr, pp, sr, r.fused.dist_pct, bpr, bpp, bsr,
                    bpr / pr, bsr / sr);
        fam.add(r);
        if (std::isfinite(r.session_dist_pct)) {
          std::printf("%-20s %-4d %-5s   whole session, the loops before the phone too: distance %.2f %%\n",
                      r.scenario.c_str(), seed, r.skater.c_str(), r.session_dist_pct);
        }
      }
    }
  }
  const double pr = bench::rmse(fam.fused.pos), pp = bench::p95(fam.fused.pos), sr = bench::rmse(fam.fused.speed);
  const double bpr = bench::rmse(fam.base.pos), bsr = bench::rmse(fam.base.speed);
  const double worst_dist = fam.worst_dist;
  std::printf(
      "\nskaters with a phone (box apart): pos RMSE %.2f m, p95 %.2f m, speed RMSE %.3f m/s, worst distance error %.2f "
      "%%\n",
      pr, pp, sr, worst_dist);
  std::printf(
      "loops-only baseline, same skaters: pos RMSE %.2f m, speed RMSE %.3f m/s  =>  %.1fx (pos), %.1fx (speed)\n", bpr,
      bsr, bpr / pr, bsr / sr);
  if (fam.worst_session_dist > 0)
    std::printf("a phone that joins, its whole session with the loops' part before it: worst distance error %.2f %%\n",
                fam.worst_session_dist);
  for (const auto& [name, b] : fam.boxes)
    std::printf("pushed %s: pos RMSE %.2f m, speed RMSE %.3f m/s, worst distance error %.2f %%\n", name.c_str(),
                bench::rmse(b.fused.pos), bench::rmse(b.fused.speed), b.worst_dist);
  if (!fam.nophone_fused.pos.empty())
    std::printf("without phone: pos RMSE %.2f m (baseline %.2f), speed RMSE %.3f m/s (baseline %.3f)\n",
                bench::rmse(fam.nophone_fused.pos), bench::rmse(fam.nophone_base.pos),
                bench::rmse(fam.nophone_fused.speed), bench::rmse(fam.nophone_base.speed));
  if (check) {
    auto fail = [&](bool bad, const char* what, double v, double limit) {
      if (bad) {
        std::printf("CHECK FAILED: %s %.3f > %.3f\n", what, v, limit);
        ++failures;
      }
    };
    fail(!(pr <= (*check)[0]), "pos RMSE", pr, (*check)[0]);
    fail(!(pp <= (*check)[1]), "pos p95", pp, (*check)[1]);
    fail(!(sr <= (*check)[2]), "speed RMSE", sr, (*check)[2]);
    fail(!(worst_dist <= (*check)[3]), "distance %", worst_dist, (*check)[3]);
    fail(!(bpr / pr >= 1.5), "position gain over the baseline (x) below", bpr / pr, 1.5);
    if (failures == 0) std::printf("checks passed\n");
  }
  return failures ? 1 : 0;
}

/// Each parameter of `base` whose name starts with `prefix`, at x0.5 and x2 of its value there:
/// one line, its name and value, and `figures` of either setting ("(outside its range)" for a
/// setting out of it or a 0, a switch).
template <class Figures>
void each_at_half_and_twice(const fusion::params& base, const std::string& prefix, const Figures& figures) {
  fusion::visit_params(base, [&](const char* section, const char* key, const auto& value, auto min, auto max) {
    const std::string name = std::string(section) + "." + key;
    if (name.rfind(prefix, 0) != 0) return;
    std::string cells[2];
    const double factors[2] = {0.5, 2.0};
    for (int k = 0; k < 2; ++k) {
      const double v = static_cast<double>(value) * factors[k];
      if (value == 0 || !(v >= static_cast<double>(min) && v <= static_cast<double>(max))) {
        cells[k] = "(outside its range)";
        continue;
      }
      fusion::params p = base;
      fusion::visit_params(p, [&](const char* s2, const char* k2, auto& value2, auto, auto) {
        if (name == std::string(s2) + "." + k2) value2 = static_cast<std::remove_reference_t<decltype(value2)>>(v);
      });
      cells[k] = figures(p);
    }
    std::printf("%-48s %14g | %-34s | %-34s\n", name.c_str(), static_cast<double>(value), cells[0].c_str(),
                cells[1].c_str());
    std::fflush(stdout);
  });
}

/// sensitivity --holdout: each phone's holdout RMSE on the recordings, summed, at each setting.
int holdout_sensitivity(const std::vector<std::pair<std::string, std::string>>& paths, const std::string& prefix) {
  spdlog::set_level(spdlog::level::off);
  std::vector<bench::holdout_session> sessions;
  for (const auto& [session, config_path] : paths) {
    std::string err;
    auto s = bench::load_holdout_session(session, config_path, err);
    if (!s) {
      std::fprintf(stderr, "rinknav-bench: %s\n", err.c_str());
      return 2;
    }
    sessions.push_back(std::move(*s));
  }
  // Every setting is varied from the first config's tuning; the others take the same.
  const fusion::params base = sessions.front().cfg.fusion;
  const auto figures = [&](const fusion::params& tuning) {
    double sum_m = 0;
    std::string cells;
    char cell[48];
    for (const auto& s : sessions) {
      config::config cfg = s.cfg;
      cfg.fusion = tuning;
      for (const auto& r : bench::holdout_of_phones(cfg, s.events)) {
        sum_m += r.rmse_m;
        std::snprintf(cell, sizeof cell, " %s %.2f", r.skater.c_str(), r.rmse_m);
        cells += cell;
      }
    }
    std::snprintf(cell, sizeof cell, "%6.2f |", sum_m);
    return std::string(cell) + cells;
  };
  std::printf("%-48s %14s | %-34s | %-34s\n", "parameter", "default", "x0.5: sum m | each phone's RMSE m",
              "x2: sum m | each phone's RMSE m");
  std::printf("%-48s %14s | %-34s |\n", "(all at their defaults)", "", figures(base).c_str());
  each_at_half_and_twice(base, prefix, figures);
  return 0;
}

/// The headline figures with each parameter of the estimator (#7) at x0.5 and x2: a filter
/// that only works at one setting of a constant is tuned to a simulator. 0 stays 0 (a switch).
/// With --holdout SESSION --config CONFIG (repeatable) the figures are instead each phone's
/// holdout RMSE on those recordings (every live loop withheld in turn) and their sum: the
/// parameters judged on sessions we did not generate, the config's own `fusion` section the
/// setting varied from.
int sensitivity(int argc, char** argv) {
  int seeds = 1;
  double duration_s = 150;
  std::string prefix, only;
  std::vector<std::pair<std::string, std::string>> holdout_paths;  // session, config
  for (int i = 2; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--seeds" && i + 1 < argc) {
      seeds = std::atoi(argv[++i]);
    } else if (a == "--duration" && i + 1 < argc) {
      duration_s = std::atof(argv[++i]);
    } else if (a == "--params" && i + 1 < argc) {
      prefix = argv[++i];
    } else if (a == "--only" && i + 1 < argc) {
      only = argv[++i];
    } else if (a == "--holdout") {
      if (!(i + 3 < argc && std::string(argv[i + 2]) == "--config")) {
        std::fprintf(stderr, "rinknav-bench sensitivity: --holdout SESSION needs --config CONFIG after it\n");
        return 2;
      }
      holdout_paths.emplace_back(argv[i + 1], argv[i + 3]);
      i += 3;
    } else {
      std::fprintf(stderr, "rinknav-bench sensitivity: unknown argument %s\n", a.c_str());
      return 2;
    }
  }
  if (!holdout_paths.empty()) return holdout_sensitivity(holdout_paths, prefix);
  spdlog::set_level(spdlog::level::err);
  const auto headline = [&](const fusion::params& tuning) {
    family fam;
    for (const auto& def : scenarios()) {
      if (!only.empty() && def.name.find(only) == std::string::npos) continue;
      for (int seed = 1; seed <= seeds; ++seed)
        for (const auto& r : run_one(def, static_cast<std::uint64_t>(seed), duration_s, tuning)) fam.add(r);
    }
    char line[160];
    std::snprintf(line, sizeof line, "%6.2f %6.2f %6.3f %6.2f %6.2f", bench::rmse(fam.fused.pos),
                  bench::p95(fam.fused.pos), bench::rmse(fam.fused.speed), fam.worst_dist, fam.box_pos_rmse());
    return std::string(line);
  };
  std::printf("%-48s %14s | %-34s | %-34s\n", "parameter", "default", "x0.5: pos p95 speed dist% box",
              "x2: pos p95 speed dist% box");
  std::printf("%-48s %14s | %-34s |\n", "(all at their defaults)", "", headline(fusion::params{}).c_str());
  each_at_half_and_twice(fusion::params{}, prefix, headline);
  return 0;
}

/// Fans messages out to N subscriber queues as the WebSocket layer does for dashboards taking
/// frames (one shared string, a pointer per subscriber, net::send_queue): events held for the
/// next frame, 25 Hz frames, no single estimates.
struct fan_out final : core::outputs {
  explicit fan_out(std::size_t n) {
    for (std::size_t i = 0; i < n; ++i) queues.emplace_back(256, 4096, 4);
  }
  std::vector<net::send_queue> queues;
  std::uint64_t messages = 0;
  void publish(core::message_kind, const std::string&, std::shared_ptr<const std::string> json) override {
    ++messages;
    for (auto& q : queues) q.hold_event(json);
  }
  bool wants_estimate(const std::string&, std::int64_t) override { return false; }
  bool wants_frames() override { return true; }
  void publish_frame(const core::estimates_frame& f) override {
    ++messages;
    for (auto& q : queues) {
      q.push_frame(f.json);
      while (!q.empty()) q.pop();  // the writer drains them
    }
  }
  void send_to(const std::string&, std::vector<std::uint8_t>) override {}
};

int load(int argc, char** argv) {
  int phones = 500, subscribers = 50, repeats = 3;
  double seconds = 10;
  for (int i = 2; i + 1 < argc; i += 2) {
    const std::string a = argv[i];
    if (a == "--phones")
      phones = std::atoi(argv[i + 1]);
    else if (a == "--subscribers")
      subscribers = std::atoi(argv[i + 1]);
    else if (a == "--seconds")
      seconds = std::atof(argv[i + 1]);
    else if (a == "--repeat")
      repeats = std::max(1, std::atoi(argv[i + 1]));
    else {
      std::fprintf(stderr, "rinknav-bench load: unknown argument %s\n", a.c_str());
      return 2;
    }
  }
  // A config with one skater per phone on the Sørmarka rink.
  auto cfg_json = nlohmann::json::parse(embedded_config);
  cfg_json["skaters"] = nlohmann::json::array();
  for (int i = 0; i < phones; ++i)
    cfg_json["skaters"].push_back({{"id", "k" + std::to_string(i)},
                                   {"name", "Skater " + std::to_string(i)},
                                   {"transponder", 1000 + i},
                                   {"imu_device", "phone-" + std::to_string(i)}});
  std::string err;
  auto cfg = config::parse(cfg_json.dump(), err);
  if (!cfg) {
    std::fprintf(stderr, "rinknav-bench: %s\n", err.c_str());
    return 2;
  }
  spdlog::set_level(spdlog::level::err);
  fan_out out(static_cast<std::size_t>(subscribers));
  core::hub hub(*cfg, out, nullptr, true);
  // The arena's skaters (physics, phones, decoders) on the same rink: 15 s to start and
  // bring every pipeline's EKF up, untimed; then the next `seconds` are generated first and
  // only the daemon's work on them is timed.
  sim::scenario sc;
  sc.seed = 42;
  sc.duration_s = 1e6;
  for (int i = 0; i < phones; ++i)
    sc.skaters.push_back({"k" + std::to_string(i), sim::pattern::training,
                          i % 2 ? sim::mounting::armband : sim::mounting::back_pouch, 11.0 + (i % 7) * 0.4,
                          1.4 + (i % 5) * 0.1, 1.0 + (i % 10) * 0.3, 0.2, true, 0});
  const std::int64_t start_us = 1'765'650'000'000'000;
  sim::arena arena(*cfg, sc, start_us);
  for (const auto& d : cfg->decoders) hub.on_tcp_open(start_us, "decoder:" + d.id);
  std::vector<std::string> sources(static_cast<std::size_t>(phones));
  for (int i = 0; i < phones; ++i)
    sources[i] = "udp:10.0." + std::to_string(i / 250) + "." + std::to_string(i % 250 + 1) + ":50000";
  std::vector<sim::event> events;
  auto feed = [&](const std::vector<sim::event>& evs) {
    for (const auto& e : evs) {
      if (e.type == sim::event::kind::udp)
        hub.on_udp(e.deliver_us, sources[e.index], e.bytes);
      else
        hub.on_tcp_data(e.deliver_us, "decoder:" + cfg->decoders[e.index].id, e.bytes);
    }
  };
  for (std::int64_t t = start_us; t < start_us + 15'000'000; t += 10'000) {
    events.clear();
    arena.run_until(t, events, nullptr);
    feed(events);
    hub.advance_to(t);
  }
  // Three timed runs on the session's next `seconds` each: their spread says whether two
  // builds can be compared on this machine today; the CPU time stolen by the hypervisor
  // (/proc/stat) says why when they cannot.
  const auto steal_ticks = [] {
    std::ifstream stat("/proc/stat");
    std::string cpu;
    std::uint64_t v[8] = {};
    stat >> cpu >> v[0] >> v[1] >> v[2] >> v[3] >> v[4] >> v[5] >> v[6] >> v[7];
    return std::pair<std::uint64_t, std::uint64_t>{v[7], v[0] + v[1] + v[2] + v[3] + v[4] + v[5] + v[6] + v[7]};
  };
  std::printf(
      "load: %d phones x 100 Hz, %.0f s of session time a run, %d subscribers taking 25 Hz frames, one "
      "thread\n",
      phones, seconds, subscribers);
  std::vector<double> us_each;
  std::int64_t from_us = start_us + 15'000'000;
  for (int run = 0; run < repeats; ++run) {
    std::vector<std::pair<std::int64_t, std::vector<sim::event>>> batches;
    for (std::int64_t t = from_us; t < from_us + static_cast<std::int64_t>(seconds * 1e6); t += 10'000) {
      batches.emplace_back(t, std::vector<sim::event>{});
      arena.run_until(t, batches.back().second, nullptr);
    }
    from_us += static_cast<std::int64_t>(seconds * 1e6);
    std::uint64_t sent = 0;
    const std::uint64_t messages_before = out.messages;
    const auto [steal0, total0] = steal_ticks();
    const auto cpu0 = std::clock();
    for (const auto& [t, evs] : batches) {
      feed(evs);
      hub.advance_to(t);
      for (const auto& e : evs) sent += e.type == sim::event::kind::udp;
    }
    const double cpu_s = static_cast<double>(std::clock() - cpu0) / CLOCKS_PER_SEC;
    const auto [steal1, total1] = steal_ticks();
    us_each.push_back(1e6 * cpu_s / static_cast<double>(sent));
    std::printf(
        "  run %d: %llu datagrams in %.2f s CPU, %.2f us each (%.0f %% of one core at 50 000/s); %llu messages; "
        "%.1f %% of the machine's CPU time stolen by the hypervisor meanwhile\n",
        run + 1, static_cast<unsigned long long>(sent), cpu_s, us_each.back(), 5e4 * us_each.back() / 1e4,
        static_cast<unsigned long long>(out.messages - messages_before),
        100.0 * static_cast<double>(steal1 - steal0) / std::max<double>(1, static_cast<double>(total1 - total0)));
  }
  const auto [lo, hi] = std::minmax_element(us_each.begin(), us_each.end());
  std::printf("  spread %.0f %% (max/min - 1): %s\n", 100.0 * (*hi / *lo - 1),
              *hi / *lo - 1 <= 0.10
                  ? "runs agree within 10 %, builds can be compared"
                  : "over 10 %: this machine is noisy now, compare builds run in turn (scripts/bench-compare)");
  std::printf(
      "  (in process: parsing, routing, clock alignment, the EKF, the frames, fan-out; not the sockets, not "
      "the recording)\n");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  const std::string mode = argc > 1 ? argv[1] : "";
  if (mode == "accuracy") return accuracy(argc, argv);
  if (mode == "load") {
    for (int i = 2; i < argc; ++i)
      if (std::string(argv[i]) == "--daemon") return bench::load_daemon(argc, argv, embedded_config);
    return load(argc, argv);
  }
  if (mode == "holdout") return bench::holdout(argc, argv);
  if (mode == "sensitivity") return sensitivity(argc, argv);
  std::fprintf(
      stderr,
      "usage: rinknav-bench accuracy [--quick] [--seeds N] [--duration S] [--only NAME] [--set S.NAME=V]... "
      "[--check A,B,C,D]\n"
      "       rinknav-bench load [--phones N] [--seconds S]\n"
      "       rinknav-bench holdout SESSION --config CONFIG [--loop NAME] [--json] [--metrics] [--trace OUT.csv]\n"
      "       rinknav-bench sensitivity [--params SECTION.PREFIX] [--seeds N] [--duration S] [--only NAME]\n"
      "                                 [--holdout SESSION --config CONFIG]...\n");
  return 2;
}
