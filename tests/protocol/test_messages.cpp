#include "protocol/messages.hpp"

#include <catch2/catch.hpp>
#include <cmath>
#include <limits>

#include "support/schema_check.hpp"

using namespace rinknav::protocol;
using rinknav::test::load_json_file;
using rinknav::test::schema_violation;

namespace {
nlohmann::json schema(const std::string& name) {
  return load_json_file(std::string(RINKNAV_SCHEMA_DIR) + "/" + name + ".schema.json");
}
template <typename M>
nlohmann::json written(const M& m) {
  std::string s;
  msg::write(s, m);
  return nlohmann::json::parse(s);
}
}  // namespace

TEST_CASE("Outgoing messages validate against their schemas", "[protocol][messages]") {
  msg::hello h{"rinknavd 0.1.0", {"Sørmarka Arena", 110.43, 26, 4, 387.36}, {{"500m start", 0.79}}, {{"s1", "Ada \"A\""}}};
  CHECK(schema_violation(schema("hello"), written(h)) == "");
  CHECK(written(h)["skaters"][0]["name"] == "Ada \"A\"");

  msg::estimate e;
  e.skater = "s1";
  e.t = 1765650000.123;
  e.speed = 12.5;
  e.lap = 3;
  e.src = msg::source::fused;
  e.stroke_rate_hz = 1.4;
  auto ej = written(e);
  CHECK(schema_violation(schema("estimate"), ej) == "");
  CHECK(ej["source"] == "fused");
  CHECK(ej["t"].get<double>() == 1765650000.123);  // shortest round-trip form keeps every digit
  e.speed = std::numeric_limits<double>::quiet_NaN();
  CHECK(written(e)["speed"] == 0);  // never NaN in JSON

  msg::passing p{std::nullopt, 102758186, "500m start", "d1", 1765650000.5, 1765657200500000ull, 8857};
  auto pj = written(p);
  CHECK(schema_violation(schema("passing"), pj) == "");
  CHECK(pj["skater"].is_null());
  p.skater = "s1";
  CHECK(written(p)["skater"] == "s1");

  CHECK(schema_violation(schema("lap"), written(msg::lap{"s1", 2, 31.234, 1765650031.0})) == "");
  CHECK(schema_violation(schema("split"), written(msg::split{"s1", "1000m finish", "500m start", 5.1, 1765650005.0})) == "");

  msg::status st;
  st.t = 1765650000;
  st.decoders = {{"d1", true, -7200.0, 1765649999.0, "get_time"}, {"d2", false, std::nullopt, std::nullopt, "none"}};
  st.devices = {{"ada-iphone", "s1", 99.5, 1765649999.9, 12.3}};
  st.unknown_devices = {{"udp:127.0.0.1:5000", 1765649999.0, 12}};
  auto sj = written(st);
  CHECK(schema_violation(schema("status"), sj) == "");
  CHECK_FALSE(sj["decoders"][1].contains("clock_offset_s"));  // absent, not null
  // The checker itself rejects what the schema forbids.
  sj["decoders"][0]["bogus"] = 1;
  CHECK(schema_violation(schema("status"), sj) != "");
}

TEST_CASE("Subscribe requests", "[protocol][messages]") {
  msg::subscribe s;
  REQUIRE(msg::parse_subscribe(R"({"type":"subscribe","skaters":["s1","s2"],"rate_hz":25})", s) == errc::ok);
  CHECK_FALSE(s.all_skaters);
  CHECK(s.skaters == std::vector<std::string>{"s1", "s2"});
  CHECK(s.rate_hz == 25);
  REQUIRE(msg::parse_subscribe(R"({"type":"subscribe","skaters":"*","rate_hz":0})", s) == errc::ok);
  CHECK(s.all_skaters);
  CHECK(s.rate_hz == 0);
  CHECK(msg::parse_subscribe(R"({"type":"subscribe","rate_hz":500})", s) == errc::bad_value);
  CHECK(msg::parse_subscribe(R"({"type":"subscribe","skaters":"s1"})", s) == errc::bad_value);
  CHECK(msg::parse_subscribe("{", s) == errc::bad_json);
}
