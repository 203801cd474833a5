// rinknav-calibrate: the study's 6-position accelerometer calibration (eq. 2.1–2.4: per axis
// offset = (a₊ + a₋)/2 and scale = 2g/(a₊ − a₋) from the readings with that axis up and down)
// and gyro offset (eq. 2.7–2.8: the mean rate at rest), from six static SensorLog recordings
// or one recording with six still phases (CSV with a header, or JSON lines).
//   rinknav-calibrate FILE... [--config CONFIG --skater ID]
// Prints the imu_calibration object; with --config it is written into skaters[ID] there.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "config/config.hpp"
#include "protocol/imu.hpp"

using namespace rinknav;
using json = nlohmann::json;

namespace {

constexpr double g = protocol::standard_gravity_mps2;

struct sample {
  double t;
  std::array<double, 3> f, w;
};

std::vector<sample> read_samples(const std::string& path, std::string& error) {
  std::ifstream in(path);
  if (!in) {
    error = "cannot read " + path;
    return {};
  }
  std::vector<sample> out;
  protocol::sensorlog_csv_parser csv;
  std::string line;
  std::size_t bad = 0;
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty()) continue;
    protocol::imu_sample s;
    protocol::errc st;
    if (line.front() == '{' || line.front() == '[') {
      protocol::parse_imu_json(line, s, st);
    } else {
      st = csv.parse_line(line, s);
      if (st == protocol::errc::need_more) continue;  // the header
    }
    if (st != protocol::errc::ok || !s.has_acc || !s.has_gyro) {
      ++bad;
      continue;
    }
    out.push_back({s.acc_time_s, s.specific_force_mps2, s.rate_rad_s});
  }
  if (bad) std::fprintf(stderr, "rinknav-calibrate: %s: %zu lines skipped (not a complete IMU sample)\n", path.c_str(), bad);
  return out;
}

double norm(const std::array<double, 3>& v) { return std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]); }

struct phase {
  std::array<double, 3> f{}, w{};
  std::size_t n = 0;
  double seconds = 0;
};

/// Still phases: runs of samples whose force and rate stay within a small band of the run's
/// start (a phone lying on a table), at least 2 s long.
std::vector<phase> still_phases(const std::vector<sample>& s) {
  std::vector<phase> out;
  std::size_t i = 0;
  while (i < s.size()) {
    std::size_t j = i;
    while (j + 1 < s.size()) {
      const auto& a = s[i].f;
      const auto& b = s[j + 1].f;
      const double df = std::hypot(b[0] - a[0], b[1] - a[1], b[2] - a[2]);
      if (df > 0.4 || norm(s[j + 1].w) > 0.1) break;
      ++j;
    }
    const double dur = s[j].t - s[i].t;
    if (dur >= 2.0) {
      phase p;
      for (std::size_t k = i + (j - i) / 10; k <= j - (j - i) / 10; ++k) {  // the middle: no hand nearby
        for (int a = 0; a < 3; ++a) {
          p.f[a] += s[k].f[a];
          p.w[a] += s[k].w[a];
        }
        ++p.n;
      }
      for (int a = 0; a < 3; ++a) {
        p.f[a] /= static_cast<double>(p.n);
        p.w[a] /= static_cast<double>(p.n);
      }
      p.seconds = dur;
      out.push_back(p);
    }
    i = j + 1;
  }
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> files;
  std::optional<std::string> config_path, skater_id;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--config" && i + 1 < argc) config_path = argv[++i];
    else if (a == "--skater" && i + 1 < argc) skater_id = argv[++i];
    else if (a.rfind("--", 0) == 0) {
      std::fprintf(stderr, "usage: rinknav-calibrate FILE... [--config CONFIG --skater ID]\n");
      return 2;
    } else files.push_back(a);
  }
  if (files.empty() || config_path.has_value() != skater_id.has_value()) {
    std::fprintf(stderr, "usage: rinknav-calibrate FILE... [--config CONFIG --skater ID]\n");
    return 2;
  }
  std::vector<phase> phases;
  for (const auto& f : files) {
    std::string err;
    const auto s = read_samples(f, err);
    if (!err.empty()) {
      std::fprintf(stderr, "rinknav-calibrate: %s\n", err.c_str());
      return 1;
    }
    for (auto& p : still_phases(s)) phases.push_back(p);
  }
  // Each of the six positions: the still phase with that axis closest to ±g (the longest wins).
  std::array<std::optional<phase>, 6> pos;  // +x −x +y −y +z −z
  for (const auto& p : phases) {
    for (int a = 0; a < 3; ++a) {
      if (std::abs(p.f[a]) < 0.8 * g) continue;
      const int k = 2 * a + (p.f[a] > 0 ? 0 : 1);
      if (!pos[k] || p.seconds > pos[k]->seconds) pos[k] = p;
    }
  }
  const char* names[] = {"+x up", "-x up", "+y up", "-y up", "+z up", "-z up"};
  bool missing = false;
  for (int k = 0; k < 6; ++k)
    if (!pos[k]) {
      std::fprintf(stderr, "rinknav-calibrate: no still phase of at least 2 s with %s (%zu still phases found)\n", names[k], phases.size());
      missing = true;
    }
  if (missing) return 1;
  config::imu_calibration cal;
  std::array<double, 3> w_sum{};
  std::size_t w_n = 0;
  for (int a = 0; a < 3; ++a) {
    const double up = pos[2 * a]->f[a], down = pos[2 * a + 1]->f[a];
    cal.acc_offset_mps2[a] = (up + down) / 2;  // eq. 2.1–2.2
    cal.acc_scale[a] = 2 * g / (up - down);    // eq. 2.3–2.4: corrected = (raw − offset)·scale
  }
  for (const auto& p : pos) {
    for (int a = 0; a < 3; ++a) w_sum[a] += p->w[a] * static_cast<double>(p->n);
    w_n += p->n;
  }
  for (int a = 0; a < 3; ++a) cal.gyro_offset_rad_s[a] = w_sum[a] / static_cast<double>(w_n);  // eq. 2.7–2.8
  const json out = {{"acc_offset_mps2", cal.acc_offset_mps2}, {"acc_scale", cal.acc_scale}, {"gyro_offset_rad_s", cal.gyro_offset_rad_s}};
  if (!config_path) {
    std::printf("%s\n", json{{"imu_calibration", out}}.dump(2).c_str());
    return 0;
  }
  std::ifstream in(*config_path);
  std::stringstream ss;
  ss << in.rdbuf();
  json cfg = json::parse(ss.str(), nullptr, false);
  if (!in || cfg.is_discarded() || !cfg.contains("skaters")) {
    std::fprintf(stderr, "rinknav-calibrate: %s: not a rinknav config\n", config_path->c_str());
    return 1;
  }
  bool found = false;
  for (auto& s : cfg["skaters"])
    if (s.value("id", "") == *skater_id) {
      s["imu_calibration"] = out;
      found = true;
    }
  if (!found) {
    std::fprintf(stderr, "rinknav-calibrate: %s: no skater \"%s\"\n", config_path->c_str(), skater_id->c_str());
    return 1;
  }
  std::string err;
  if (!config::parse(cfg.dump(), err)) {  // never write a config the daemon would refuse
    std::fprintf(stderr, "rinknav-calibrate: the result would not be a valid config: %s\n", err.c_str());
    return 1;
  }
  std::ofstream(*config_path) << cfg.dump(2) << '\n';
  std::fprintf(stderr, "rinknav-calibrate: skaters[%s].imu_calibration written to %s\n", skater_id->c_str(), config_path->c_str());
  std::printf("%s\n", out.dump(2).c_str());
  return 0;
}
