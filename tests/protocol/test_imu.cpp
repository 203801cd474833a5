#include <algorithm>
#include "protocol/imu.hpp"

#include <catch2/catch.hpp>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "protocol/time_parse.hpp"
#include "support/schema_check.hpp"

using namespace rinknav::protocol;
using Catch::Matchers::WithinAbs;

namespace {

const std::string data_dir = RINKNAV_TEST_DATA;

std::vector<imu_sample> parse_all_json(std::string_view text, std::vector<errc>* errors = nullptr) {
  std::vector<imu_sample> out;
  while (!text.empty()) {
    imu_sample s;
    errc st;
    auto n = parse_imu_json(text, s, st);
    text.remove_prefix(std::max<std::size_t>(n, 1));
    if (st == errc::ok)
      out.push_back(s);
    else if (st != errc::need_more && errors)
      errors->push_back(st);
  }
  return out;
}

std::vector<imu_sample> parse_all_csv(sensorlog_csv_parser& p, std::string_view text,
                                      std::vector<errc>* errors = nullptr) {
  std::vector<imu_sample> out;
  while (!text.empty()) {
    imu_sample s;
    errc st;
    auto n = p.parse(text, s, st);
    text.remove_prefix(n);
    if (st == errc::ok)
      out.push_back(s);
    else if (st != errc::need_more && errors)
      errors->push_back(st);
  }
  return out;
}

}  // namespace

TEST_CASE("SensorLog JSON: the DISPEL iPhone export (string values, sparse keys)", "[protocol][imu]") {
  // newcastleuniversity/DISPEL example.json (MIT): a JSON array of 3 records, values strings.
  const auto text = rinknav::test::read_file(data_dir + "/DISPEL/example.json");
  std::vector<errc> errors;
  auto samples = parse_all_json(text, &errors);
  CHECK(errors.empty());
  REQUIRE(samples.size() == 3);
  const auto& s = samples[0];
  CHECK(s.device.view() == "example");
  REQUIRE(s.has_acc);
  CHECK_THAT(s.acc_time_s, WithinAbs(29395.294288, 1e-9));
  // iOS −specific force in G → specific force in m/s² (phone at rest, tilted screen up).
  CHECK_THAT(s.specific_force_mps2[0], WithinAbs(0.001556 * standard_gravity_mps2, 1e-9));
  CHECK_THAT(s.specific_force_mps2[1], WithinAbs(0.540878 * standard_gravity_mps2, 1e-9));
  CHECK_THAT(s.specific_force_mps2[2], WithinAbs(0.891479 * standard_gravity_mps2, 1e-9));
  const double g = std::hypot(s.specific_force_mps2[0], s.specific_force_mps2[1], s.specific_force_mps2[2]);
  CHECK_THAT(g, WithinAbs(9.81, 0.6));  // handheld, nearly still: |f| = 1.04 g
  REQUIRE(s.has_gyro);
  CHECK_THAT(s.gyro_time_s, WithinAbs(29395.293038, 1e-9));
  CHECK_THAT(s.rate_rad_s[0], WithinAbs(0.054116, 1e-12));
  REQUIRE(s.wall_time_us);
  CHECK(*s.wall_time_us == 1588662689596000);  // 2020-05-05 09:11:29.596 +0200
  CHECK(s.attitude_xyzw.has_value());
  REQUIRE(s.gravity_mps2.has_value());
  // CoreMotion gravity agrees with the accelerometer at rest (both as specific force).
  CHECK_THAT((*s.gravity_mps2)[2], WithinAbs(s.specific_force_mps2[2], 0.6));
  CHECK(samples[1].acc_time_s > samples[0].acc_time_s);
}

TEST_CASE("SensorLog JSON: numbers or strings, several records per datagram", "[protocol][imu]") {
  const std::string one_number =
      R"({"accelerometerTimestamp_sinceReboot":100.01,"accelerometerAccelerationX":0,"accelerometerAccelerationY":0,)"
      R"("accelerometerAccelerationZ":-1,"deviceID":"ada-iphone"})";
  const std::string one_string =
      R"({"accelerometerTimestamp_sinceReboot":"100.02","accelerometerAccelerationX":"0","accelerometerAccelerationY":"0",)"
      R"("accelerometerAccelerationZ":"-1.0","gyroTimestamp_sinceReboot":"100.02","gyroRotationX":"0.1","gyroRotationY":"-0.2","gyroRotationZ":"0.3","deviceID":"ada-iphone"})";
  for (const std::string& sep : {std::string("\n"), std::string(""), std::string("\r\n"), std::string(" ")}) {
    auto samples = parse_all_json(one_number + sep + one_string + sep);
    REQUIRE(samples.size() == 2);
    // −1 G in iOS z = screen up at rest = +9.80665 m/s² specific force.
    CHECK_THAT(samples[0].specific_force_mps2[2], WithinAbs(standard_gravity_mps2, 1e-12));
    CHECK_FALSE(samples[0].has_gyro);
    CHECK(samples[1].has_gyro);
    CHECK_THAT(samples[1].rate_rad_s[1], WithinAbs(-0.2, 1e-12));
    CHECK(samples[1].device.view() == "ada-iphone");
  }
}

TEST_CASE("SensorLog JSON: bad records are reported and the next one is read", "[protocol][imu]") {
  // Legend: each row is a datagram; `good` records must come out, `errors` in order.
  struct row {
    const char* legend;
    std::string text;
    std::size_t good;
    std::vector<errc> errors;
  };
  const std::string good =
      R"({"gyroTimestamp_sinceReboot":"5","gyroRotationX":"0","gyroRotationY":"0","gyroRotationZ":"0"})";
  std::vector<row> table = {
      {"truncated then good", R"({"accelerometerTimestamp_sinceReboot":"1","accel)" + good, 1, {errc::bad_json}},
      {"no imu keys", R"({"batteryLevel":"0.79"})" + good, 1, {errc::missing_field}},
      {"not a number",
       R"({"gyroTimestamp_sinceReboot":"abc","gyroRotationX":"0","gyroRotationY":"0","gyroRotationZ":"0"})",
       0,
       {errc::bad_value}},
      {"nan is not a value",
       R"({"gyroTimestamp_sinceReboot":"1","gyroRotationX":"nan","gyroRotationY":"0","gyroRotationZ":"0"})",
       0,
       {errc::bad_value}},
      {"null is missing",
       R"({"gyroTimestamp_sinceReboot":"1","gyroRotationX":null,"gyroRotationY":"0","gyroRotationZ":"0"})",
       0,
       {errc::missing_field}},
      {"-9999 is missing",
       R"({"gyroTimestamp_sinceReboot":"1","gyroRotationX":"-9999","gyroRotationY":"0","gyroRotationZ":"0"})",
       0,
       {errc::missing_field}},
      {"binary junk", std::string("\x01\x02\xff", 3) + good, 1, {errc::bad_json}},
      {"nested objects are skipped",
       R"({"x":{"a":[1,{"b":2}]},"gyroTimestamp_sinceReboot":"5","gyroRotationX":"0","gyroRotationY":"0","gyroRotationZ":"0"})",
       1,
       {}},
  };
  for (const auto& t : table) {
    INFO(t.legend);
    std::vector<errc> errors;
    auto samples = parse_all_json(t.text, &errors);
    CHECK(samples.size() == t.good);
    CHECK(errors == t.errors);
  }
}

TEST_CASE("SensorLog CSV: columns by name with units, any order, any case", "[protocol][imu]") {
  sensorlog_csv_parser p;
  const std::string text =
      "deviceID(txt),gyroRotationZ(rad/s),accelerometerAccelerationZ(G),ACCELEROMETERACCELERATIONX(G),"
      "accelerometerAccelerationY(G),accelerometerTimestamp_sinceReboot(s),gyroTimestamp_sinceReboot(s),"
      "gyroRotationX(rad/s),gyroRotationY(rad/s),locationCourse(°),loggingTime(txt)\n"
      "box,0.5,-1,0.25,-1,200.5,200.49,0.1,0.2,-1,2025-04-20T10:22:12.791-04:00\n"
      "box,0.5,-1,0.25,null,200.51,200.49,0.1,0.2,-1,2025-03-26T11:37:01.039Z\n";
  std::vector<errc> errors;
  auto samples = parse_all_csv(p, text, &errors);
  REQUIRE(samples.size() == 2);
  CHECK(p.has_header());
  const auto& s = samples[0];
  CHECK(s.device.view() == "box");
  CHECK(s.format == imu_format::sensorlog_csv);
  CHECK_THAT(s.acc_time_s, WithinAbs(200.5, 1e-12));
  CHECK_THAT(s.specific_force_mps2[0], WithinAbs(-0.25 * standard_gravity_mps2, 1e-12));
  // −1 G is a value in an acceleration column (it is "missing" only for course/accuracy).
  CHECK_THAT(s.specific_force_mps2[1], WithinAbs(standard_gravity_mps2, 1e-12));
  CHECK_THAT(s.rate_rad_s[2], WithinAbs(0.5, 1e-12));
  CHECK(*s.wall_time_us == 1745158932791000);
  // Second row: Y is null, so the accelerometer reading is incomplete; the gyro still counts.
  CHECK_FALSE(samples[1].has_acc);
  CHECK(samples[1].has_gyro);
  CHECK(*samples[1].wall_time_us == 1742989021039000);
}

TEST_CASE("SensorLog CSV: a missed header is said, then lines wait for one", "[protocol][imu]") {
  sensorlog_csv_parser p;
  std::vector<errc> errors;
  auto samples = parse_all_csv(p, "1,2,3\n4,5,6\n", &errors);
  CHECK(samples.empty());
  CHECK(errors == std::vector<errc>{errc::no_header, errc::no_header});
  samples =
      parse_all_csv(p,
                    "gyroTimestamp_sinceReboot(s),gyroRotationX(rad/s),gyroRotationY(rad/s),gyroRotationZ(rad/s)\n"
                    "10,0,0,1\n10,0,0,1,5\n",
                    &errors);
  CHECK(samples.size() == 1);
  CHECK(errors.back() == errc::bad_csv);  // column count differs from the header's
}

TEST_CASE("SensorLog CSV: a headerless line of the iPhone layout is read by column count", "[protocol][imu]") {
  // 82 columns, the SensorLog v5 iPhone layout: accelerometer at columns 20..23, gyro 24..27,
  // deviceID at 75.
  std::vector<std::string> cols(82, "0");
  cols[0] = "2025-04-20T10:22:12.791-04:00";
  cols[20] = "112249.46";
  cols[21] = "0.1";
  cols[22] = "-0.3";
  cols[23] = "-0.8";
  cols[24] = "112249.43";
  cols[25] = "-0.007";
  cols[26] = "0.3";
  cols[27] = "-0.2";
  cols[75] = "my_iOS_device";
  std::string line;
  for (std::size_t i = 0; i < cols.size(); ++i) line += (i ? "," : "") + cols[i];
  sensorlog_csv_parser p;
  imu_sample s;
  REQUIRE(p.parse_line(line, s) == errc::ok);
  CHECK(p.layout_guessed());
  CHECK(s.device.view() == "my_iOS_device");
  CHECK_THAT(s.specific_force_mps2[2], WithinAbs(0.8 * standard_gravity_mps2, 1e-12));
  CHECK_THAT(s.rate_rad_s[1], WithinAbs(0.3, 1e-12));
}

TEST_CASE("Native IMU format: m/s² and rad/s as sent, validated against its schema", "[protocol][imu]") {
  const std::string text =
      R"({"device":"polar-7","t":12.5,"acc":[0.1,-0.2,9.8],"gyro":[0.01,0.02,-0.03],"wall_time":1765650000.25})";
  const auto schema = rinknav::test::load_json_file(std::string(RINKNAV_SCHEMA_DIR) + "/native-imu.schema.json");
  CHECK(rinknav::test::schema_violation(schema, nlohmann::json::parse(text)).empty());
  auto samples = parse_all_json(text);
  REQUIRE(samples.size() == 1);
  CHECK(samples[0].format == imu_format::native);
  CHECK(samples[0].device.view() == "polar-7");
  CHECK(samples[0].specific_force_mps2 == std::array<double, 3>{0.1, -0.2, 9.8});
  CHECK(samples[0].rate_rad_s == std::array<double, 3>{0.01, 0.02, -0.03});
  CHECK(*samples[0].wall_time_us == 1765650000250000);
  std::vector<errc> errors;
  parse_all_json(R"({"device":"x","t":1,"acc":[1,2]})", &errors);
  CHECK(errors == std::vector<errc>{errc::bad_value});
  errors.clear();
  parse_all_json(R"({"device":"x","acc":[1,2,3]})", &errors);
  CHECK(errors == std::vector<errc>{errc::missing_field});
}

TEST_CASE("Duplicate per-sensor timestamps are dropped", "[protocol][imu]") {
  imu_dedup d;
  imu_sample a;
  a.has_acc = a.has_gyro = true;
  a.acc_time_s = 1.00;
  a.gyro_time_s = 0.99;
  CHECK(d.accept(a));
  imu_sample b = a;
  b.acc_time_s = 1.01;  // new accelerometer, repeated gyro
  CHECK(d.accept(b));
  CHECK(b.has_acc);
  CHECK_FALSE(b.has_gyro);
  imu_sample c = b;
  c.has_gyro = true;
  CHECK_FALSE(d.accept(c));  // both repeated
}

TEST_CASE("Wall-clock strings of SensorLog and AMMC", "[protocol][time]") {
  CHECK(parse_datetime_us("2020-05-05 09:11:29.596 +0200") == 1588662689596000);
  CHECK(parse_datetime_us("2025-04-20T10:22:12.791-04:00") == 1745158932791000);
  CHECK(parse_datetime_us("2025-03-26T11:37:01.039Z") == 1742989021039000);
  CHECK(parse_datetime_us("2025-10-30 20:24:21.817733 +00:00") == 1761855861817733);
  CHECK(parse_datetime_us("2025-10-30 20:24:21.817733 UTC") == 1761855861817733);
  CHECK(parse_datetime_us("2025-10-30 22:24:21.817733 +02") == 1761855861817733);
  CHECK_FALSE(parse_datetime_us("2025-13-30 20:24:21"));
  CHECK_FALSE(parse_datetime_us("yesterday"));
  CHECK_FALSE(parse_datetime_us("2025-10-30 20:24:21 +0x00"));
}

TEST_CASE("Datagram kind is decided on content", "[protocol][imu]") {
  CHECK(classify_datagram(" {\"a\":1}") == datagram_kind::json);
  CHECK(classify_datagram("[{}]") == datagram_kind::json);
  CHECK(classify_datagram("1,2,3") == datagram_kind::csv);
  CHECK(classify_datagram("hello") == datagram_kind::unknown);
}

// Real SensorLog CSV files whose licence does not allow shipping them (good-vibrations bike
// ride, Apple Watch walk/run): checked only when RINKNAV_EXTRA_DATA names the folder that
// holds them (README, "Tests on unshippable captures").
TEST_CASE("SensorLog CSV: real iPhone and Apple Watch files when available", "[protocol][imu][extra]") {
  const char* extra = std::getenv("RINKNAV_EXTRA_DATA");
  if (!extra) {
    WARN("RINKNAV_EXTRA_DATA not set: real CSV files not checked");
    return;
  }
  namespace fs = std::filesystem;
  struct file_case {
    std::string path;
    std::size_t min_samples;
    double rate_hz;
  };
  const std::vector<file_case> files = {
      {std::string(extra) + "/imu/good-vibrations/2025-04-20_10_22_12_my_iOS_device_SAMPLE.csv", 990, 30.8},
      {std::string(extra) + "/imu/Apple-Watch-Signal-Analysis/2023-11-06_09_24_37_Apple Watch.csv", 1780, 50.2},
  };
  for (const auto& f : files) {
    INFO(f.path);
    REQUIRE(fs::exists(f.path));
    sensorlog_csv_parser p;
    std::vector<errc> errors;
    auto samples = parse_all_csv(p, rinknav::test::read_file(f.path), &errors);
    CHECK(errors.empty());
    std::vector<double> norms;
    for (const auto& s : samples) {
      if (!s.has_acc) continue;
      norms.push_back(std::hypot(s.specific_force_mps2[0], s.specific_force_mps2[1], s.specific_force_mps2[2]));
    }
    const std::size_t with_acc = norms.size();
    CHECK(with_acc >= f.min_samples);
    // The median |f| is near 1 g for a bike ride and a wrist on a run (whose mean is 1.8 g:
    // arm swings), which proves the G -> m/s² conversion whatever the motion.
    std::nth_element(norms.begin(), norms.begin() + norms.size() / 2, norms.end());
    CHECK_THAT(norms[norms.size() / 2], WithinAbs(10.4, 1.5));
    const double span = samples.back().acc_time_s - samples.front().acc_time_s;
    CHECK_THAT(with_acc / span, WithinAbs(f.rate_hz, 2.0));
  }
}
