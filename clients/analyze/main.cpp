// rinknav-analyze: the after-training analysis of a recorded session.
//   rinknav-analyze SESSION --config CONFIG [--out DIR]
// Replays the session through the daemon's hub (the same code as live, as fast as it runs),
// then, per skater, runs a fixed-interval Rauch–Tung–Striebel smoother over the track motion
// (station, speed, acceleration at 10 Hz) with every passing (a line at its station, at the
// decoder-aligned time) and the live filter's station and speed as measurements: the smoothed
// track uses the future too, so a passing corrects the metres before it as well as after.
// Writes DIR/<skater>.csv (t, s, lap, x, y, speed, stroke rate) and DIR/laps.csv (laps from
// decoder times, splits every 100 m from the smoothed track), and prints the lap table.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <spdlog/spdlog.h>
#include <Eigen/Dense>

#include "config/config.hpp"
#include "protocol/messages.hpp"
#include "server/core/hub.hpp"
#include "server/fusion/track.hpp"

using namespace rinknav;

namespace {

struct estimate_point {
  double t, s, x, y, distance, speed, sigma_pos, sigma_speed;
  long lap;
  std::optional<double> stroke;
  std::string source;
};
struct passing_point {
  double t, s;
};
struct lap_point {
  double t, lap_time;
  long lap;
};

struct capture final : core::outputs {
  std::map<std::string, std::vector<estimate_point>> estimates;
  std::map<std::string, std::vector<passing_point>> passings;
  std::map<std::string, std::vector<lap_point>> laps;
  std::map<std::string, double> loop_station;
  std::uint64_t unreadable = 0;  ///< recorded output that does not read back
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
        estimates[m.skater].push_back({m.t, m.s, m.x, m.y, m.distance_m, m.speed, m.sigma_pos, m.sigma_speed,
                                       static_cast<long>(m.lap), m.stroke_rate_hz,
                                       std::string(msg::source_name(m.src))});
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

struct smoothed {
  double t, station, speed;
};

/// Fixed-interval RTS smoother on [station (unwrapped), speed, acceleration] at 10 Hz.
std::vector<smoothed> smooth(const fusion::track& track, std::vector<estimate_point> est,
                             std::vector<passing_point> pass) {
  if (est.size() < 10) return {};
  std::sort(est.begin(), est.end(), [](auto& a, auto& b) { return a.t < b.t; });
  std::sort(pass.begin(), pass.end(), [](auto& a, auto& b) { return a.t < b.t; });
  // Unwrap the live station so that it counts laps.
  std::vector<double> s_unwrapped(est.size());
  s_unwrapped[0] = est[0].s;
  for (std::size_t i = 1; i < est.size(); ++i)
    s_unwrapped[i] = s_unwrapped[i - 1] + track.circular_diff(est[i].s, est[i - 1].s);
  // Without a phone nothing but the passings is known: the track ends at the last one.
  const bool loops_only =
      std::all_of(est.begin(), est.end(), [](const estimate_point& e) { return e.source == "loops"; });
  const double dt = 0.1, t0 = std::ceil(est.front().t * 10) / 10;
  const double t1 = loops_only && !pass.empty() ? std::min(est.back().t, pass.back().t) : est.back().t;
  if (t1 <= t0 + 1) return {};
  const std::size_t n = static_cast<std::size_t>((t1 - t0) / dt) + 1;
  using V3 = Eigen::Vector3d;
  using M3 = Eigen::Matrix3d;
  std::vector<V3> xf(n), xp(n);
  std::vector<M3> Pf(n), Pp(n);
  M3 F;
  F << 1, dt, 0.5 * dt * dt, 0, 1, dt, 0, 0, 1;
  const double jerk = 2.0;  // m/s³: strokes and the start
  M3 Q;
  Q << std::pow(dt, 5) / 20, std::pow(dt, 4) / 8, std::pow(dt, 3) / 6, std::pow(dt, 4) / 8, std::pow(dt, 3) / 3,
      dt * dt / 2, std::pow(dt, 3) / 6, dt * dt / 2, dt;
  Q *= jerk * jerk;
  V3 x(s_unwrapped[0], est[0].speed, 0);
  M3 P = M3::Identity();
  P.diagonal() << 4, 25, 4;  // the speed is unknown until the second passing for a skater without phone
  std::size_t ei = 0, pi = 0;
  auto update = [&](double y, const Eigen::RowVector3d& h, double r) {
    const double S = (h * P * h.transpose())(0, 0) + r;
    const V3 K = P * h.transpose() / S;
    x += K * y;
    P = (M3::Identity() - K * h) * P;
  };
  for (std::size_t k = 0; k < n; ++k) {
    const double t = t0 + static_cast<double>(k) * dt;
    if (k > 0) {
      x = F * x;
      P = F * P * F.transpose() + Q;
    }
    xp[k] = x;
    Pp[k] = P;
    // Live estimates within this step, thinned to 2 Hz (they are correlated in time).
    while (ei < est.size() && est[ei].t <= t + dt / 2) {
      // Loops-only estimates are extrapolated passings: nothing of their own, not used.
      const double weight = 2.0;
      if (est[ei].source != "loops" &&
          static_cast<long>(est[ei].t * 2) != static_cast<long>((ei ? est[ei - 1].t : -1) * 2)) {
        const double lag = t - est[ei].t;
        update(s_unwrapped[ei] + est[ei].speed * lag - x(0), Eigen::RowVector3d(1, 0, 0),
               std::pow(weight * est[ei].sigma_pos, 2) + 0.25);
        update(est[ei].speed - x(1), Eigen::RowVector3d(0, 1, 0),
               std::pow(0.75 * weight * est[ei].sigma_speed, 2) + 0.01);
      }
      ++ei;
    }
    // Passings: the loop's line at the crossing time (mapped to this step with the speed).
    while (pi < pass.size() && pass[pi].t <= t + dt / 2) {
      const double at = x(0) + x(1) * (pass[pi].t - t);
      const double y = track.circular_diff(pass[pi].s, track.wrap(at));
      // Gated only when the track is certain (a phone's track); a passing is the truth otherwise.
      if (std::abs(y) < std::max(15.0, 5 * std::sqrt(P(0, 0))))
        update(y, Eigen::RowVector3d(1, pass[pi].t - t, 0), 0.35 * 0.35);
      ++pi;
    }
    xf[k] = x;
    Pf[k] = P;
  }
  // Backward pass.
  std::vector<smoothed> out(n);
  V3 xs = xf[n - 1];
  out[n - 1] = {t0 + static_cast<double>(n - 1) * dt, xs(0), xs(1)};
  for (std::size_t k = n - 1; k-- > 0;) {
    const M3 C = Pf[k] * F.transpose() * Pp[k + 1].inverse();
    xs = xf[k] + C * (xs - xp[k + 1]);
    out[k] = {t0 + static_cast<double>(k) * dt, xs(0), std::max(0.0, xs(1))};
  }
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  std::string session, config_path, out_dir = "analysis";
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--config" && i + 1 < argc)
      config_path = argv[++i];
    else if (a == "--out" && i + 1 < argc)
      out_dir = argv[++i];
    else if (a.rfind("--", 0) != 0 && session.empty())
      session = a;
    else {
      std::fprintf(stderr, "usage: rinknav-analyze SESSION --config CONFIG [--out DIR]\n");
      return 2;
    }
  }
  if (session.empty() || config_path.empty()) {
    std::fprintf(stderr, "usage: rinknav-analyze SESSION --config CONFIG [--out DIR]\n");
    return 2;
  }
  std::string err;
  auto cfg = config::load(config_path, err);
  if (!cfg) {
    std::fprintf(stderr, "rinknav-analyze: %s\n", err.c_str());
    return 2;
  }
  spdlog::set_level(spdlog::level::warn);
  capture cap;
  for (const auto& l : cfg->loops) cap.loop_station[l.name] = l.s_m;
  core::hub hub(*cfg, cap, nullptr, false);
  std::size_t bad = 0;
  if (!hub.replay(session, bad)) {
    std::fprintf(stderr, "rinknav-analyze: cannot read %s\n", session.c_str());
    return 1;
  }
  if (bad) std::fprintf(stderr, "rinknav-analyze: %zu bad lines in %s skipped\n", bad, session.c_str());
  if (cap.unreadable)
    std::fprintf(stderr, "rinknav-analyze: %llu estimates or passings did not read back (a bug: please report)\n",
                 static_cast<unsigned long long>(cap.unreadable));
  std::filesystem::create_directories(out_dir);
  const fusion::track track(cfg->rink);
  std::ofstream laps(std::filesystem::path(out_dir) / "laps.csv");
  laps << "skater,kind,from,to,t_utc_s,time_s\n";
  for (const auto& sk : cfg->skaters) {
    const auto& est = cap.estimates[sk.id];
    if (est.empty()) continue;
    const auto track_s = smooth(track, est, cap.passings[sk.id]);
    std::ofstream csv(std::filesystem::path(out_dir) / (sk.id + ".csv"));
    csv << "t_utc_s,s_m,lap,x_m,y_m,speed_mps,stroke_rate_hz\n";
    std::size_t ei = 0;
    const auto& sk_laps = cap.laps[sk.id];
    std::optional<double> last_mark_t;
    std::optional<long> last_mark;
    for (std::size_t k = 0; k < track_s.size(); ++k) {
      const auto& p = track_s[k];
      while (ei + 1 < est.size() && est[ei + 1].t <= p.t) ++ei;
      long lap = 0;
      for (const auto& l : sk_laps) lap += l.t <= p.t;
      // The lane from the live estimate (its offset from the measurement line), the station smoothed.
      const auto on_line = track.at(est[ei].s);
      const double lateral = (est[ei].x - on_line.x_m) * std::sin(on_line.heading_rad) -
                             (est[ei].y - on_line.y_m) * std::cos(on_line.heading_rad);
      const auto pt = track.at(p.station, std::clamp(lateral, -0.5, 8.0));
      char line[200];
      std::snprintf(line, sizeof line, "%.2f,%.2f,%ld,%.2f,%.2f,%.3f,", p.t, track.wrap(p.station), lap, pt.x_m, pt.y_m,
                    p.speed);
      csv << line;
      if (est[ei].stroke) csv << *est[ei].stroke;
      csv << '\n';
      // 100 m splits of the smoothed track: the marks 0, 100, 200 … of each lap.
      if (k > 0 && p.station > track_s[k - 1].station) {
        const double a = track_s[k - 1].station, b = p.station, lap_m = track.lap_m();
        for (double base = std::floor(a / lap_m) * lap_m; base <= b; base += lap_m) {
          for (double mark = 0; mark < lap_m; mark += 100) {
            const double at = base + mark;
            if (at <= a || at > b) continue;
            const double tc = track_s[k - 1].t + (at - a) / (b - a) * (p.t - track_s[k - 1].t);
            if (last_mark_t) {
              std::snprintf(line, sizeof line, "%s,100 m,%ld m,%ld m,%.2f,%.3f\n", sk.id.c_str(), *last_mark,
                            std::lround(mark), tc, tc - *last_mark_t);
              laps << line;
            }
            last_mark_t = tc;
            last_mark = std::lround(mark);
          }
        }
      }
    }
    std::printf("%s (%s): %zu s smoothed, %zu passings, %zu laps\n", sk.name.c_str(), sk.id.c_str(),
                track_s.size() / 10, cap.passings[sk.id].size(), sk_laps.size());
    for (const auto& l : sk_laps) {
      std::printf("  lap %ld  %.3f s  (%.1f km/h)\n", l.lap, l.lap_time, track.lap_m() / l.lap_time * 3.6);
      char line[160];
      std::snprintf(line, sizeof line, "%s,lap,lap %ld,lap %ld,%.2f,%.3f\n", sk.id.c_str(), l.lap - 1, l.lap, l.t,
                    l.lap_time);
      laps << line;
    }
  }
  std::printf("written to %s/\n", out_dir.c_str());
  return 0;
}
