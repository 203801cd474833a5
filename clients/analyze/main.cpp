// rinknav-analyze: the after-training review of a recorded session.
//   rinknav-analyze SESSION [--config CONFIG] [--out DIR] [--html REPORT.html] [--json REVIEW.json]
// Replays the session through the daemon's hub (the same code as live, as fast as it runs),
// smooths each skater's track with the future (server/analysis: the passings correct the
// metres before them as well as after) and measures every lap. Writes DIR/<skater>.csv (t, s,
// lap, x, y, speed, stroke rate at 10 Hz) and DIR/laps.csv (laps from decoder times, 100 m
// splits, fastest and slowest 50 m, curve entry and exit speeds), prints the lap table; with
// --html one self-contained page (the daemon's /review, no network needed) to mail.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <string>

#include <spdlog/spdlog.h>

#include "clients/analyze/html_report.hpp"
#include "config/config.hpp"
#include "server/analysis/session_review.hpp"

using namespace rinknav;

namespace {
constexpr const char* usage =
    "usage: rinknav-analyze SESSION [--config CONFIG] [--out DIR] [--html REPORT.html] [--json REVIEW.json]\n"
    "  The session is reviewed with the config it begins with (rinknavd records its own); --config\n"
    "  for sessions without one (rinknav-sim's, older recordings).\n";

bool write_text(const std::filesystem::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  out << text;
  out.close();
  if (!out) std::fprintf(stderr, "rinknav-analyze: cannot write %s\n", path.c_str());
  return static_cast<bool>(out);
}
}  // namespace

int main(int argc, char** argv) {
  std::string session, config_path, out_dir, html_path, json_path;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--config" && i + 1 < argc)
      config_path = argv[++i];
    else if (a == "--out" && i + 1 < argc)
      out_dir = argv[++i];
    else if (a == "--html" && i + 1 < argc)
      html_path = argv[++i];
    else if (a == "--json" && i + 1 < argc)
      json_path = argv[++i];
    else if (a.rfind("--", 0) != 0 && session.empty())
      session = a;
    else {
      std::fputs(usage, stderr);
      return 2;
    }
  }
  if (session.empty()) {
    std::fputs(usage, stderr);
    return 2;
  }
  if (out_dir.empty() && html_path.empty() && json_path.empty()) out_dir = "analysis";
  std::string err;
  std::optional<config::config> cfg;
  if (!config_path.empty()) {
    cfg = config::load(config_path, err);
    if (!cfg) {
      std::fprintf(stderr, "rinknav-analyze: %s\n", err.c_str());
      return 2;
    }
  } else if (!(cfg = analysis::recorded_config(session))) {
    std::fprintf(stderr, "rinknav-analyze: %s begins with no config (not recorded by rinknavd): give --config\n",
                 session.c_str());
    return 2;
  }
  spdlog::set_level(spdlog::level::warn);
  const auto review = analysis::review_session(*cfg, session, err);
  if (!review) {
    std::fprintf(stderr, "rinknav-analyze: %s\n", err.c_str());
    return 1;
  }
  if (review->bad_lines)
    std::fprintf(stderr, "rinknav-analyze: %zu bad lines in %s skipped\n", review->bad_lines, session.c_str());
  if (review->unreadable)
    std::fprintf(stderr, "rinknav-analyze: %llu estimates or passings did not read back (a bug: please report)\n",
                 static_cast<unsigned long long>(review->unreadable));
  if (!config_path.empty() && review->recorded_config)
    std::fprintf(stderr, "rinknav-analyze: reviewed with the config recorded in the session, not %s\n",
                 config_path.c_str());
  bool ok = true;
  if (!out_dir.empty()) {
    std::filesystem::create_directories(out_dir);
    ok &= write_text(std::filesystem::path(out_dir) / "laps.csv", analysis::laps_csv(*review));
    for (const auto& sk : review->skaters)
      ok &= write_text(std::filesystem::path(out_dir) / (sk.id + ".csv"), analysis::track_csv(*review, sk));
  }
  const auto json = analysis::review_json(*review);
  if (!json_path.empty()) ok &= write_text(json_path, json);
  if (!html_path.empty()) {
    const auto html = analyze::self_contained_html(json, err);
    if (!html) {
      std::fprintf(stderr, "rinknav-analyze: %s\n", err.c_str());
      return 1;
    }
    ok &= write_text(html_path, *html);
  }
  for (const auto& sk : review->skaters) {
    std::printf("%s (%s): %zu s smoothed, %zu passings, %zu laps\n", sk.name.c_str(), sk.id.c_str(),
                sk.samples.size() / 10, sk.passings, sk.laps.size());
    for (const auto& l : sk.laps) {
      std::printf("  lap %ld  %.3f s  (%.1f km/h)%s", l.lap, l.lap_time_s, review->lap_m / l.lap_time_s * 3.6,
                  l.best ? "  best" : "");
      if (l.has_profile())
        std::printf("  fastest 50 m %.0f-%.0f m %.2f s, slowest %.0f-%.0f m %.2f s", l.fastest_50m.from_m,
                    l.fastest_50m.to_m, l.fastest_50m.time_s, l.slowest_50m.from_m, l.slowest_50m.to_m,
                    l.slowest_50m.time_s);
      std::printf("\n");
    }
  }
  if (!out_dir.empty()) std::printf("written to %s/\n", out_dir.c_str());
  if (!html_path.empty()) std::printf("report: %s\n", html_path.c_str());
  return ok ? 0 : 1;
}
