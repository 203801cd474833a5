// The offline tools on real files: rinknav-calibrate on a six-position recording, and
// rinknav-analyze on a session rinknav-sim wrote, against the simulator's truth; the
// simulator's own physics.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <numbers>
#include <optional>
#include <random>
#include <sstream>
#include <tuple>
#include <vector>

#include <nlohmann/json.hpp>

#include "clients/sim/arena.hpp"
#include "config/config.hpp"
#include "protocol/recording.hpp"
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
/// A phone with the given errors in SensorLog CSV lying 5 s on each of its six faces, turned
/// over by hand in between; its accelerometer's noise `acc_noise_mps2` a sample and axis, its
/// gyro's `gyro_noise_rad_s`.
void write_six_positions(const fs::path& csv, const std::array<double, 3>& offset, const std::array<double, 3>& scale,
                         const std::array<double, 3>& gyro, double acc_noise_mps2, double gyro_noise_rad_s = 0.001) {
  const double g = 9.80665;
  std::ofstream out(csv);
  out << "accelerometerTimestamp_sinceReboot(s),accelerometerAccelerationX(G),accelerometerAccelerationY(G),"
         "accelerometerAccelerationZ(G),gyroTimestamp_sinceReboot(s),gyroRotationX(rad/s),gyroRotationY(rad/"
         "s),gyroRotationZ(rad/s)\n";
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0, 1);
  double t = 1000;
  for (int k = 0; k < 6; ++k) {
    std::array<double, 3> f_true{0, 0, 0};
    f_true[k / 2] = k % 2 ? -g : g;
    for (int i = 0; i < 500; ++i, t += 0.01) {  // 5 s still
      // raw = true/scale + offset, so that (raw − offset)·scale = true
      char line[300];
      std::array<double, 3> raw{};
      for (int a = 0; a < 3; ++a) raw[a] = f_true[a] / scale[a] + offset[a] + acc_noise_mps2 * noise(rng);
      std::snprintf(line, sizeof line, "%.3f,%.6f,%.6f,%.6f,%.3f,%.6f,%.6f,%.6f\n", t, -raw[0] / g, -raw[1] / g,
                    -raw[2] / g, t, gyro[0] + noise(rng) * gyro_noise_rad_s, gyro[1] + noise(rng) * gyro_noise_rad_s,
                    gyro[2] + noise(rng) * gyro_noise_rad_s);
      out << line;
    }
    for (int i = 0; i < 150; ++i, t += 0.01)  // turned over by hand
      out << t << "," << std::sin(i * 0.1) << ",0.3," << std::cos(i * 0.1) << "," << t << ",1.5,-0.8,0.4\n";
  }
}
}  // namespace

TEST_CASE("rinknav-calibrate: six still positions give offset, scale and gyro offset, written into the config",
          "[tools]") {
  // GIVEN a phone with known errors, recorded in SensorLog CSV lying on each of its six faces
  // (handled in between: rotation and motion, which must not count as still)
  const std::array<double, 3> offset{0.12, -0.20, 0.31}, scale{1.015, 0.985, 1.02}, gyro{0.004, -0.006, 0.002};
  const auto dir = temp_dir("rinknav-calibrate");
  const auto csv = dir / "six-positions.csv";
  write_six_positions(csv, offset, scale, gyro, 0.01);
  // (its gyro's scale set by hand before, from a known turn)
  const auto cfg_path = dir / "config.json";
  {
    std::ifstream src(std::string(RINKNAV_SOURCE_DIR) + "/config/sormarka.json");
    auto base = nlohmann::json::parse(src);
    base["skaters"][1]["imu_calibration"] = {{"gyro_scale", {1.01, 0.99, 1.0}}};
    std::ofstream(cfg_path) << base.dump();
  }
  // WHEN calibrating for skater s2
  std::string o, e;
  const int rc = run_program({std::string(RINKNAV_BIN_DIR) + "/rinknav-calibrate", csv.string(), "--config",
                              cfg_path.string(), "--skater", "s2"},
                             o, e);
  INFO(e);
  REQUIRE(rc == 0);
  // THEN its noise at rest is reported against the still detector's limits, no warning
  CHECK(e.find("at rest the accelerometer's vibration reached") != std::string::npos);
  CHECK(e.find("at rest the gyro's vibration reached") != std::string::npos);
  CHECK(e.find("warning") == std::string::npos);
  // AND the config holds the phone's errors, and rinknavd reads it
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
  CHECK(c.gyro_scale == std::array<double, 3>{1.01, 0.99, 1.0});  // not measured here: kept
  CHECK_FALSE(cfg->skaters[0].calibration);
  // AND a recording missing a position is refused with the position named
  std::ofstream short_csv(dir / "two.csv");
  short_csv << "accelerometerTimestamp_sinceReboot(s),accelerometerAccelerationX(G),accelerometerAccelerationY(G),"
               "accelerometerAccelerationZ(G),gyroTimestamp_sinceReboot(s),gyroRotationX(rad/s),gyroRotationY(rad/"
               "s),gyroRotationZ(rad/s)\n";
  for (int i = 0; i < 300; ++i) short_csv << 1000 + i * 0.01 << ",0,0,-1," << 1000 + i * 0.01 << ",0,0,0\n";
  short_csv.close();
  CHECK(run_program({std::string(RINKNAV_BIN_DIR) + "/rinknav-calibrate", (dir / "two.csv").string()}, o, e) == 1);
  CHECK(e.find("+x up") != std::string::npos);
  fs::remove_all(dir);
}

namespace {
/// rinknav-calibrate's stderr on `csv` (the run must succeed, its calibration printed): with
/// the default tuning, or for skater s2 of a config whose fusion.still sets `setting` to `value`.
std::string calibrate_stderr(const fs::path& dir, const fs::path& csv, const std::string& setting = {},
                             double value = 0) {
  std::vector<std::string> args{std::string(RINKNAV_BIN_DIR) + "/rinknav-calibrate", csv.string()};
  if (!setting.empty()) {
    const auto cfg_path = dir / "config.json";
    std::ifstream src(std::string(RINKNAV_SOURCE_DIR) + "/config/sormarka.json");
    auto cfg = nlohmann::json::parse(src);
    cfg["fusion"] = {{"still", {{setting, value}}}};
    std::ofstream(cfg_path) << cfg.dump();
    args.insert(args.end(), {"--config", cfg_path.string(), "--skater", "s2"});
  }
  std::string o, e;
  REQUIRE(run_program(args, o, e) == 0);
  if (setting.empty()) CHECK(o.find("imu_calibration") != std::string::npos);
  return e;
}
/// The value rinknav-calibrate's warning suggests for `setting`, or NaN without one.
double suggested_value(const std::string& e, const std::string& setting) {
  const std::string key = "\"" + setting + "\": ";
  const auto at = e.find(key);
  return at == std::string::npos ? std::nan("") : std::stod(e.substr(at + key.size()));
}
}  // namespace

TEST_CASE(
    "rinknav-calibrate: a phone too noisy at rest for the still detector is warned of, against the config's tuning",
    "[tools]") {
  // GIVEN a phone whose accelerometer has 0.05 m/s² of noise a sample (an arena box's phone
  // with 0.03 rests at 0.06–0.08 m/s²: with the limit at 0.08 its standing start was seen or
  // not by chance)
  const auto dir = temp_dir("rinknav-calibrate-noisy");
  const auto csv = dir / "six-positions.csv";
  write_six_positions(csv, {0, 0, 0}, {1, 1, 1}, {0, 0, 0}, 0.05);
  // WHEN calibrating with the default tuning
  const auto e = calibrate_stderr(dir, csv);
  // THEN the calibration is printed, with a warning naming the setting and a value for it
  INFO(e);
  CHECK(e.find("warning") != std::string::npos);
  CHECK(e.find("max_vibration_mps2 = 0.1200") != std::string::npos);
  const double suggested = suggested_value(e, "max_vibration_mps2");
  CHECK(suggested > 0.12);
  CHECK(suggested < 0.3);
  // AND only that one: its gyro is quiet
  CHECK(std::isnan(suggested_value(e, "max_gyro_vibration_rad_s")));
  // AND against a config tuned for it (its suggestion), no warning
  CHECK(calibrate_stderr(dir, csv, "max_vibration_mps2", suggested).find("warning") == std::string::npos);
  fs::remove_all(dir);
}

TEST_CASE("rinknav-calibrate: a phone whose gyro is too noisy at rest for the still detector is warned of", "[tools]") {
  // GIVEN a phone whose gyro has 0.008 rad/s of noise a sample (an arena's phones rested at a
  // running mean change of 0.009 rad/s, this one at 0.023: over the 0.016 limit), its
  // accelerometer quiet
  const auto dir = temp_dir("rinknav-calibrate-gyro-noisy");
  const auto csv = dir / "six-positions.csv";
  write_six_positions(csv, {0, 0, 0}, {1, 1, 1}, {0, 0, 0}, 0.01, 0.008);
  // WHEN calibrating with the default tuning
  const auto e = calibrate_stderr(dir, csv);
  // THEN the calibration is printed, with a warning naming the gyro's setting and a value for it
  INFO(e);
  CHECK(e.find("max_gyro_vibration_rad_s = 0.0160") != std::string::npos);
  const double suggested = suggested_value(e, "max_gyro_vibration_rad_s");
  CHECK(suggested > 0.016);
  CHECK(suggested < 0.04);
  // AND only that one: its accelerometer is well under its limit
  CHECK(std::isnan(suggested_value(e, "max_vibration_mps2")));
  // AND against a config tuned for it, no warning
  CHECK(calibrate_stderr(dir, csv, "max_gyro_vibration_rad_s", suggested).find("warning") == std::string::npos);
  fs::remove_all(dir);
}

TEST_CASE("rinknav-sim's six still positions of a phone, calibrated by rinknav-calibrate, give that phone's errors",
          "[tools]") {
  // GIVEN the recording rinknav-sim writes of the pushed box's phone (the demo's arena, seed 7)
  // lying still on each face, turned by hand in between
  const auto dir = temp_dir("rinknav-sim-calibration");
  const std::string config_src = std::string(RINKNAV_SOURCE_DIR) + "/config/sormarka.json";
  const auto csv = dir / "cato-six.csv", cfg_path = dir / "config.json";
  std::ifstream src(config_src);
  std::ofstream(cfg_path) << src.rdbuf();
  std::string o, e;
  REQUIRE(run_program({std::string(RINKNAV_BIN_DIR) + "/rinknav-sim", "--config", config_src, "--seed", "7",
                       "--calibration-recording", "s3=" + csv.string()},
                      o, e) == 0);
  // WHEN rinknav-calibrate reads it into the config for s3
  INFO(e);
  REQUIRE(run_program({std::string(RINKNAV_BIN_DIR) + "/rinknav-calibrate", csv.string(), "--config", cfg_path.string(),
                       "--skater", "s3"},
                      o, e) == 0);
  std::string err;
  const auto cfg = rinknav::config::load(cfg_path.string(), err);
  INFO(err);
  REQUIRE(cfg);
  REQUIRE(cfg->skaters[2].calibration);
  // THEN the offsets are the phone's biases and the scales undo its scale errors, within what
  // moves in the minutes before the session (σ 0.005 m/s² and 0.05 %: 4σ here), and the gyro
  // offset is its bias
  const auto base = rinknav::config::load(config_src, err);
  REQUIRE(base);
  const rinknav::sim::arena phone(*base, rinknav::sim::default_scenario(*base, 7, 60), 0);
  const auto truth = phone.hidden_errors(phone.skater_index("s3"));
  const auto& c = *cfg->skaters[2].calibration;
  for (int a = 0; a < 3; ++a) {
    CHECK_THAT(c.acc_offset_mps2[a], WithinAbs(truth.acc_bias(a), 0.02));
    CHECK_THAT(c.acc_scale[a] * truth.acc_scale(a), WithinAbs(1.0, 0.002));
    CHECK_THAT(c.gyro_offset_rad_s[a], WithinAbs(truth.gyro_bias(a), 0.0005));
  }
  fs::remove_all(dir);
}

TEST_CASE("rinknav-analyze: a simulated session smoothed against the simulator's truth", "[tools]") {
  const auto dir = temp_dir("rinknav-analyze");
  const std::string bin = RINKNAV_BIN_DIR, cfg = std::string(RINKNAV_SOURCE_DIR) + "/config/sormarka.json";
  std::string o, e;
  // GIVEN 100 s of training: Bjørn with the phone on an armband, Dina without a phone
  REQUIRE(run_program({bin + "/rinknav-sim", "--config", cfg, "--seed", "5", "--duration", "100", "--skater",
                       "s2=training:arm", "--skater", "s4=training:nophone", "--session", (dir / "s.jsonl").string(),
                       "--truth", (dir / "truth.csv").string()},
                      o, e) == 0);
  // WHEN analysing it without a config: refused, saying why (rinknav-sim records none)
  CHECK(run_program({bin + "/rinknav-analyze", (dir / "s.jsonl").string(), "--out", (dir / "none").string()}, o, e) ==
        2);
  CHECK(e.find("give --config") != std::string::npos);
  // WHEN analysing the session
  REQUIRE(run_program(
              {bin + "/rinknav-analyze", (dir / "s.jsonl").string(), "--config", cfg, "--out", (dir / "out").string()},
              o, e) == 0);
  INFO(o << e);
  // THEN the lap table has laps from decoder times and, for the laps the smoothed track covers
  // whole, 100 m splits that add up to the lap, two curves and the fastest and slowest 50 m
  std::ifstream laps(dir / "out" / "laps.csv");
  std::string line;
  std::getline(laps, line);
  CHECK(line == "skater,lap,kind,from_m,to_m,t_utc_s,time_s,speed_mps,entry_mps,exit_mps,best");
  std::map<std::string, int> rows;  // by kind, Bjørn's
  std::map<std::string, double> split_sum, lap_time;
  while (std::getline(laps, line)) {
    std::stringstream ss(line);
    std::string f[11];
    for (auto& x : f) std::getline(ss, x, ',');
    if (f[0] != "s2") continue;
    ++rows[f[2]];
    if (f[2] == "100 m") split_sum[f[1]] += std::stod(f[6]);
    if (f[2] == "lap") lap_time[f[1]] = std::stod(f[6]);
  }
  CHECK(rows["lap"] >= 2);
  CHECK(rows["100 m"] >= 4);
  CHECK(rows["curve"] == 2 * rows["fastest 50 m"]);
  CHECK(rows["fastest 50 m"] >= 1);
  CHECK(rows["slowest 50 m"] == rows["fastest 50 m"]);
  for (const auto& [lap, sum] : split_sum) CHECK_THAT(sum, WithinAbs(lap_time[lap], 0.005));  // pinned to the loops
  // AND the smoothed track follows the truth (loose bounds: a regression guard, not the benchmark)
  std::map<std::string, std::vector<std::array<double, 4>>> truth;  // t, x, y, speed
  std::ifstream tin(dir / "truth.csv");
  std::getline(tin, line);
  while (std::getline(tin, line)) {
    std::stringstream ss(line);
    std::string f[8];
    for (auto& x : f) std::getline(ss, x, ',');
    truth[f[1]].push_back({std::stod(f[0]), std::stod(f[2]), std::stod(f[3]), std::stod(f[6])});
  }
  for (const auto& [id, max_pos, max_speed] : {std::tuple{"s2", 1.5, 0.6}, std::tuple{"s4", 3.5, 1.5}}) {
    std::ifstream in(dir / "out" / (std::string(id) + ".csv"));
    std::getline(in, line);
    double pos2 = 0, speed2 = 0;
    int n = 0;
    const auto& tr = truth[id];
    while (std::getline(in, line)) {
      std::stringstream ss(line);
      std::string f[7];
      for (auto& x : f) std::getline(ss, x, ',');
      const double t = std::stod(f[0]);
      auto it = std::lower_bound(tr.begin(), tr.end(), t, [](const auto& a, double v) { return a[0] < v; });
      if (it == tr.end() || std::abs((*it)[0] - t) > 0.06 || (*it)[3] < 1) continue;
      pos2 += std::pow(std::stod(f[3]) - (*it)[1], 2) + std::pow(std::stod(f[4]) - (*it)[2], 2);
      speed2 += std::pow(std::stod(f[5]) - (*it)[3], 2);
      ++n;
    }
    INFO(id << ": " << n << " points");
    REQUIRE(n > 500);
    CHECK(std::sqrt(pos2 / n) < max_pos);
    CHECK(std::sqrt(speed2 / n) < max_speed);
  }
  fs::remove_all(dir);
}

TEST_CASE("rinknav-analyze --html: one self-contained page with the review in it", "[tools]") {
  const auto dir = temp_dir("rinknav-analyze-html");
  const std::string bin = RINKNAV_BIN_DIR, cfg = std::string(RINKNAV_SOURCE_DIR) + "/config/sormarka.json";
  std::string o, e;
  // GIVEN a session where a skater's name needs escaping in HTML: "</script>" in it
  auto config_text = [&] {
    std::ifstream in(cfg);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  }();
  const auto at = config_text.find("\"Bjørn");
  REQUIRE(at != std::string::npos);
  config_text.replace(at, 7, "\"Bjørn </script><b>");
  std::ofstream(dir / "config.json") << config_text;
  const auto cfg2 = (dir / "config.json").string();
  REQUIRE(run_program({bin + "/rinknav-sim", "--config", cfg2, "--seed", "5", "--duration", "75", "--skater",
                       "s2=training:arm", "--session", (dir / "s.jsonl").string()},
                      o, e) == 0);
  // WHEN writing the report
  REQUIRE(run_program({bin + "/rinknav-analyze", (dir / "s.jsonl").string(), "--config", cfg2, "--html",
                       (dir / "report.html").string()},
                      o, e) == 0);
  INFO(o << e);
  std::ifstream in(dir / "report.html");
  std::stringstream ss;
  ss << in.rdbuf();
  const auto html = ss.str();
  // THEN nothing is fetched: no script or stylesheet from a URL, uPlot and the page inlined
  CHECK(html.find("<script src=") == std::string::npos);
  CHECK(html.find("<link rel=\"stylesheet\"") == std::string::npos);
  CHECK(html.find("uPlot") != std::string::npos);
  CHECK(html.find("function showReview") != std::string::npos);
  // AND the review is in it as JSON the page reads, the name unbroken and not closing the script
  const std::string open_tag = "<script id=\"review-data\" type=\"application/json\">";
  const auto from = html.find(open_tag);
  REQUIRE(from != std::string::npos);
  const auto to = html.find("</script>", from);
  const auto review = nlohmann::json::parse(html.substr(from + open_tag.size(), to - from - open_tag.size()));
  CHECK(review["type"] == "review");
  REQUIRE(review["skaters"].size() == 1);
  CHECK(review["skaters"][0]["name"] == "Bjørn </script><b>");
  CHECK(review["skaters"][0]["laps"].size() >= 1);
  fs::remove_all(dir);
}

TEST_CASE("rinknav-sim: the skater's path is smooth where curves begin and end, in every lane", "[tools][sim]") {
  // GIVEN a race skater (inner and outer lane, the crossing) and a training skater on the
  // Sørmarka rink, simulated for two laps
  std::string err;
  const auto cfg = rinknav::config::load(std::string(RINKNAV_SOURCE_DIR) + "/config/sormarka.json", err);
  REQUIRE(cfg);
  rinknav::sim::scenario sc;
  sc.duration_s = 70;
  sc.skaters = {{"s1", rinknav::sim::pattern::race, rinknav::sim::mounting::back_pouch, 14.0, 1.4, 1.0, 0.2, true, 0},
                {"s2", rinknav::sim::pattern::training, rinknav::sim::mounting::armband, 12.0, 1.6, 1.0, 0.2, true, 0}};
  const std::int64_t start_us = 1'765'650'000'000'000;
  rinknav::sim::arena arena(*cfg, sc, start_us);
  std::vector<rinknav::sim::event> events;
  std::vector<rinknav::sim::truth_sample> truth;
  arena.run_until(start_us + 70'000'000, events, &truth);
  // WHEN the acceleration is taken from the truth positions (what the phone's accelerometer
  // is fed), at 100 Hz
  const double lap_m = 2 * 110.43 + 2 * std::numbers::pi * 26.5;
  for (std::size_t who = 0; who < 2; ++who) {
    std::vector<rinknav::sim::truth_sample> mine;
    for (const auto& t : truth)
      if (t.skater == who) mine.push_back(t);
    REQUIRE(mine.size() > 6000);
    double max_accel = 0, max_lateral = 0;
    for (std::size_t i = 1; i + 1 < mine.size(); ++i) {
      const double ax = (mine[i + 1].x_m - 2 * mine[i].x_m + mine[i - 1].x_m) / 1e-4;
      const double ay = (mine[i + 1].y_m - 2 * mine[i].y_m + mine[i - 1].y_m) / 1e-4;
      max_accel = std::max(max_accel, std::hypot(ax, ay));
      max_lateral = std::max(max_lateral, mine[i].lateral_m);
    }
    // THEN it stays within what skating gives (centripetal 7.5 m/s², strokes and the zig-zag
    // a few m/s² more), also where the station rate steps at a curve's start and end
    CHECK(max_accel < 16.0);
    CHECK(mine.back().station_m > 1.5 * lap_m);  // it went round
    if (who == 0) CHECK(max_lateral > 4.0);      // the race skater was in the outer lane
  }
}

namespace {
/// One of the independent arena sessions in tests/data/arenas, decompressed into a directory
/// of its own: where it went, and its config.
struct arena_session {
  std::filesystem::path dir;
  std::string jsonl, config;
};
arena_session decompressed(const std::string& name) {
  const auto dir = temp_dir("rinknav-holdout-" + name);
  const std::string data = std::string(RINKNAV_SOURCE_DIR) + "/tests/data/arenas/" + name;
  std::string session, e;
  REQUIRE(run_program({"xz", "-dc", data + ".session.jsonl.xz"}, session, e) == 0);
  std::ofstream(dir / "session.jsonl") << session;
  return {dir, (dir / "session.jsonl").string(), data + ".config.json"};
}

/// The same with one loop taken out of its config: its decoder's passings still come and are
/// published, but it is no loop (a dead loop).
arena_session without_loop(const std::string& name, const std::string& loop) {
  auto arena = decompressed(name);
  auto cfg = nlohmann::json::parse(std::ifstream(arena.config));
  auto& loops = cfg["loops"];
  loops.erase(std::remove_if(loops.begin(), loops.end(), [&](const auto& l) { return l["name"] == loop; }),
              loops.end());
  arena.config = (arena.dir / ("without-" + loop + ".config.json")).string();
  std::ofstream(arena.config) << cfg.dump();
  return arena;
}

/// The same with one phone's datagrams lost from `from_s` to `to_s` after the session's start
/// (Wi-Fi gone for a while: the phone's samples of that time never arrive).
arena_session without_datagrams(const std::string& name, const std::string& device, double from_s, double to_s) {
  auto arena = decompressed(name);
  std::ifstream in(arena.jsonl);
  const auto out_path = arena.dir / "lossy.session.jsonl";
  std::ofstream out(out_path);
  std::optional<std::int64_t> start_us;
  std::size_t dropped = 0, unreadable = 0;
  for (std::string line; std::getline(in, line);) {
    rinknav::protocol::recorded_event e;
    if (rinknav::protocol::parse_recorded_line(line, e) != rinknav::protocol::errc::ok) {
      ++unreadable;
      continue;
    }
    if (!start_us) start_us = e.t_us;
    const double t_s = static_cast<double>(e.t_us - *start_us) / 1e6;
    if (e.ev == "udp" && t_s >= from_s && t_s < to_s && e.bytes.find(device) != std::string::npos) {
      ++dropped;
      continue;
    }
    out << line << '\n';
  }
  REQUIRE(unreadable == 0);
  REQUIRE(dropped > 0.9 * 100 * (to_s - from_s));  // 100 Hz: the phone was streaming then
  arena.jsonl = out_path.string();
  return arena;
}

/// rinknav-bench holdout on it with these arguments more: its exit code, its stdout in `o`.
int holdout_run(const arena_session& a, const std::vector<std::string>& more, std::string& o) {
  std::vector<std::string> args{std::string(RINKNAV_BIN_DIR) + "/rinknav-bench", "holdout", a.jsonl, "--config",
                                a.config};
  args.insert(args.end(), more.begin(), more.end());
  std::string e;
  const int rc = run_program(args, o, e);
  INFO(e);
  return rc;
}

/// rinknav-bench holdout --json on one of the arena sessions.
nlohmann::json holdout_of(const std::string& name) {
  std::string o;
  REQUIRE(holdout_run(decompressed(name), {"--json"}, o) == 0);
  return nlohmann::json::parse(o);
}

/// One skater's figures of rinknav-bench holdout --json on a session made from an arena's.
nlohmann::json holdout_skater(const arena_session& a, const std::string& skater) {
  std::string o;
  REQUIRE(holdout_run(a, {"--json"}, o) == 0);
  const auto r = nlohmann::json::parse(o);
  for (const auto& s : r["skaters"])
    if (s["skater"] == skater) return s;
  FAIL("no skater " << skater);
  return {};
}

/// The withheld passing scored first (the earliest with an estimate shown), or null.
nlohmann::json first_scored_passing(const nlohmann::json& skater) {
  nlohmann::json first;
  for (const auto& p : skater["passings"])
    if (!p["along_m"].is_null() && (first.is_null() || p["t"] < first["t"])) first = p;
  return first;
}
}  // namespace

TEST_CASE("rinknav-bench holdout: each loop of an independent arena withheld in turn and predicted",
          "[tools][holdout]") {
  // GIVEN practice-a (6 loops, one dead; gus and hal with phones, ivy a box, jon without one)
  const auto r = holdout_of("practice-a");
  // THEN the five live loops were withheld in turn
  CHECK(r["withheld"] == nlohmann::json({"L1", "L2", "L3", "L4", "L6"}));
  CHECK(r["bad_lines"] == 0);
  std::map<std::string, nlohmann::json> by;
  for (const auto& s : r["skaters"]) by[s["skater"]] = s;
  REQUIRE(by.size() == 4);
  // AND every withheld passing of every skater was scored, against the loops alone too
  for (const auto& [id, s] : by) {
    INFO(id);
    CHECK(s["n"].get<int>() + s["missing"].get<int>() == static_cast<int>(s["passings"].size()));
    CHECK(s["loops_passings"].size() == s["passings"].size());
    CHECK(s["n"].get<int>() >= (id == "ivy" ? 3 : 10));
  }
  // AND a skater without a phone is the loops-only estimate itself: the same residual at
  // every withheld passing, ratio 1
  const auto& jon = by["jon"];
  CHECK_FALSE(jon["phone"].get<bool>());
  CHECK(jon["rmse_m"] == jon["loops_rmse_m"]);
  CHECK(jon["passings"] == jon["loops_passings"]);
  // AND the phones' residuals are their own (the fused estimator, not the loops alone)
  CHECK(by["gus"]["passings"] != by["gus"]["loops_passings"]);
  CHECK(by["hal"]["not_fused_moving_s"].get<double>() < by["hal"]["moving_s"].get<double>());
  // AND (loose bounds, so a regression fails: the figures are the bench's) the skater without
  // a phone is shown moving from his first passing (1.7 m; shown standing there, 14.5 m)
  CHECK(jon["rmse_m"].get<double>() < 4.0);
  // AND the skaters with a phone are followed from their standing start on
  for (const char* id : {"gus", "hal"}) {
    INFO(id);
    CHECK(by[id]["rmse_m"].get<double>() < 4.0);
    // the first passing scored (the second of the session) already shown from the phone
    CHECK(first_scored_passing(by[id])["source"] == "fused");
    CHECK(by[id]["max_station_jump_m"].get<double>() < 20.0);
  }
  // AND the distance shown takes the loops' corrections without a step (over seconds: 5-8 m
  // at once before, as the station still does), and nobody is shown stopped while the loops
  // see her move (gus and the box stood at their first loop for the tenth of a second before
  // their EKF's tick)
  for (const auto& [id, s] : by) {
    INFO(id);
    CHECK(s["max_distance_jump_m"].get<double>() < 1.0);
    CHECK(s["false_stop_s"].get<double>() == 0.0);
  }
  // AND gus, whose phone's speed sagged on the straights until the straights' along-track
  // mean held their tilt (2.1 m, shown mostly as the loops had him, his EKF not fused for 33 s
  // of the session; now 1.5 m), is fused throughout
  CHECK(by["gus"]["rmse_m"].get<double>() < 2.0);
  CHECK(by["gus"]["not_fused_moving_s"].get<double>() < 5.0);
  // AND the box, whose tilt carried on the gyro from its rest was 0.32° off at its first loop
  // (its speed sagged 4.05 -> 3.39 m/s down the straight after it, 3.41 m), keeps its rest's
  // tilt (1.88 m), and the bias across it that the rest's level holds (0.52 m)
  CHECK(by["ivy"]["rmse_m"].get<double>() < 1.0);
}

TEST_CASE("rinknav-bench holdout --trace: every estimate shown and every passing of a replay, as CSV",
          "[tools][holdout]") {
  // GIVEN practice-b replayed with its L1 withheld and the trace asked for
  const auto arena = decompressed("practice-b");
  const auto& dir = arena.dir;
  std::string o;
  REQUIRE(holdout_run(arena, {"--loop", "L1", "--json", "--trace", (dir / "trace.csv").string()}, o) == 0);
  const auto r = nlohmann::json::parse(o);
  // THEN the CSV has its header, and per skater estimates in time order with the source named
  std::ifstream in(dir / "trace.csv");
  std::string line;
  REQUIRE(std::getline(in, line));
  CHECK(line == "kind,skater,t,s_m,lap,distance_m,speed_mps,sigma_pos_m,source,stroke_rate_hz");
  std::map<std::string, std::size_t> estimates, passings;
  std::map<std::string, double> last_t;
  while (std::getline(in, line)) {
    std::vector<std::string> f;
    std::istringstream fields(line);
    for (std::string x; std::getline(fields, x, ',');) f.push_back(x);
    if (!line.empty() && line.back() == ',') f.push_back("");
    REQUIRE(f.size() == 10);
    const double t = std::stod(f[2]);
    if (f[0] == "estimate") {
      ++estimates[f[1]];
      CHECK(t >= last_t[f[1]]);
      last_t[f[1]] = t;
      CHECK((f[8] == "fused" || f[8] == "loops"));
    } else {
      CHECK(f[0] == "passing");
      ++passings[f[1]];
    }
  }
  // AND both skaters are in it, at 100 Hz for most of the 1.5 min session, and every loop's
  // passings: more than those scored at L1
  for (const char* id : {"kai", "lea"}) {
    INFO(id);
    CHECK(estimates[id] > 5000);
    std::size_t scored = 0;
    for (const auto& s : r["skaters"])
      if (s["skater"] == id) scored = s["passings"].size();
    CHECK(passings[id] > 3 * scored);
  }
  // AND it is the replay with L1 withheld: the same passings (a withheld loop's are still
  // published) as the replay without withholding, which is traced without --loop, but what
  // was shown between them moved
  std::string full_out;
  REQUIRE(holdout_run(arena, {"--trace", (dir / "full.csv").string()}, full_out) == 0);
  const auto lines_of = [](const std::filesystem::path& path, const std::string& kind) {
    std::vector<std::string> out;
    std::ifstream f(path);
    for (std::string l; std::getline(f, l);)
      if (l.starts_with(kind)) out.push_back(l);
    return out;
  };
  CHECK(lines_of(dir / "trace.csv", "passing,") == lines_of(dir / "full.csv", "passing,"));
  CHECK(lines_of(dir / "trace.csv", "estimate,") != lines_of(dir / "full.csv", "estimate,"));
  // AND a path it cannot write is refused with exit 2
  CHECK(holdout_run(arena, {"--loop", "L1", "--trace", (dir / "no/such/dir.csv").string()}, o) == 2);
}

TEST_CASE("rinknav-bench holdout: a second arena, a phone that joins late, two skaters stopping at the end",
          "[tools][holdout]") {
  // GIVEN practice-b (8 loops, three dead; kai's phone clock 12 s off, lea's phone streaming
  // from 30 s after she started; both glide to a stop after their last loop)
  const auto r = holdout_of("practice-b");
  CHECK(r["withheld"] == nlohmann::json({"L1", "L3", "L4", "L5", "L8"}));
  std::map<std::string, nlohmann::json> by;
  for (const auto& s : r["skaters"]) by[s["skater"]] = s;
  REQUIRE(by.size() == 2);
  for (const char* id : {"kai", "lea"}) {
    INFO(id);
    CHECK(by[id]["n"].get<int>() >= 12);
    // THEN both are followed well inside the loops alone (kai 1.5 m, lea 3.4 m, her first
    // lap from the loops: shown standing at her first passing she was 45 m off, 12.6 m)
    CHECK(by[id]["rmse_m"].get<double>() < 5.0);
    CHECK(by[id]["ratio"].get<double>() < 0.8);
    // AND stopping after the last loop does not throw the phone's estimate back onto the
    // loops' still running on at 12 m/s (that restart jumped lea's distance by 74 m), and the
    // distance shown does not step at the loops' corrections (lea's 14 m when her phone's
    // EKF starts is in her station, not her distance)
    CHECK(by[id]["max_station_jump_m"].get<double>() < 20.0);
    CHECK(by[id]["max_distance_jump_m"].get<double>() < 1.0);
    CHECK(by[id]["false_stop_s"].get<double>() < 1.0);
  }
  // AND lea's phone is scored from its first sample, the status's first_seen (30 s after her
  // first passing): her two passings before it are a skater's without a phone, the loops'
  // alone, and only they (kai's phone streamed from the start: all his passings are after it)
  for (const char* id : {"kai", "lea"}) REQUIRE(by[id]["phone_since"].is_number());
  const auto first_passing = [&](const char* id) {
    double t = 1e300;
    for (const auto& p : by[id]["passings"]) t = std::min(t, p["t"].get<double>());
    return t;
  };
  CHECK(by["kai"]["phone_since"].get<double>() < first_passing("kai"));
  CHECK(by["kai"]["with_phone"]["n"] == by["kai"]["n"]);
  const auto& lea = by["lea"];
  CHECK(lea["phone_since"].get<double>() > first_passing("lea") + 10);
  CHECK(lea["with_phone"]["n"].get<int>() == lea["n"].get<int>() - 2);
  CHECK(lea["with_phone"]["loops_n"].get<int>() == lea["loops_n"].get<int>() - 2);
  for (const auto& p : lea["passings"])
    if (p["t"].get<double>() < lea["phone_since"].get<double>() && p["along_m"].is_number())
      CHECK(p["source"] == "loops");
  // (1.9 m, 0.23x the loops alone; 3.3 m over all her passings)
  CHECK(lea["with_phone"]["rmse_m"].get<double>() < 3.0);
  CHECK(lea["with_phone"]["rmse_m"].get<double>() < lea["rmse_m"].get<double>());
  CHECK(lea["with_phone"]["ratio"].get<double>() < 0.5);
  // AND the time not fused counts only while her phone streams (16 s before it, 4 s after)
  CHECK(lea["not_fused_moving_s"].get<double>() < 8.0);
}

TEST_CASE(
    "rinknav-bench holdout --gyro-scale, --acc-scale: the same session as a phone a few percent off would "
    "have made it",
    "[tools][holdout]") {
  // GIVEN practice-a, replayed as recorded and as if every phone's gyro, or accelerometer,
  // read 2 % low (the phones' calibration scales multiplied; jon has no phone)
  const auto arena = decompressed("practice-a");
  std::string plain_o, gyro_o, acc_o;
  REQUIRE(holdout_run(arena, {"--json"}, plain_o) == 0);
  REQUIRE(holdout_run(arena, {"--json", "--gyro-scale", "0.98"}, gyro_o) == 0);
  REQUIRE(holdout_run(arena, {"--json", "--acc-scale", "0.98"}, acc_o) == 0);
  const auto plain = nlohmann::json::parse(plain_o), gyro = nlohmann::json::parse(gyro_o),
             acc = nlohmann::json::parse(acc_o);
  CHECK(plain["gyro_scale"] == 1.0);
  CHECK(gyro["gyro_scale"] == 0.98);
  CHECK(gyro["acc_scale"] == 1.0);
  CHECK(acc["acc_scale"] == 0.98);
  REQUIRE(plain["skaters"].size() == 4);
  for (std::size_t i = 0; i < 4; ++i) {
    const auto& p = plain["skaters"][i];
    INFO(p["skater"]);
    REQUIRE(gyro["skaters"][i]["skater"] == p["skater"]);
    if (!p["phone"].get<bool>()) {
      // THEN the skater without a phone is shown as before
      CHECK(gyro["skaters"][i]["passings"] == p["passings"]);
      CHECK(acc["skaters"][i]["passings"] == p["passings"]);
    } else {
      // AND every phone's estimate is another, and each scale another again
      CHECK(gyro["skaters"][i]["passings"] != p["passings"]);
      CHECK(acc["skaters"][i]["passings"] != p["passings"]);
      CHECK(acc["skaters"][i]["passings"] != gyro["skaters"][i]["passings"]);
      // AND the loops alone are not the phone's to change
      CHECK(gyro["skaters"][i]["loops_passings"] == p["loops_passings"]);
    }
  }
  // AND a factor no phone is off by is refused, before any replay
  std::string o;
  CHECK(holdout_run(arena, {"--gyro-scale", "2"}, o) == 2);
  CHECK(holdout_run(arena, {"--acc-scale", "x"}, o) == 2);
}

TEST_CASE("rinknav-bench holdout: a loop taken out of the config is a dead loop, not a skater stopping",
          "[tools][holdout]") {
  // GIVEN practice-a with L4 taken out of its config: its decoder's passings still come and are
  // published, but it is no loop
  const auto arena = without_loop("practice-a", "L4");
  std::string o;
  REQUIRE(holdout_run(arena, {"--json"}, o) == 0);
  const auto r = nlohmann::json::parse(o);
  // THEN it is neither withheld nor scored
  CHECK(r["withheld"] == nlohmann::json({"L1", "L2", "L3", "L6"}));
  for (const auto& s : r["skaters"]) {
    INFO(s["skater"]);
    for (const auto& p : s["passings"]) CHECK(p["loop"] != "L4");
    // AND her passings there place nothing: no one is counted stopped while she goes round
    // (read at station 0, they made segments of any speed: jon, who has no phone, 17 s)
    CHECK(s["false_stop_s"].get<double>() < 1.0);
    CHECK(s["moving_s"].get<double>() > 20.0);  // the base of the figure (the box: 33 s)
  }
}

TEST_CASE("rinknav-bench holdout: a loop more dead, a late EKF held to the speed its turns show", "[tools][holdout]") {
  // GIVEN practice-b with L8 taken out too (four of its eight loops dead): with L3 withheld,
  // kai's first passing is L4, in a curve, 16 s after his pushes; his EKF starts there with the
  // pushes' 7.8 m/s and a tilt 7° off
  const auto kai = holdout_skater(without_loop("practice-b", "L8"), "kai");
  // THEN he is shown better than by the loops alone (1.8 m against 2.9; without the turns'
  // speed his EKF sagged to 0 m/s through the curves while he skated at 12.7, 22.9 m, 7.9 times
  // the loops: this is the check that fails then)
  CHECK(kai["rmse_m"].get<double>() < kai["loops_rmse_m"].get<double>());
  // AND the replay without withholding has him skating throughout (its false-stop figure does
  // not see the withheld replays' sags)
  CHECK(kai["false_stop_s"].get<double>() < 1.0);
}

TEST_CASE("rinknav-bench holdout: a phone silent for 3 s at a curve's end is followed on after it",
          "[tools][holdout]") {
  // GIVEN practice-a with 3 s of hal's datagrams lost as he leaves a curve (60-63 s): his
  // filter coasts over the gap, and his phone turned 55° with the track and left the curve's
  // lean meanwhile
  const auto hal = holdout_skater(without_datagrams("practice-a", "hal-iphone", 60.0, 63.0), "hal");
  // THEN he is still shown well beyond the loops alone (2.6 m against 8.7; with the attitude
  // kept as it was over the gap, the curve's force read along and across the track, he was
  // shown at 20 m/s in the next curve: 10.2 m, worse than the loops, and 20 s not fused)
  CHECK(hal["rmse_m"].get<double>() < 4.0);
  CHECK(hal["ratio"].get<double>() < 0.5);
  CHECK(hal["not_fused_moving_s"].get<double>() < 5.0);
  CHECK(hal["max_station_jump_m"].get<double>() < 20.0);  // 81 m then
}

TEST_CASE("rinknav-bench holdout: a phone that comes on under way holds her straights' pace from the first",
          "[tools][holdout]") {
  // GIVEN practice-a without gus's first 50 s of datagrams: his phone comes on halfway down a
  // straight, its EKF starts late in the curve after it, and its first straight comes before a
  // curve has shown it the direction of travel
  const auto gus = holdout_skater(without_datagrams("practice-a", "gus-iphone", 0.0, 50.0), "gus");
  const auto& phone = gus["with_phone"];
  REQUIRE(phone.is_object());
  // THEN from his phone's first sample he is shown better than by the loops alone (0.8 m against
  // 1.2; with the straight's pace left to the gyro there, his speed ran to 20 m/s along it: 5.7
  // m, 4.6 times the loops)
  CHECK(phone["rmse_m"].get<double>() < phone["loops_rmse_m"].get<double>());
  CHECK(phone["rmse_m"].get<double>() < 2.0);
}

TEST_CASE("rinknav-bench holdout: a phone silent for a second of a standing start gives the start up, not the skater",
          "[tools][holdout]") {
  // GIVEN practice-a with a second of hal's datagrams lost while he pushes off (15-16 s, before
  // his first loop): the speed his pushes gained over it is unknown
  const auto hal = holdout_skater(without_datagrams("practice-a", "hal-iphone", 15.0, 16.0), "hal");
  // THEN he is shown moving at his first scored passing, and followed from there (3.6 m; the
  // pushes integrated over the hole started his EKF at 2.3 m/s for 11.2, and he was shown
  // standing at his first loop: 46 m behind at the next, 12.6 m)
  const auto first_scored = first_scored_passing(hal);
  REQUIRE(first_scored.is_object());
  CHECK(first_scored["speed"].get<double>() > 8.0);
  CHECK(std::abs(first_scored["along_m"].get<double>()) < 15.0);
  CHECK(hal["rmse_m"].get<double>() < 6.0);
}

TEST_CASE("rinknav-bench sensitivity: each parameter at half and twice its value", "[tools][bench]") {
  // GIVEN the consistency section and one short training run per setting
  std::string out, err;
  REQUIRE(run_program({std::string(RINKNAV_BIN_DIR) + "/rinknav-bench", "sensitivity", "--params", "consistency.",
                       "--only", "training", "--duration", "60"},
                      out, err) == 0);
  INFO(out << err);
  // THEN there is the defaults' line and one line per parameter of the section, each with
  // five figures at x0.5 and five at x2 (none of these is 0 or leaves its range)
  std::istringstream lines(out);
  std::string line;
  int params = 0, defaults = 0;
  while (std::getline(lines, line)) {
    if (line.rfind("(all at their defaults)", 0) == 0) ++defaults;
    if (line.rfind("consistency.", 0) != 0) continue;
    ++params;
    double d = 0, f[10];
    char name[64];
    CHECK(std::sscanf(line.c_str(), "%63s %lf | %lf %lf %lf %lf %lf | %lf %lf %lf %lf %lf", name, &d, &f[0], &f[1],
                      &f[2], &f[3], &f[4], &f[5], &f[6], &f[7], &f[8], &f[9]) == 12);
    CHECK(f[0] > 0);  // a position RMSE was measured
  }
  CHECK(defaults == 1);
  CHECK(params == 6);
  // AND a parameter the filter leans on changes the figures (the setting reaches the runs)
  REQUIRE(run_program({std::string(RINKNAV_BIN_DIR) + "/rinknav-bench", "sensitivity", "--params",
                       "ekf.curve_force_sigma_mps2", "--only", "training", "--duration", "60"},
                      out, err) == 0);
  const auto first_figure = [&](const std::string& starts, std::size_t bar) {
    const auto at = out.find(starts);
    REQUIRE(at != std::string::npos);
    std::size_t pos = at;
    for (std::size_t i = 0; i < bar; ++i) pos = out.find('|', pos) + 1;
    return std::stod(out.substr(pos, 8));
  };
  const double at_default = first_figure("(all at their defaults)", 1);
  CHECK((first_figure("ekf.curve_force_sigma_mps2", 1) != at_default ||
         first_figure("ekf.curve_force_sigma_mps2", 2) != at_default));
  // AND a parameter that does not exist is no line at all
  REQUIRE(run_program({std::string(RINKNAV_BIN_DIR) + "/rinknav-bench", "sensitivity", "--params", "nosuch.", "--only",
                       "training", "--duration", "30"},
                      out, err) == 0);
  CHECK(out.find("nosuch.") == std::string::npos);
}

TEST_CASE("rinknav-bench sensitivity --holdout: each parameter judged on a recording we did not generate",
          "[tools][bench][holdout]") {
  // GIVEN practice-b (kai and lea with phones) and one parameter the curves lean on
  const auto arena = decompressed("practice-b");
  const auto sensitivity = [&](const std::string& config) {
    std::string out, err;
    const int rc = run_program({std::string(RINKNAV_BIN_DIR) + "/rinknav-bench", "sensitivity", "--params",
                                "ekf.curve_force_sigma_mps2", "--holdout", arena.jsonl, "--config", config},
                               out, err);
    INFO(out << err);
    REQUIRE(rc == 0);
    return out;
  };
  const std::string out = sensitivity(arena.config);
  INFO(out);
  // One line's cells: each setting's "sum | kai x lea y".
  struct cell {
    double sum_m = NAN;
    std::map<std::string, double> rmse_m;
  };
  const auto cells_of = [&](const std::string& text, const std::string& starts) {
    std::istringstream lines(text);
    std::string line;
    while (std::getline(lines, line))
      if (line.rfind(starts, 0) == 0) break;
    REQUIRE(line.rfind(starts, 0) == 0);
    std::vector<cell> cells;
    std::size_t at = line.find('|');
    while (at != std::string::npos && at + 1 < line.size()) {
      const std::size_t bar = line.find('|', at + 1);
      if (bar == std::string::npos) break;
      cell c;
      c.sum_m = std::stod(line.substr(at + 1, bar - at - 1));
      const std::size_t end = line.find('|', bar + 1);
      std::istringstream each(line.substr(bar + 1, end == std::string::npos ? std::string::npos : end - bar - 1));
      std::string who;
      double v = 0;
      while (each >> who >> v) c.rmse_m[who] = v;
      cells.push_back(c);
      at = end;
    }
    return cells;
  };
  // THEN the defaults' line has every phone's figure, the same as rinknav-bench holdout's,
  // and their sum
  const auto defaults = cells_of(out, "(all at their defaults)");
  REQUIRE(defaults.size() == 1);
  const auto r = holdout_of("practice-b");
  REQUIRE(defaults[0].rmse_m.size() == 2);
  double sum_m = 0;
  for (const auto& s : r["skaters"]) {
    INFO(s["skater"]);
    REQUIRE(defaults[0].rmse_m.count(s["skater"]) == 1);
    CHECK(defaults[0].rmse_m.at(s["skater"]) == Approx(s["rmse_m"].get<double>()).margin(0.006));
    sum_m += defaults[0].rmse_m.at(s["skater"]);
  }
  CHECK(defaults[0].sum_m == Approx(sum_m).margin(0.02));
  // AND the parameter's line has both settings, and they reach the replays (kai's curves
  // lean on the cross-track force: at either setting his figure moves)
  const auto varied = cells_of(out, "ekf.curve_force_sigma_mps2");
  REQUIRE(varied.size() == 2);
  for (const auto& c : varied) {
    REQUIRE(c.rmse_m.size() == 2);
    CHECK(c.rmse_m.at("kai") != Approx(defaults[0].rmse_m.at("kai")).margin(0.01));
  }
  // AND the setting is varied from the config's own tuning: at twice the default there, its
  // defaults are the plain config's x2 and its x0.5 the plain defaults (and a skater of the
  // config who is not in the session, as at a rink, is no figure and no NaN in the sum)
  auto cfg = nlohmann::json::parse(std::ifstream(arena.config));
  cfg["fusion"]["ekf"]["curve_force_sigma_mps2"] = 0.9;
  cfg["skaters"].push_back({{"id", "zed"}, {"name", "Zed"}, {"transponder", 8299999}, {"imu_device", "zed-phone"}});
  const auto tuned = (arena.dir / "tuned.config.json").string();
  std::ofstream(tuned) << cfg.dump();
  const std::string out_tuned = sensitivity(tuned);
  INFO(out_tuned);
  const auto tuned_defaults = cells_of(out_tuned, "(all at their defaults)");
  const auto tuned_varied = cells_of(out_tuned, "ekf.curve_force_sigma_mps2");
  REQUIRE(tuned_defaults.size() == 1);
  REQUIRE(tuned_varied.size() == 2);
  CHECK(tuned_defaults[0].rmse_m == varied[1].rmse_m);
  CHECK(tuned_varied[0].rmse_m == defaults[0].rmse_m);
  CHECK(tuned_defaults[0].sum_m == Approx(varied[1].sum_m));
  // AND a recording or config that cannot be read is a clear error, exit code 2
  std::string o, e;
  CHECK(run_program({std::string(RINKNAV_BIN_DIR) + "/rinknav-bench", "sensitivity", "--holdout", arena.jsonl,
                     "--config", (arena.dir / "nosuch.json").string()},
                    o, e) == 2);
  CHECK(e.find("nosuch.json") != std::string::npos);
  CHECK(run_program({std::string(RINKNAV_BIN_DIR) + "/rinknav-bench", "sensitivity", "--holdout",
                     (arena.dir / "nosuch.jsonl").string(), "--config", arena.config},
                    o, e) == 2);
  CHECK(e.find("nosuch.jsonl") != std::string::npos);
  CHECK(run_program({std::string(RINKNAV_BIN_DIR) + "/rinknav-bench", "sensitivity", "--holdout", arena.jsonl}, o, e) ==
        2);
  CHECK(e.find("--holdout SESSION needs --config CONFIG") != std::string::npos);
}
