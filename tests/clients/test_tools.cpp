// The offline tools on real files: rinknav-calibrate on a six-position recording, and
// rinknav-analyze on a session rinknav-sim wrote, against the simulator's truth.
#include <catch2/catch.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>

#include "config/config.hpp"
#include "server/daemon_harness.hpp"

using namespace rinknav::test;
using Catch::Matchers::WithinAbs;
namespace fs = std::filesystem;

namespace {
fs::path temp_dir(const std::string& name) {
  auto d = fs::temp_directory_path() / (name + "-" + std::to_string(utc_now_us()));
  fs::create_directories(d);
  return d;
}
}  // namespace

TEST_CASE("rinknav-calibrate: six still positions give offset, scale and gyro offset, written into the config", "[tools]") {
  // GIVEN a phone with known errors, recorded in SensorLog CSV lying on each of its six faces
  // (handled in between: rotation and motion, which must not count as still)
  const std::array<double, 3> offset{0.12, -0.20, 0.31}, scale{1.015, 0.985, 1.02}, gyro{0.004, -0.006, 0.002};
  const double g = 9.80665;
  const auto dir = temp_dir("rinknav-calibrate");
  const auto csv = dir / "six-positions.csv";
  std::ofstream out(csv);
  out << "accelerometerTimestamp_sinceReboot(s),accelerometerAccelerationX(G),accelerometerAccelerationY(G),"
         "accelerometerAccelerationZ(G),gyroTimestamp_sinceReboot(s),gyroRotationX(rad/s),gyroRotationY(rad/s),gyroRotationZ(rad/s)\n";
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0, 0.01);
  double t = 1000;
  for (int k = 0; k < 6; ++k) {
    std::array<double, 3> f_true{0, 0, 0};
    f_true[k / 2] = k % 2 ? -g : g;
    for (int i = 0; i < 500; ++i, t += 0.01) {  // 5 s still
      // raw = true/scale + offset, so that (raw − offset)·scale = true
      char line[300];
      std::array<double, 3> raw{};
      for (int a = 0; a < 3; ++a) raw[a] = f_true[a] / scale[a] + offset[a] + noise(rng);
      std::snprintf(line, sizeof line, "%.3f,%.6f,%.6f,%.6f,%.3f,%.6f,%.6f,%.6f\n", t, -raw[0] / g, -raw[1] / g, -raw[2] / g, t,
                    gyro[0] + noise(rng) * 0.1, gyro[1] + noise(rng) * 0.1, gyro[2] + noise(rng) * 0.1);
      out << line;
    }
    for (int i = 0; i < 150; ++i, t += 0.01)  // turned over by hand
      out << t << "," << std::sin(i * 0.1) << ",0.3," << std::cos(i * 0.1) << "," << t << ",1.5,-0.8,0.4\n";
  }
  out.close();
  const auto cfg_path = dir / "config.json";
  std::ifstream src(std::string(RINKNAV_SOURCE_DIR) + "/config/sormarka.json");
  std::ofstream(cfg_path) << src.rdbuf();
  // WHEN calibrating for skater s2
  std::string o, e;
  const int rc = run_program({std::string(RINKNAV_BIN_DIR) + "/rinknav-calibrate", csv.string(), "--config", cfg_path.string(), "--skater", "s2"}, o, e);
  INFO(e);
  REQUIRE(rc == 0);
  // THEN the config holds the phone's errors, and rinknavd reads it
  std::string err;
  const auto cfg = rinknav::config::load(cfg_path.string(), err);
  INFO(err);
  REQUIRE(cfg);
  REQUIRE(cfg->skaters[1].calibration);
  const auto& c = *cfg->skaters[1].calibration;
  for (int a = 0; a < 3; ++a) {
    CHECK_THAT(c.acc_offset_mps2[a], WithinAbs(offset[a], 0.005));
    CHECK_THAT(c.acc_scale[a], WithinAbs(scale[a], 0.001));
    CHECK_THAT(c.gyro_offset_rad_s[a], WithinAbs(gyro[a], 0.0005));
  }
  CHECK_FALSE(cfg->skaters[0].calibration);
  // AND a recording missing a position is refused with the position named
  std::ofstream short_csv(dir / "two.csv");
  short_csv << "accelerometerTimestamp_sinceReboot(s),accelerometerAccelerationX(G),accelerometerAccelerationY(G),"
               "accelerometerAccelerationZ(G),gyroTimestamp_sinceReboot(s),gyroRotationX(rad/s),gyroRotationY(rad/s),gyroRotationZ(rad/s)\n";
  for (int i = 0; i < 300; ++i) short_csv << 1000 + i * 0.01 << ",0,0,-1," << 1000 + i * 0.01 << ",0,0,0\n";
  short_csv.close();
  CHECK(run_program({std::string(RINKNAV_BIN_DIR) + "/rinknav-calibrate", (dir / "two.csv").string()}, o, e) == 1);
  CHECK(e.find("+x up") != std::string::npos);
  fs::remove_all(dir);
}
