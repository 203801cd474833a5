// A recorded session replayed through the hub and reviewed; the review as JSON and CSV.
#include "server/analysis/session_review.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>

#include <spdlog/sinks/null_sink.h>
#include <nlohmann/json.hpp>

#include "protocol/messages.hpp"
#include "protocol/recording.hpp"
#include "server/core/hub.hpp"
#include "server/core/recorder.hpp"

namespace rinknav::analysis {

namespace {

/// The hub's published messages, read back (what a subscriber would have seen).
struct capture final : core::outputs {
  std::map<std::string, std::vector<live_estimate>> estimates;
  std::map<std::string, std::vector<passing_at>> passings;
  std::map<std::string, std::vector<lap_crossing>> laps;
  std::map<std::string, double> loop_station;
  std::uint64_t unreadable = 0;
  void publish(core::message_kind kind, const std::string&, std::shared_ptr<const std::string> text) override {
    namespace msg = protocol::msg;
    const auto read = [&](auto& m) {
      const bool ok = msg::parse(*text, m) == protocol::errc::ok;
      if (!ok) ++unreadable;
      return ok;
    };
    if (kind == core::message_kind::estimate) {
      msg::estimate m;
      if (read(m))
        estimates[m.skater].push_back({m.t, m.s, m.x, m.y, m.speed, m.sigma_pos, m.sigma_speed,
                                       static_cast<long>(m.lap), m.stroke_rate_hz, m.src == msg::source::loops});
    } else if (kind == core::message_kind::passing) {
      msg::passing m;
      if (read(m) && m.skater) passings[*m.skater].push_back({m.t, loop_station[m.loop]});
    } else if (kind == core::message_kind::lap) {
      msg::lap m;
      if (read(m)) laps[m.skater].push_back({m.t, m.lap_time, static_cast<long>(m.lap)});
    }
  }
  void send_to(const std::string&, std::vector<std::uint8_t>) override {}
};

using nlohmann::json;

/// Rounded for the page: mm, ms, 0.01 strokes/s are more than the track knows. (Multiplied and
/// divided by a power of ten, so that the shortest decimal of the double is the rounded one.)
double round_to(double v, double step) {
  const double per_unit = std::round(1 / step);
  return std::round(v * per_unit) / per_unit;
}

json rounded(const std::vector<double>& v, double step) {
  json a = json::array();
  for (const double x : v) a.push_back(round_to(x, step));
  return a;
}

json stretch_json(const stretch& s) {
  return {{"from_m", round_to(s.from_m, 0.01)},
          {"to_m", round_to(s.to_m, 0.01)},
          {"time_s", round_to(s.time_s, 0.001)},
          {"speed_mps", round_to(s.speed_mps(), 0.001)}};
}

json optional_json(const std::optional<double>& v, double step) { return v ? json(round_to(*v, step)) : json(nullptr); }

json lap_json(const lap_review& l) {
  json j = {{"lap", l.lap},
            {"start_t", round_to(l.start_t, 0.001)},
            {"end_t", round_to(l.end_t, 0.001)},
            {"lap_time_s", round_to(l.lap_time_s, 0.001)},
            {"best", l.best},
            {"profile", l.has_profile()}};
  if (!l.has_profile()) return j;
  j["elapsed_s"] = rounded(l.elapsed_s, 0.001);
  j["speed_mps"] = rounded(l.speed_mps, 0.001);
  j["x_m"] = rounded(l.x_m, 0.01);
  j["y_m"] = rounded(l.y_m, 0.01);
  json strokes = json::array();
  for (const auto& s : l.stroke_rate_hz) strokes.push_back(optional_json(s, 0.01));
  j["stroke_rate_hz"] = std::move(strokes);
  j["splits_100m"] = json::array();
  for (const auto& s : l.splits_100m) j["splits_100m"].push_back(stretch_json(s));
  j["curves"] = json::array();
  for (const auto& c : l.curves)
    j["curves"].push_back({{"from_m", round_to(c.from_m, 0.01)},
                           {"to_m", round_to(c.to_m, 0.01)},
                           {"entry_mps", round_to(c.entry_mps, 0.001)},
                           {"exit_mps", round_to(c.exit_mps, 0.001)}});
  j["fastest_50m"] = stretch_json(l.fastest_50m);
  j["slowest_50m"] = stretch_json(l.slowest_50m);
  j["stroke_rate_straights_hz"] = optional_json(l.stroke_rate_straights_hz, 0.01);
  j["stroke_rate_curves_hz"] = optional_json(l.stroke_rate_curves_hz, 0.01);
  return j;
}

std::string fixed(double v, int decimals) {
  char b[48];
  std::snprintf(b, sizeof b, "%.*f", decimals, v);
  return b;
}

/// A CSV field: quoted when it holds a comma, quote or line break (a skater's name may).
std::string csv_field(const std::string& s) {
  if (s.find_first_of(",\"\n\r") == std::string::npos) return s;
  std::string q = "\"";
  for (const char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
  return q + "\"";
}

}  // namespace

namespace {
struct cancelled {};
}  // namespace

std::optional<config::config> recorded_config(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::string line;
  for (int i = 0; i < 4 && std::getline(in, line); ++i) {  // first, before the decoders' state
    protocol::recorded_event e;
    if (protocol::parse_recorded_line(line, e) != protocol::errc::ok || e.ev != "config") continue;
    std::string err;
    return config::parse(e.bytes, err);
  }
  return std::nullopt;
}

std::optional<session_review> review_session(const config::config& given, const std::string& path, std::string& err,
                                             const std::atomic<bool>* cancel) {
  const auto recorded = recorded_config(path);
  const config::config& cfg = recorded ? *recorded : given;
  session_review review;
  review.recorded_config = recorded.has_value();
  std::error_code ec;
  review.file = std::filesystem::path(path).filename().string();
  review.bytes = std::filesystem::file_size(path, ec);
  review.rink = cfg.rink;
  review.loops = cfg.loops;
  const fusion::track track(cfg.rink);
  review.lap_m = track.lap_m();
  review.finish_s_m = cfg.loops.empty() ? 0 : cfg.loops.front().s_m;
  capture cap;
  for (const auto& l : cfg.loops) cap.loop_station[l.name] = l.s_m;
  core::hub hub(cfg, cap, nullptr, false);
  hub.logger = std::make_shared<spdlog::logger>("review", std::make_shared<spdlog::sinks::null_sink_mt>());
  bool any = false;
  bool opened = false;
  try {
    opened = core::read_session(
        path,
        [&](const core::recorded_event& e) {
          if (cancel && cancel->load(std::memory_order_relaxed)) throw cancelled{};
          const double t = static_cast<double>(e.t_us) / 1e6;
          if (!any) review.start_t = t;
          any = true;
          review.end_t = std::max(review.end_t, t);
          hub.replay(e);
        },
        review.bad_lines);
  } catch (const cancelled&) {
    err = "cancelled";
    return std::nullopt;
  }
  if (!opened) {
    err = "cannot read " + path;
    return std::nullopt;
  }
  if (!any) {
    err = path + " holds no recorded input";
    return std::nullopt;
  }
  review.unreadable = cap.unreadable;
  for (const auto& sk : cfg.skaters) {
    skater_review s;
    s.id = sk.id;
    s.name = sk.name;
    const auto& est = cap.estimates[sk.id];
    s.phone = std::any_of(est.begin(), est.end(), [](const live_estimate& e) { return !e.from_loops; });
    s.passings = cap.passings[sk.id].size();
    if (est.empty() && cap.laps[sk.id].empty()) continue;  // not on the ice in this session
    auto& passings = cap.passings[sk.id];
    std::sort(passings.begin(), passings.end(), [](const auto& a, const auto& b) { return a.t < b.t; });
    s.samples = smooth_track(track, est, passings);
    for (const auto& crossing : cap.laps[sk.id])
      s.laps.push_back(measure_lap(track, review.finish_s_m, s.samples, passings, crossing));
    const auto best = std::min_element(s.laps.begin(), s.laps.end(),
                                       [](const auto& a, const auto& b) { return a.lap_time_s < b.lap_time_s; });
    if (best != s.laps.end()) best->best = true;
    review.skaters.push_back(std::move(s));
  }
  return review;
}

std::string review_json(const session_review& r) {
  const fusion::track track(r.rink);
  json j = {{"type", "review"},
            {"version", review_version},
            {"file", r.file},
            {"bytes", r.bytes},
            {"start_t", round_to(r.start_t, 0.001)},
            {"end_t", round_to(r.end_t, 0.001)},
            {"duration_s", round_to(r.end_t - r.start_t, 0.1)},
            {"bad_lines", r.bad_lines},
            {"config", r.recorded_config ? "recorded" : "given"},
            {"rink",
             {{"name", r.rink.name},
              {"straight_m", r.rink.straight_m},
              {"inner_radius_m", r.rink.inner_radius_m},
              {"lane_width_m", r.rink.lane_width_m}}},
            {"lap_m", round_to(r.lap_m, 0.001)},
            {"finish_s_m", r.finish_s_m}};
  j["grid_m"] = rounded(lap_grid_m(r.lap_m), 0.001);
  j["loops"] = json::array();
  for (const auto& l : r.loops)
    j["loops"].push_back(
        {{"name", l.name}, {"s_m", l.s_m}, {"at_m", round_to(track.wrap(l.s_m - r.finish_s_m), 0.01)}});
  // Straights and curves in metres after the finish line (a segment the finish cuts is two).
  j["segments"] = json::array();
  for (double at = 0; at < r.lap_m - 1e-6;) {
    const auto seg = track.segment_at(r.finish_s_m + at);
    const double left = track.wrap(seg.end_m - track.wrap(r.finish_s_m + at));
    const double to = std::min(r.lap_m, at + (left > 1e-6 ? left : r.lap_m));
    j["segments"].push_back(
        {{"kind", seg.curve ? "curve" : "straight"}, {"from_m", round_to(at, 0.01)}, {"to_m", round_to(to, 0.01)}});
    at = to;
  }
  j["skaters"] = json::array();
  for (const auto& s : r.skaters) {
    json sk = {{"id", s.id}, {"name", s.name}, {"phone", s.phone}, {"passings", s.passings}};
    sk["laps"] = json::array();
    for (const auto& l : s.laps) sk["laps"].push_back(lap_json(l));
    j["skaters"].push_back(std::move(sk));
  }
  return j.dump(-1, ' ', false, json::error_handler_t::replace);
}

std::string track_csv(const session_review& r, const skater_review& s) {
  const fusion::track track(r.rink);
  std::string out = "t_utc_s,s_m,lap,x_m,y_m,speed_mps,stroke_rate_hz\n";
  std::size_t li = 0;
  long lap = 0;
  for (const auto& p : s.samples) {
    while (li < s.laps.size() && s.laps[li].end_t <= p.t) lap = s.laps[li++].lap;
    const auto at = track.at(p.station_m, p.lateral_m);
    out += fixed(p.t, 2) + ',' + fixed(track.wrap(p.station_m), 2) + ',' + std::to_string(lap) + ',' +
           fixed(at.x_m, 2) + ',' + fixed(at.y_m, 2) + ',' + fixed(p.speed_mps, 3) + ',';
    if (p.stroke_rate_hz) out += fixed(*p.stroke_rate_hz, 3);
    out += '\n';
  }
  return out;
}

std::string laps_csv(const session_review& r) {
  std::string out = "skater,lap,kind,from_m,to_m,t_utc_s,time_s,speed_mps,entry_mps,exit_mps,best\n";
  for (const auto& s : r.skaters) {
    const auto id = csv_field(s.id);
    for (const auto& l : s.laps) {
      const auto lap = std::to_string(l.lap);
      out += id + ',' + lap + ",lap,0," + fixed(r.lap_m, 2) + ',' + fixed(l.end_t, 3) + ',' + fixed(l.lap_time_s, 3) +
             ',' + fixed(r.lap_m / l.lap_time_s, 3) + ",,," + (l.best ? "1" : "0") + '\n';
      const auto row = [&](const char* kind, const stretch& st) {
        out += id + ',' + lap + ',' + kind + ',' + fixed(st.from_m, 2) + ',' + fixed(st.to_m, 2) + ",," +
               fixed(st.time_s, 3) + ',' + fixed(st.speed_mps(), 3) + ",,,\n";
      };
      for (const auto& st : l.splits_100m) row("100 m", st);
      if (!l.has_profile()) continue;
      row("fastest 50 m", l.fastest_50m);
      row("slowest 50 m", l.slowest_50m);
      for (const auto& c : l.curves)
        out += id + ',' + lap + ",curve," + fixed(c.from_m, 2) + ',' + fixed(c.to_m, 2) + ",,,," +
               fixed(c.entry_mps, 3) + ',' + fixed(c.exit_mps, 3) + ",\n";
    }
  }
  return out;
}

}  // namespace rinknav::analysis
