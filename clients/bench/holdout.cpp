// rinknav-bench holdout: the truth-free check a rink can run on its own sessions. A recording
// is replayed through the hub with one loop's passings withheld from the estimators (each
// loop in turn, or the one named); at every withheld passing, what the dashboard showed at
// that moment (the skater's latest estimate, carried at its speed to the crossing) is
// compared with the loop: the along-track error (station, mod lap) and the crossing-time
// error. The same for the loops-only estimate under the same withholding (the config with
// the phones taken off). From the replay without withholding it also reports what the loops
// show to be wrong without a truth: jumps of the distance, time not fused while the loops
// see the skater move, and false stops (shown speed under 30 % of the loops' segment speed).
// A phone that came on after a skater's first passings is also scored from its first sample on
// (the status's first_seen): before it she was a skater without a phone.
#include "clients/bench/holdout.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <spdlog/spdlog.h>
#include <nlohmann/json.hpp>

#include "clients/bench/stats.hpp"
#include "config/config.hpp"
#include "protocol/messages.hpp"
#include "server/core/hub.hpp"
#include "server/core/recorder.hpp"
#include "server/fusion/track.hpp"

namespace rinknav::bench {

namespace {

namespace msg = protocol::msg;

/// What a dashboard subscribed to everything would have received.
struct replay_capture final : core::outputs {
  std::map<std::string, std::vector<msg::estimate>> estimates;  ///< per skater, in publishing order
  std::vector<msg::passing> passings;
  std::map<std::string, double> phone_since;  ///< per skater, her phone's first sample (status, server UTC s)
  std::string metrics;                        ///< the hub's /metrics after the replay
  void publish(core::message_kind kind, const std::string&, std::shared_ptr<const std::string> json) override {
    if (kind == core::message_kind::estimate) {
      msg::estimate e;
      if (msg::parse(*json, e) == protocol::errc::ok) estimates[e.skater].push_back(std::move(e));
    } else if (kind == core::message_kind::passing) {
      msg::passing p;
      if (msg::parse(*json, p) == protocol::errc::ok && p.skater) passings.push_back(std::move(p));
    } else if (kind == core::message_kind::status) {
      msg::status st;
      if (msg::parse(*json, st) != protocol::errc::ok) return;
      for (const auto& d : st.devices)
        if (d.first_seen > 0) phone_since.try_emplace(d.skater, d.first_seen);
    }
  }
  void send_to(const std::string&, std::vector<std::uint8_t>) override {}
};

replay_capture replay(const config::config& cfg, const std::vector<core::recorded_event>& events,
                      std::optional<std::size_t> withheld_loop) {
  replay_capture out;
  core::hub h(cfg, out, nullptr, false);
  h.withhold_loop(withheld_loop);
  for (const auto& e : events) h.replay(e);
  out.metrics = h.metrics_text();
  return out;
}

/// The estimate shown at time t: the latest with its time at or before t (within max_age_s).
const msg::estimate* shown_at(const std::vector<msg::estimate>& v, double t, double max_age_s = 1.0) {
  auto it = std::upper_bound(v.begin(), v.end(), t, [](double x, const msg::estimate& e) { return x < e.t; });
  if (it == v.begin()) return nullptr;
  --it;
  return t - it->t <= max_age_s ? &*it : nullptr;
}

struct residuals {
  std::vector<double> along_m, time_s;
  nlohmann::json each = nlohmann::json::array();  ///< per withheld passing: loop, t, along-track m (null: none shown)
  std::size_t missing = 0;                        ///< withheld passings with nothing shown in the second before
  void add(const msg::estimate* e, double t_pass, const config::loop_config& loop, const fusion::track& trk) {
    if (!e) {
      ++missing;
      each.push_back({{"loop", loop.name}, {"t", t_pass}, {"along_m", nullptr}});
      return;
    }
    const double ahead_m = trk.circular_diff(e->s + e->speed * (t_pass - e->t), loop.s_m);
    each.push_back({{"loop", loop.name},
                    {"t", t_pass},
                    {"along_m", ahead_m},
                    {"speed", e->speed},
                    {"source", msg::source_name(e->src)}});
    along_m.push_back(ahead_m);
    time_s.push_back(-ahead_m / std::max(e->speed, 1.0));  // crossed this much later than the loop says
  }
};

/// The same rink and loops, every skater without a phone: the loops-only estimate.
config::config loops_alone(const config::config& cfg) {
  config::config out = cfg;
  for (auto& s : out.skaters) s.imu_device.reset();
  std::erase_if(out.skaters, [](const config::skater_config& s) { return !s.transponder; });
  return out;
}

/// Each live loop withheld in turn (or only `only_loop`): the residuals at its passings of
/// what was shown, by the config's estimators and, given `loops_only`, by the loops alone.
struct withheld_runs {
  std::map<std::string, residuals> fused, loops;
  std::vector<std::string> withheld;           ///< the loops that had passings
  std::optional<replay_capture> one_withheld;  ///< with only_loop: its replay (what --trace writes)
};
withheld_runs withhold_each(const config::config& cfg, const std::vector<core::recorded_event>& events,
                            const config::config* loops_only, const std::string& only_loop) {
  const fusion::track trk(cfg.rink);
  withheld_runs out;
  for (std::size_t li = 0; li < cfg.loops.size(); ++li) {
    const auto& loop = cfg.loops[li];
    if (!only_loop.empty() && loop.name != only_loop) continue;
    auto with = replay(cfg, events, li);
    const auto without = loops_only ? std::optional(replay(*loops_only, events, li)) : std::nullopt;
    bool any = false;
    for (const auto& p : with.passings) {
      if (p.loop != loop.name) continue;
      any = true;
      // What was shown of her at the crossing, by each estimator (none if she had no estimate yet).
      const auto shown = [&](const replay_capture& run) -> const msg::estimate* {
        const auto it = run.estimates.find(*p.skater);
        return it == run.estimates.end() ? nullptr : shown_at(it->second, p.t);
      };
      out.fused[*p.skater].add(shown(with), p.t, loop, trk);
      if (without) out.loops[*p.skater].add(shown(*without), p.t, loop, trk);
    }
    if (any) out.withheld.push_back(loop.name);
    if (!only_loop.empty()) out.one_withheld = std::move(with);  // the one replay: kept, not copied
  }
  return out;
}

/// The RMSE of the residuals at passings from time t on, and how many.
std::pair<std::size_t, double> rmse_from(const residuals& r, double t) {
  std::vector<double> along;
  for (const auto& p : r.each)
    if (p["t"].get<double>() >= t && p["along_m"].is_number()) along.push_back(p["along_m"].get<double>());
  return {along.size(), rmse(along)};
}

/// What the loops show without a truth, from the replay without withholding.
struct health {
  double max_distance_jump_m = 0;  ///< between consecutive estimates, beyond the speed's share
  double max_station_jump_m = 0;   ///< the same of the station: where a correction still shows
  double not_fused_moving_s = 0;   ///< her phone streaming, the source not "fused" while the loops see her move
  double false_stop_s = 0;         ///< shown speed under 30 % of the loops' segment speed
  double moving_s = 0;             ///< time the loops see her move (the base of both)
};

health health_of(const std::vector<msg::estimate>& est, std::vector<const msg::passing*> ps, const config::config& cfg,
                 const fusion::track& trk, std::optional<double> phone_since) {
  health h;
  std::map<std::string, double> station;
  for (const auto& l : cfg.loops) station[l.name] = l.s_m;
  // A decoder that is no loop of the config (taken out, say) places nothing: read at station
  // 0, its passings made segments of any speed, and false stops of a skater going round.
  ps.erase(std::remove_if(ps.begin(), ps.end(), [&](auto* p) { return station.count(p->loop) == 0; }), ps.end());
  std::sort(ps.begin(), ps.end(), [](auto* a, auto* b) { return a->t < b->t; });
  for (std::size_t i = 1; i < est.size(); ++i) {
    const double dt = est[i].t - est[i - 1].t;
    if (dt <= 0) continue;
    const double jump = std::abs(est[i].distance_m - est[i - 1].distance_m - est[i - 1].speed * dt);
    h.max_distance_jump_m = std::max(h.max_distance_jump_m, jump);
    const double moved_m = trk.circular_diff(est[i].s, est[i - 1].s);
    h.max_station_jump_m = std::max(h.max_station_jump_m, std::abs(moved_m - est[i - 1].speed * dt));
    // The loops' segment around this estimate: consecutive passings within 30 s.
    auto next = std::upper_bound(ps.begin(), ps.end(), est[i].t, [](double t, auto* p) { return t < p->t; });
    if (next == ps.begin() || next == ps.end()) continue;
    const msg::passing* a = *(next - 1);
    const msg::passing* b = *next;
    const double seg_s = b->t - a->t;
    if (seg_s <= 0 || seg_s > 30) continue;
    double ds = trk.wrap(station[b->loop] - station[a->loop]);
    if (ds < 1) ds += trk.lap_m();
    const double v_seg = ds / seg_s;
    if (v_seg < 2.0) continue;
    const double step_s = std::min(dt, 0.5);
    h.moving_s += step_s;
    if (phone_since && est[i].t >= *phone_since && est[i].src != msg::source::fused) h.not_fused_moving_s += step_s;
    if (est[i].speed < 0.3 * v_seg) h.false_stop_s += step_s;
  }
  return h;
}

/// A replay as CSV, for looking at where an estimate went wrong between two loops: every
/// estimate shown, and every passing (kind "passing", its loop in source).
bool write_trace(const std::string& path, const replay_capture& run) {
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (!f) return false;
  std::fprintf(f, "kind,skater,t,s_m,lap,distance_m,speed_mps,sigma_pos_m,source,stroke_rate_hz\n");
  for (const auto& [skater, v] : run.estimates)
    for (const auto& e : v)
      std::fprintf(f, "estimate,%s,%.3f,%.2f,%lld,%.2f,%.3f,%.2f,%.*s,%s\n", skater.c_str(), e.t, e.s,
                   static_cast<long long>(e.lap), e.distance_m, e.speed, e.sigma_pos,
                   static_cast<int>(msg::source_name(e.src).size()), msg::source_name(e.src).data(),
                   e.stroke_rate_hz ? std::to_string(*e.stroke_rate_hz).c_str() : "");
  for (const auto& p : run.passings)
    std::fprintf(f, "passing,%s,%.3f,,,,,,%s,\n", p.skater->c_str(), p.t, p.loop.c_str());
  return std::fclose(f) == 0;
}

int usage() {
  std::fprintf(stderr,
               "usage: rinknav-bench holdout SESSION.jsonl --config CONFIG.json [--loop NAME] [--json] [--metrics] "
               "[--trace OUT.csv] [--gyro-scale F] [--acc-scale F]\n");
  return 2;
}

/// The phones' readings as if their gyros (accelerometers) read F times what they do: their
/// calibration's scales multiplied. A recording has one phone's errors; this asks what a phone
/// a percent off would have made of the same session.
void scale_phones(config::config& cfg, double gyro_f, double acc_f) {
  for (auto& sk : cfg.skaters) {
    if (!sk.imu_device) continue;
    auto cal = sk.calibration.value_or(config::imu_calibration{});
    for (int a = 0; a < 3; ++a) {
      cal.gyro_scale[a] *= gyro_f;
      cal.acc_scale[a] *= acc_f;
    }
    sk.calibration = cal;
  }
}

}  // namespace

std::optional<holdout_session> load_holdout_session(const std::string& session, const std::string& config_path,
                                                    std::string& error) {
  auto cfg = config::load(config_path, error);
  if (!cfg) return std::nullopt;
  holdout_session out{std::move(*cfg), {}, 0};
  if (!core::read_session(
          session, [&](const core::recorded_event& e) { out.events.push_back(e); }, out.bad_lines)) {
    error = "cannot read " + session;
    return std::nullopt;
  }
  return out;
}

std::vector<holdout_rmse> holdout_of_phones(const config::config& cfg,
                                            const std::vector<core::recorded_event>& events) {
  const auto run = withhold_each(cfg, events, nullptr, {});
  std::vector<holdout_rmse> out;
  for (const auto& sk : cfg.skaters) {
    const auto it = run.fused.find(sk.id);
    // A skater of the config who is not in this session (no passing scored) has no figure.
    if (sk.imu_device && it != run.fused.end() && !it->second.along_m.empty())
      out.push_back({sk.id, rmse(it->second.along_m)});
  }
  return out;
}

int holdout(int argc, char** argv) {
  std::string session, config_path, only_loop, trace_path;
  bool as_json = false, with_metrics = false;
  double gyro_f = 1, acc_f = 1;
  const auto factor = [&](int& i, double& f) {
    char* end = nullptr;
    f = std::strtod(argv[++i], &end);
    return *end == '\0' && f >= 0.8 && f <= 1.2;  // a phone's scale is off by a few percent
  };
  for (int i = 2; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--config" && i + 1 < argc)
      config_path = argv[++i];
    else if (a == "--loop" && i + 1 < argc)
      only_loop = argv[++i];
    else if (a == "--trace" && i + 1 < argc)
      trace_path = argv[++i];
    else if (a == "--gyro-scale" && i + 1 < argc) {
      if (!factor(i, gyro_f)) return usage();
    } else if (a == "--acc-scale" && i + 1 < argc) {
      if (!factor(i, acc_f)) return usage();
    } else if (a == "--json")
      as_json = true;
    else if (a == "--metrics")
      with_metrics = true;
    else if (!a.starts_with("--") && session.empty())
      session = a;
    else
      return usage();
  }
  if (session.empty() || config_path.empty()) return usage();
  spdlog::set_level(spdlog::level::off);
  std::string err;
  auto loaded = load_holdout_session(session, config_path, err);
  if (!loaded) {
    std::fprintf(stderr, "rinknav-bench: %s\n", err.c_str());
    return 2;
  }
  if (gyro_f != 1 || acc_f != 1) scale_phones(loaded->cfg, gyro_f, acc_f);
  const config::config& cfg = loaded->cfg;
  const auto& events = loaded->events;
  const std::size_t bad = loaded->bad_lines;
  const config::config loops_only = loops_alone(cfg);
  const fusion::track trk(cfg.rink);

  auto run = withhold_each(cfg, events, &loops_only, only_loop);
  auto& fused = run.fused;
  auto& loops = run.loops;
  const auto& withheld = run.withheld;
  if (!only_loop.empty() && withheld.empty()) {
    std::fprintf(stderr, "rinknav-bench: no passings at loop %s\n", only_loop.c_str());
    return 2;
  }
  const auto full = replay(cfg, events, std::nullopt);
  if (!trace_path.empty() && !write_trace(trace_path, run.one_withheld ? *run.one_withheld : full)) {
    std::fprintf(stderr, "rinknav-bench: cannot write %s\n", trace_path.c_str());
    return 2;
  }

  nlohmann::json out = {{"session", session},   {"withheld", withheld}, {"bad_lines", bad},
                        {"gyro_scale", gyro_f}, {"acc_scale", acc_f},   {"skaters", nlohmann::json::array()}};
  for (const auto& sk : cfg.skaters) {
    const auto& f = fused[sk.id];
    const auto& l = loops[sk.id];
    std::vector<const msg::passing*> ps;
    for (const auto& p : full.passings)
      if (p.skater == sk.id) ps.push_back(&p);
    const auto est = full.estimates.count(sk.id) ? full.estimates.at(sk.id) : std::vector<msg::estimate>{};
    const auto since = full.phone_since.find(sk.id);
    const health h =
        health_of(est, ps, cfg, trk, since == full.phone_since.end() ? std::nullopt : std::optional(since->second));
    const double ratio = rmse(f.along_m) / rmse(l.along_m);
    out["skaters"].push_back({{"skater", sk.id},
                              {"phone", sk.imu_device.has_value()},
                              {"n", f.along_m.size()},
                              {"missing", f.missing},
                              {"rmse_m", rmse(f.along_m)},
                              {"p95_m", p95(f.along_m)},
                              {"time_rmse_s", rmse(f.time_s)},
                              {"loops_n", l.along_m.size()},
                              {"loops_rmse_m", rmse(l.along_m)},
                              {"loops_p95_m", p95(l.along_m)},
                              {"loops_time_rmse_s", rmse(l.time_s)},
                              {"ratio", ratio},
                              {"max_distance_jump_m", h.max_distance_jump_m},
                              {"max_station_jump_m", h.max_station_jump_m},
                              {"not_fused_moving_s", h.not_fused_moving_s},
                              {"false_stop_s", h.false_stop_s},
                              {"moving_s", h.moving_s},
                              {"phone_since", nullptr},
                              {"passings", f.each},
                              {"loops_passings", l.each}});
    // A phone that came on after her first passings: before it she was a skater without one,
    // shown from the loops alone. What the phone adds is the figure from its first sample on.
    if (since != full.phone_since.end()) {
      auto& js = out["skaters"].back();
      const auto [n, fused_rmse] = rmse_from(f, since->second);
      const auto [loops_n, loops_rmse] = rmse_from(l, since->second);
      js["phone_since"] = since->second;
      js["with_phone"] = {{"n", n},
                          {"rmse_m", fused_rmse},
                          {"loops_n", loops_n},
                          {"loops_rmse_m", loops_rmse},
                          {"ratio", fused_rmse / loops_rmse}};
    }
  }
  if (with_metrics) std::fprintf(stderr, "%s", full.metrics.c_str());  // the replay without withholding
  if (as_json) {
    std::printf("%s\n", out.dump(2).c_str());
    return 0;
  }
  std::printf("holdout of %s: loops withheld in turn:", session.c_str());
  for (const auto& w : withheld) std::printf(" %s", w.c_str());
  if (gyro_f != 1 || acc_f != 1) std::printf(" (the phones' gyros read x%.3f, accelerometers x%.3f)", gyro_f, acc_f);
  std::printf("\n%-8s %-5s %4s %9s %8s %8s %10s %9s %9s %6s | %9s %9s %10s %9s\n", "skater", "phone", "n", "RMSE m",
              "p95 m", "time s", "loops RMSE", "loops p95", "loops t s", "ratio", "jump m", "s jump m", "not fused",
              "stopped");
  for (const auto& s : out["skaters"]) {
    const auto num = [&](const char* k) { return s[k].is_number() ? s[k].get<double>() : NAN; };
    std::printf("%-8s %-5s %4zu %9.2f %8.2f %8.3f %10.2f %9.2f %9.3f %6.2f | %9.1f %9.1f %9.1fs %8.1fs\n",
                s["skater"].get<std::string>().c_str(), s["phone"].get<bool>() ? "yes" : "no",
                s["n"].get<std::size_t>(), num("rmse_m"), num("p95_m"), num("time_rmse_s"), num("loops_rmse_m"),
                num("loops_p95_m"), num("loops_time_rmse_s"), num("ratio"), num("max_distance_jump_m"),
                num("max_station_jump_m"), num("not_fused_moving_s"), num("false_stop_s"));
  }
  for (const auto& s : out["skaters"]) {
    if (!s.contains("with_phone") || s["with_phone"]["n"] == s["n"]) continue;
    const auto& w = s["with_phone"];
    const auto num = [&](const char* k) { return w[k].is_number() ? w[k].get<double>() : NAN; };
    std::printf(
        "%-8s from her phone's first sample (%zu of %zu passings): RMSE %.2f m, loops alone %.2f m, ratio %.2f\n",
        s["skater"].get<std::string>().c_str(), w["n"].get<std::size_t>(), s["n"].get<std::size_t>(), num("rmse_m"),
        num("loops_rmse_m"), num("ratio"));
  }
  std::printf(
      "(RMSE, p95: along-track error of what was shown at each withheld passing; time: its crossing-time error;\n"
      " ratio: RMSE against the loops alone's; jump, s jump: the largest step of distance_m and of the station s\n"
      " beyond the speed's (the distance takes a correction gradually, the station at once);\n"
      " not fused, stopped: time, while the loops see her move, not fused (her phone streaming) and shown under\n"
      " 30 %% of the loops' speed)\n");
  return 0;
}

}  // namespace rinknav::bench
