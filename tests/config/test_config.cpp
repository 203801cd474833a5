#include "config/config.hpp"

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include "support/schema_check.hpp"

using namespace rinknav;

namespace {
/// Parses a config and returns the error line ("" if it was accepted).
std::string error_of(const nlohmann::json& j) {
  std::string err;
  auto c = config::parse(j.dump(), err);
  return c ? "" : err;
}
nlohmann::json base() {
  return nlohmann::json::parse(R"({
    "listen": {"http": "127.0.0.1:0", "imu_udp": "127.0.0.1:0", "bridge_tcp": "127.0.0.1:0"},
    "rink": {"name": "Test", "straight_m": 110.43, "inner_radius_m": 26.0, "lane_width_m": 4.0},
    "loops": [{"name": "finish", "s_m": 3.0, "decoder": "d1"}],
    "decoders": [{"id": "d1", "host": "127.0.0.1", "port": 5403, "decoder_id": 786640}],
    "skaters": [{"id": "s1", "name": "Ada", "transponder": 102758186, "imu_device": "ada-iphone"},
                {"id": "s2", "name": "Bo", "transponder": 5}],
    "record_dir": "sessions"})");
}
}  // namespace

TEST_CASE("The shipped Sørmarka config loads", "[config]") {
  std::string err;
  auto c = config::load(std::string(RINKNAV_SOURCE_DIR) + "/config/sormarka.json", err);
  INFO(err);
  REQUIRE(c);
  CHECK(c->rink.name == "Sørmarka Arena");
  CHECK(c->loops.size() == 5);
  CHECK(c->loops[3].name == "mid north curve");
  // The mid-curve loop sits at the apex of the first curve: straight + quarter lap of the curve.
  CHECK_THAT(c->loops[3].s_m, Catch::Matchers::WithinAbs(110.43 + 3.14159265 * 26.5 / 2, 0.01));
  CHECK_THAT(config::lap_length_m(c->rink), Catch::Matchers::WithinAbs(387.36, 0.01));
  // The demo's third skater is the study's pushed box.
  CHECK(c->skaters[2].carrier == config::carrier::box);
  CHECK(c->skaters[0].carrier == config::carrier::skater);
}

TEST_CASE("Config defaults and values", "[config]") {
  std::string err;
  auto c = config::parse(base().dump(), err);
  REQUIRE(c);
  CHECK(c->listen.http.port == 0);
  CHECK(c->decoders[0].port == 5403);
  CHECK(c->decoders[0].decoder_id == 786640u);
  CHECK(c->skaters[1].name == "Bo");
  CHECK_FALSE(c->skaters[1].imu_device);
  // The rink's dimensions as given (not the defaults): an ISU rink with 3.5 m lanes
  auto rink = base();
  rink["rink"] = {{"name", "Ice"}, {"straight_m", 111.94}, {"inner_radius_m", 25.0}, {"lane_width_m", 3.5}};
  auto r = config::parse(rink.dump(), err);
  REQUIRE(r);
  CHECK(r->rink.name == "Ice");
  CHECK(r->rink.straight_m == 111.94);
  CHECK(r->rink.inner_radius_m == 25.0);
  CHECK(r->rink.lane_width_m == 3.5);
  auto minimal = config::parse(R"({})", err);
  REQUIRE(minimal);
  CHECK(minimal->listen.imu_udp.port == 56204);
  CHECK(minimal->record_dir == "sessions");
  CHECK_FALSE(minimal->mqtt);
  // MQTT: the topic and the client id from the rink's name unless given
  auto m = base();
  m["rink"]["name"] = "Sørmarka Arena";
  m["mqtt"] = {{"url", "mqtt://broker.example"}};
  auto mq = config::parse(m.dump(), err);
  REQUIRE(mq);
  REQUIRE(mq->mqtt);
  CHECK(mq->mqtt->host == "broker.example");
  CHECK(mq->mqtt->port == 1883);
  CHECK(mq->mqtt->topic == "rinknav/sormarka-arena");
  CHECK(mq->mqtt->client_id == "rinknavd-sormarka-arena");
  CHECK(mq->mqtt->rate_hz == 5);
  m["mqtt"] = {{"url", "mqtt://[::1]:1884"}, {"topic", "federation/oslo"}, {"rate_hz", 2}};
  mq = config::parse(m.dump(), err);
  REQUIRE(mq);
  CHECK(mq->mqtt->host == "::1");
  CHECK(mq->mqtt->port == 1884);
  CHECK(mq->mqtt->topic == "federation/oslo");
  // A phone's calibration: what is not given is no correction (the gyro's scale among it)
  auto cal = base();
  cal["skaters"][0]["imu_calibration"] = {{"acc_offset_mps2", {0.1, 0, 0}}, {"gyro_scale", {1.01, 0.99, 1.02}}};
  auto k = config::parse(cal.dump(), err);
  REQUIRE(k);
  REQUIRE(k->skaters[0].calibration);
  CHECK(k->skaters[0].calibration->acc_offset_mps2[0] == 0.1);
  CHECK(k->skaters[0].calibration->acc_scale == std::array<double, 3>{1, 1, 1});
  CHECK(k->skaters[0].calibration->gyro_offset_rad_s == std::array<double, 3>{0, 0, 0});
  CHECK(k->skaters[0].calibration->gyro_scale == std::array<double, 3>{1.01, 0.99, 1.02});
}

TEST_CASE("Config errors name the JSON path and why", "[config]") {
  struct row {
    const char* change;
    std::function<void(nlohmann::json&)> edit;
    std::string error;
  };
  std::vector<row> table = {
      {"string transponder", [](auto& j) { j["skaters"][1]["transponder"] = "5"; },
       "config: skaters[1].transponder: expected an integer"},
      {"negative transponder", [](auto& j) { j["skaters"][1]["transponder"] = -5; },
       "config: skaters[1].transponder: must not be negative"},
      {"typo", [](auto& j) { j["skaters"][0]["transpondr"] = 1; }, "config: skaters[0].transpondr: unknown key"},
      {"top-level typo", [](auto& j) { j["record_directory"] = "x"; }, "config: record_directory: unknown key"},
      {"bad endpoint", [](auto& j) { j["listen"]["http"] = "8080"; },
       "config: listen.http: expected \"HOST:PORT\" (got \"8080\")"},
      {"loop off the lap", [](auto& j) { j["loops"][0]["s_m"] = 500; },
       "config: loops[0].s_m: must be between 0 and 387.364 (got 500)"},
      {"unknown decoder", [](auto& j) { j["loops"][0]["decoder"] = "d9"; },
       "config: loops[0].decoder: no decoder with id \"d9\""},
      {"radius type", [](auto& j) { j["rink"]["inner_radius_m"] = "26"; },
       "config: rink.inner_radius_m: expected a number"},
      {"allow list with a bad network",
       [](auto& j) {
         j["listen"]["allow"]["http"] = {"10.0.0.0/8", "10.0.0/33"};
       },
       "config: listen.allow.http[1]: expected \"ADDRESS[/BITS]\" such as \"10.20.0.0/16\" (got \"10.0.0/33\")"},
      {"allow list prefix too long", [](auto& j) { j["listen"]["allow"]["imu_udp"] = {"10.0.0.0/33"}; },
       "config: listen.allow.imu_udp[0]: expected \"ADDRESS[/BITS]\" such as \"10.20.0.0/16\" (got \"10.0.0.0/33\")"},
      {"empty allow list", [](auto& j) { j["listen"]["allow"]["bridge_tcp"] = nlohmann::json::array(); },
       "config: listen.allow.bridge_tcp: empty: nobody could connect (leave it out to allow any)"},
      {"allow list for no port", [](auto& j) { j["listen"]["allow"]["udp"] = {"10.0.0.0/8"}; },
       "config: listen.allow.udp: unknown key"},
      {"negative retention", [](auto& j) { j["record_keep_days"] = -1; },
       "config: record_keep_days: must be between 0 and 36500 (got -1)"},
      {"mqtt without url", [](auto& j) { j["mqtt"] = nlohmann::json::object(); }, "config: mqtt.url: required"},
      {"a skater id that is no MQTT topic level",
       [](auto& j) {
         j["mqtt"] = {{"url", "mqtt://broker"}};
         j["skaters"][1]["id"] = "juniors/bo";
       },
       "config: skaters[1].id: contains / + or #, which an MQTT topic level cannot (mqtt is set)"},
      {"mqtt url of another scheme", [](auto& j) { j["mqtt"]["url"] = "tcp://broker:1883"; },
       "config: mqtt.url: expected mqtt://HOST[:PORT]"},
      {"mqtt url with a bad port", [](auto& j) { j["mqtt"]["url"] = "mqtt://broker:99999"; },
       "config: mqtt.url: expected mqtt://HOST[:PORT] with a port of 1 to 65535"},
      {"mqtt wildcard topic",
       [](auto& j) {
         j["mqtt"] = {{"url", "mqtt://broker"}, {"topic", "rinks/#"}};
       },
       "config: mqtt.topic: a topic prefix: no wildcards (# +), no leading or trailing /"},
      {"mqtt rate",
       [](auto& j) {
         j["mqtt"] = {{"url", "mqtt://broker"}, {"rate_hz", 100}};
       },
       "config: mqtt.rate_hz: must be between 1 and 25 (got 100)"},
      {"short token", [](auto& j) { j["listen"]["token"] = "secret"; },
       "config: listen.token: must be 16 to 128 characters"},
      {"token with a space", [](auto& j) { j["listen"]["token"] = "correct horse battery"; },
       "config: listen.token: only letters, digits and - . _ ~"},
      {"token a URL would encode", [](auto& j) { j["listen"]["token"] = "arena+token/2026=ok"; },
       "config: listen.token: only letters, digits and - . _ ~"},
      {"long device id", [](auto& j) { j["skaters"][0]["imu_device"] = std::string(64, 'x'); },
       "config: skaters[0].imu_device: longer than 63 bytes"},
      {"control character in a name", [](auto& j) { j["loops"][0]["name"] = "L\n1"; },
       "config: loops[0].name: contains a control character"},
      {"long decoder id", [](auto& j) { j["decoders"][0]["id"] = std::string(70, 'd'); },
       "config: decoders[0].id: longer than 63 bytes"},
      {"duplicate skater", [](auto& j) { j["skaters"][1]["id"] = "s1"; },
       "config: skaters[1].id: duplicate skater id \"s1\""},
      {"duplicate transponder", [](auto& j) { j["skaters"][1]["transponder"] = 102758186; },
       "config: skaters[1].transponder: transponder already assigned"},
      {"skater with nothing", [](auto& j) { j["skaters"][1].erase("transponder"); },
       "config: skaters[1]: needs \"transponder\" and/or \"imu_device\""},
      {"decoder with nothing",
       [](auto& j) {
         j["decoders"][0].erase("host");
         j["decoders"][0].erase("decoder_id");
       },
       "config: decoders[0]: needs \"host\" (server dials it) or \"decoder_id\" (bridged records)"},
      {"port range", [](auto& j) { j["decoders"][0]["port"] = 70000; },
       "config: decoders[0].port: must be at most 65535"},
      {"calibration scale",
       [](auto& j) {
         j["skaters"][0]["imu_calibration"] = {{"acc_scale", {1, 1, 3}}};
       },
       "config: skaters[0].imu_calibration.acc_scale: scale must be between 0.5 and 1.5"},
      {"gyro calibration scale",
       [](auto& j) {
         j["skaters"][0]["imu_calibration"] = {{"gyro_scale", {1, 0.2, 1}}};
       },
       "config: skaters[0].imu_calibration.gyro_scale: scale must be between 0.5 and 1.5"},
      {"unknown carrier", [](auto& j) { j["skaters"][0]["carrier"] = "sled"; },
       "config: skaters[0].carrier: expected \"skater\" or \"box\" (got \"sled\")"},
      {"carrier type", [](auto& j) { j["skaters"][0]["carrier"] = 1; },
       "config: skaters[0].carrier: expected a string"},
      {"skaters not an array", [](auto& j) { j["skaters"] = 1; }, "config: skaters: expected an array"},
      {"fusion section typo",
       [](auto& j) {
         j["fusion"] = {{"stil", {{"rest_us", 1}}}};
       },
       "config: fusion.stil: unknown key"},
      {"fusion key typo",
       [](auto& j) {
         j["fusion"] = {{"still", {{"rest_s", 1}}}};
       },
       "config: fusion.still.rest_s: unknown key"},
      {"fusion out of range",
       [](auto& j) {
         j["fusion"] = {{"ekf", {{"passing_gate_sigma", 0.5}}}};
       },
       "config: fusion.ekf.passing_gate_sigma: must be between 1 and 100 (got 0.5)"},
      {"fusion integer",
       [](auto& j) {
         j["fusion"] = {{"still", {{"rest_us", 1.5e6}}}};
       },
       "config: fusion.still.rest_us: expected an integer"},
      {"fusion type",
       [](auto& j) {
         j["fusion"] = {{"turn", {{"landmark_sigma_m", "0.7"}}}};
       },
       "config: fusion.turn.landmark_sigma_m: expected a number"},
  };
  for (const auto& t : table) {
    INFO(t.change);
    auto j = base();
    t.edit(j);
    CHECK(error_of(j) == t.error);
  }
  std::string err;
  CHECK_FALSE(config::parse("{\"listen\": ", err));
  CHECK(err.rfind("config: (syntax): invalid JSON at byte", 0) == 0);
  CHECK_FALSE(config::load("/nonexistent/rinknav.json", err));
  CHECK(err == "config: /nonexistent/rinknav.json: cannot be read");
}

TEST_CASE("Config: the fusion section sets the estimator's parameters by name", "[config]") {
  // GIVEN every parameter of params.hpp set in the config to a value of its own range
  // (its minimum), which no default has
  nlohmann::json j = base();
  fusion::params defaults;
  std::size_t differing = 0;
  fusion::visit_params(defaults, [&](const char* section, const char* key, auto& value, auto min, auto) {
    j["fusion"][section][key] = min;
    if (value != min) ++differing;
  });
  std::string err;
  const auto c = config::parse(j.dump(), err);
  REQUIRE(c);
  // THEN each one reaches the estimator's parameters under its own name
  std::size_t set = 0, total = 0;
  fusion::params loaded = c->fusion;
  fusion::visit_params(loaded, [&](const char* section, const char* key, auto& value, auto min, auto) {
    ++total;
    if (value == min)
      ++set;
    else
      UNSCOPED_INFO(section << "." << key << " not set");
  });
  CHECK(set == total);
  CHECK(differing > 100);
  // AND a config without the section keeps the defaults
  const auto plain = config::parse(base().dump(), err);
  REQUIRE(plain);
  CHECK(plain->fusion.ekf.passing_gate_sigma == defaults.ekf.passing_gate_sigma);
  CHECK(plain->fusion.still.rest_us == defaults.still.rest_us);
}

TEST_CASE("Config: text that is not JSON is refused by where it breaks, never thrown", "[config]") {
  std::string err;
  CHECK_FALSE(config::parse(R"({"rink": {"name": "T",})", err));
  CHECK(err == "config: (syntax): invalid JSON at byte 23");  // the "}" after the comma
  // A number beyond a double threw nlohmann's out_of_range through parse() (fuzz_config found it)
  CHECK_FALSE(config::parse(R"({"record_keep_gb": 888e888888})", err));
  CHECK(err == "config: (syntax): a number too large for a double");
}

TEST_CASE("Config: allow lists match their networks, IPv4 and IPv6, and nothing else", "[config][security]") {
  auto j = base();
  j["listen"]["allow"]["http"] = {"192.168.10.0/24", "10.1.2.3", "fd00::/8"};
  j["listen"]["token"] = "0123456789abcdef-arena";
  std::string err;
  const auto c = config::parse(j.dump(), err);
  INFO(err);
  REQUIRE(c);
  CHECK(c->listen.token == "0123456789abcdef-arena");
  CHECK(c->listen.allow_imu_udp.networks.empty());
  const auto v4 = [](std::uint8_t a, std::uint8_t b, std::uint8_t cc, std::uint8_t d) {
    return std::array<std::uint8_t, 16>{0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0xff, 0xff, a, b, cc, d};
  };
  const auto& allow = c->listen.allow_http;
  CHECK(allow.allows(v4(192, 168, 10, 0)));
  CHECK(allow.allows(v4(192, 168, 10, 255)));
  CHECK_FALSE(allow.allows(v4(192, 168, 11, 1)));
  CHECK(allow.allows(v4(10, 1, 2, 3)));
  CHECK_FALSE(allow.allows(v4(10, 1, 2, 4)));
  std::array<std::uint8_t, 16> ula{0xfd, 0x12};
  CHECK(allow.allows(ula));
  std::array<std::uint8_t, 16> global{0x20, 0x01, 0x0d, 0xb8};
  CHECK_FALSE(allow.allows(global));
  // AND a list left out allows anyone; /0 allows any IPv4 and no IPv6
  CHECK(c->listen.allow_bridge_tcp.allows(global));
  const auto any4 = config::parse_network("0.0.0.0/0");
  REQUIRE(any4);
  CHECK(any4->contains(v4(8, 8, 8, 8)));
  CHECK_FALSE(any4->contains(global));
  CHECK_FALSE(config::parse_network("10.0.0.1/"));
  CHECK_FALSE(config::parse_network("10.0.0.1/8x"));
  CHECK_FALSE(config::parse_network(std::string("10.0.0.1\0/8", 12)));
  CHECK_FALSE(config::parse_network("fd00::/129"));
  CHECK_FALSE(config::parse_network("arena.local"));
}
