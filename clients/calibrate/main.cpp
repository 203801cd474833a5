// rinknav-calibrate: the study's 6-position accelerometer calibration (eq. 2.1–2.4: per axis
// offset = (a₊ + a₋)/2 and scale = 2g/(a₊ − a₋) from the readings with that axis up and down)
// and gyro offset (eq. 2.7–2.8: the mean rate at rest), from six static SensorLog recordings
// or one recording with six still phases (CSV with a header, or JSON lines).
//   rinknav-calibrate FILE... [--config CONFIG --skater ID]
// Prints the imu_calibration object; with --config it is written into skaters[ID] there.
#include <algorithm>
#include <cstdio>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "clients/calibrate/six_position.hpp"
#include "config/config.hpp"

using namespace rinknav;
using json = nlohmann::json;

int main(int argc, char** argv) {
  std::vector<std::string> files;
  std::optional<std::string> config_path, skater_id;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--config" && i + 1 < argc)
      config_path = argv[++i];
    else if (a == "--skater" && i + 1 < argc)
      skater_id = argv[++i];
    else if (a.rfind("--", 0) == 0) {
      std::fprintf(stderr, "usage: rinknav-calibrate FILE... [--config CONFIG --skater ID]\n");
      return 2;
    } else
      files.push_back(a);
  }
  if (files.empty() || config_path.has_value() != skater_id.has_value()) {
    std::fprintf(stderr, "usage: rinknav-calibrate FILE... [--config CONFIG --skater ID]\n");
    return 2;
  }
  // The still detector's tuning the daemon will run with: the config's, else the defaults.
  fusion::still_params still = fusion::params{}.still;
  if (config_path) {
    std::string load_error;
    if (const auto c = config::load(*config_path, load_error)) still = c->fusion.still;
  }
  std::vector<calibrate::still_phase> phases;
  calibrate::rest_vibration at_rest;
  for (const auto& f : files) {
    std::ifstream in(f);
    if (!in) {
      std::fprintf(stderr, "rinknav-calibrate: cannot read %s\n", f.c_str());
      return 1;
    }
    std::stringstream text;
    text << in.rdbuf();
    std::size_t skipped = 0;
    const auto samples = calibrate::read_sensorlog(text.str(), skipped);
    if (skipped)
      std::fprintf(stderr, "rinknav-calibrate: %s: %zu lines skipped (not a complete IMU sample)\n", f.c_str(),
                   skipped);
    for (auto& p : calibrate::still_phases(samples)) {
      const auto v = calibrate::rest_vibration_of(samples, p, still);
      at_rest.force_mps2 = std::max(at_rest.force_mps2, v.force_mps2);
      at_rest.rate_rad_s = std::max(at_rest.rate_rad_s, v.rate_rad_s);
      phases.push_back(p);
    }
  }
  if (!phases.empty()) {
    // A phone this noisy at rest has its rests at the rink unseen now and then, or always: a
    // rest needs both quiet (an independent arena's phones rested at 0.06-0.08 m/s² and
    // 0.009 rad/s, its box glided at 0.028 rad/s; on a box, whose EKF starts only from a rest,
    // it may never start).
    const auto report = [](const char* what, double at_rest, const char* setting, double limit, const char* unit) {
      std::fprintf(stderr,
                   "rinknav-calibrate: at rest the %s reached %.4f %s; rests are declared below still.%s = %.4f\n",
                   what, at_rest, unit, setting, limit);
      if (at_rest > 0.75 * limit)
        std::fprintf(stderr,
                     "rinknav-calibrate: warning: that is within 25 %% of the limit: its standing starts may go "
                     "unseen. Set \"fusion\": {\"still\": {\"%s\": %.4f}} in the config (1.5 times this phone's at "
                     "rest; keep it below what the phone shows gliding on a box)\n",
                     setting, 1.5 * at_rest);
    };
    report("accelerometer's vibration", at_rest.force_mps2, "max_vibration_mps2", still.max_vibration_mps2, "m/s^2");
    report("gyro's vibration", at_rest.rate_rad_s, "max_gyro_vibration_rad_s", still.max_gyro_vibration_rad_s, "rad/s");
  }
  std::string error;
  const auto found_cal = calibrate::six_position(phases, error);
  if (!found_cal) {
    std::fprintf(stderr, "rinknav-calibrate: %s\n", error.c_str());
    return 1;
  }
  const auto& cal = *found_cal;
  const json out = {{"acc_offset_mps2", cal.acc_offset_mps2},
                    {"acc_scale", cal.acc_scale},
                    {"gyro_offset_rad_s", cal.gyro_offset_rad_s}};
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
      // The six positions measure all but the gyro's scale: one set by hand is kept.
      json merged = out;
      if (const auto old = s.find("imu_calibration"); old != s.end() && old->is_object() && old->contains("gyro_scale"))
        merged["gyro_scale"] = (*old)["gyro_scale"];
      s["imu_calibration"] = merged;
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
  std::fprintf(stderr, "rinknav-calibrate: skaters[%s].imu_calibration written to %s\n", skater_id->c_str(),
               config_path->c_str());
  std::printf("%s\n", out.dump(2).c_str());
  return 0;
}
