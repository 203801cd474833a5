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
  msg::hello h{
      "rinknavd 0.1.0", {"Sørmarka Arena", 110.43, 26, 4, 387.36}, {{"500m start", 0.79}}, {{"s1", "Ada \"A\""}}};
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
  CHECK(schema_violation(schema("split"), written(msg::split{"s1", "1000m finish", "500m start", 5.1, 1765650005.0})) ==
        "");

  msg::status st;
  st.t = 1765650000;
  st.decoders = {{"d1", true, -7200.0, 1765649999.0, "get_time"}, {"d2", false, std::nullopt, std::nullopt, "none"}};
  st.devices = {{"ada-iphone", "s1", 99.5, 1765649900.25, 1765649999.9, 12.3}};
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
  // A list is searched for every estimate: 64 ids of at most 63 bytes, no more
  const auto list_of = [](std::size_t n, std::size_t id_bytes) {
    nlohmann::json j{{"type", "subscribe"}, {"skaters", nlohmann::json::array()}};
    for (std::size_t i = 0; i < n; ++i) j["skaters"].push_back(std::string(id_bytes, 'a') + std::to_string(i % 10));
    return j.dump();
  };
  CHECK(msg::parse_subscribe(list_of(64, 62), s) == errc::ok);
  CHECK(s.skaters.size() == 64);
  CHECK(msg::parse_subscribe(list_of(65, 1), s) == errc::bad_value);
  CHECK(msg::parse_subscribe(list_of(1, 63), s) == errc::bad_value);
  CHECK(s.skaters.size() == 64);  // a refused request changes nothing
}

TEST_CASE("What the server writes reads back field for field", "[protocol][messages]") {
  msg::estimate e;
  e.skater = "s1";
  e.t = 1765650000.123;
  e.x = -12.5;
  e.y = 40.25;
  e.s = 201.5;
  e.lap = 3;
  e.distance_m = 1405.75;
  e.speed = 12.5;
  e.vx = 3.5;
  e.vy = -12.0;
  e.heading = 1.25;
  e.sigma_pos = 0.75;
  e.sigma_speed = 0.125;
  e.src = msg::source::imu;
  e.stroke_rate_hz = 1.4;
  std::string text;
  msg::write(text, e);
  msg::estimate back;
  REQUIRE(msg::parse(text, back) == errc::ok);
  CHECK(back.skater == "s1");
  CHECK(back.t == e.t);
  CHECK((back.x == e.x && back.y == e.y && back.s == e.s && back.lap == 3 && back.distance_m == e.distance_m));
  CHECK((back.speed == e.speed && back.vx == e.vx && back.vy == e.vy && back.heading == e.heading));
  CHECK((back.sigma_pos == e.sigma_pos && back.sigma_speed == e.sigma_speed));
  CHECK(back.src == msg::source::imu);
  CHECK(back.stroke_rate_hz == 1.4);
  e.stroke_rate_hz.reset();
  text.clear();
  msg::write(text, e);
  REQUIRE(msg::parse(text, back) == errc::ok);
  CHECK_FALSE(back.stroke_rate_hz);

  msg::passing p{std::nullopt, 102758186, "500m start", "d1", 1765650000.5, 1765657200500000ull, 8857};
  text.clear();
  msg::write(text, p);
  msg::passing pb;
  REQUIRE(msg::parse(text, pb) == errc::ok);
  CHECK_FALSE(pb.skater);
  CHECK((pb.transponder == 102758186u && pb.loop == "500m start" && pb.decoder == "d1"));
  CHECK((pb.t == 1765650000.5 && pb.rtc_time_us == 1765657200500000ull && pb.passing_number == 8857u));
  p.skater = "s2";
  p.passing_number.reset();
  text.clear();
  msg::write(text, p);
  REQUIRE(msg::parse(text, pb) == errc::ok);
  CHECK(pb.skater == "s2");
  CHECK_FALSE(pb.passing_number);

  text.clear();
  msg::write(text, msg::lap{"s1", 2, 31.234, 1765650031.0});
  msg::lap lb;
  REQUIRE(msg::parse(text, lb) == errc::ok);
  CHECK((lb.skater == "s1" && lb.lap == 2 && lb.lap_time == 31.234 && lb.t == 1765650031.0));

  msg::status st;
  st.t = 1765650000;
  st.decoders = {{"d1", true, -7200.5, 1765649999.0, "get_time"}, {"d2", false, std::nullopt, std::nullopt, "none"}};
  st.devices = {{"ada-iphone", "s1", 99.5, 1765649900.25, 1765649999.9, 12.3},
                {"bo-iphone", "s2", 0, 1765649901.5, 1765649902.0, std::nullopt}};
  st.unknown_devices = {{"udp:127.0.0.1:5000", 1765649999.0, 12}};
  text.clear();
  msg::write(text, st);
  msg::status sb;
  REQUIRE(msg::parse(text, sb) == errc::ok);
  CHECK(sb.t == st.t);
  REQUIRE((sb.decoders.size() == 2 && sb.devices.size() == 2 && sb.unknown_devices.size() == 1));
  CHECK((sb.decoders[0].id == "d1" && sb.decoders[0].connected && sb.decoders[0].clock_offset_s == -7200.5 &&
         sb.decoders[0].last_status == 1765649999.0 && sb.decoders[0].clock_source == "get_time"));
  CHECK((sb.decoders[1].id == "d2" && !sb.decoders[1].connected && !sb.decoders[1].clock_offset_s &&
         !sb.decoders[1].last_status && sb.decoders[1].clock_source == "none"));
  CHECK((sb.devices[0].device == "ada-iphone" && sb.devices[0].skater == "s1" && sb.devices[0].rate_hz == 99.5 &&
         sb.devices[0].first_seen == 1765649900.25 && sb.devices[0].last_seen == 1765649999.9 &&
         sb.devices[0].clock_offset_s == 12.3));
  CHECK((sb.devices[1].skater == "s2" && sb.devices[1].first_seen == 1765649901.5 && !sb.devices[1].clock_offset_s));
  CHECK((sb.unknown_devices[0].device == "udp:127.0.0.1:5000" && sb.unknown_devices[0].last_seen == 1765649999.0 &&
         sb.unknown_devices[0].datagrams == 12u));
}

TEST_CASE("A message read back that is not what it claims is an error, and changes nothing", "[protocol][messages]") {
  msg::estimate e;
  e.skater = "kept";
  CHECK(msg::parse("", e) == errc::bad_json);
  CHECK(msg::parse("{\"type\":\"estimate\"", e) == errc::bad_json);
  CHECK(msg::parse("[1,2]", e) == errc::bad_json);
  std::string good;
  msg::write(good, msg::estimate{"s1"});
  REQUIRE(msg::parse(good, e) == errc::ok);
  e.skater = "kept";
  const auto with = [&](const char* key, nlohmann::json v) {
    auto j = nlohmann::json::parse(good);
    if (v.is_discarded())
      j.erase(key);
    else
      j[key] = v;
    return j.dump();
  };
  const nlohmann::json absent(nlohmann::json::value_t::discarded);
  CHECK(msg::parse(with("type", "lap"), e) == errc::bad_value);
  CHECK(msg::parse(with("speed", absent), e) == errc::bad_value);
  CHECK(msg::parse(with("speed", "12"), e) == errc::bad_value);
  CHECK(msg::parse(with("lap", 2.5), e) == errc::bad_value);
  CHECK(msg::parse(with("source", "gps"), e) == errc::bad_value);
  CHECK(msg::parse(with("stroke_rate_hz", "fast"), e) == errc::bad_value);
  CHECK(e.skater == "kept");
  CHECK(msg::parse(with("future_field", 1), e) == errc::ok);  // a newer server may add fields

  msg::passing p;
  std::string pt;
  msg::write(pt, msg::passing{"s1", 7, "l", "d1", 1.0, 2, std::nullopt});
  auto pj = nlohmann::json::parse(pt);
  pj["transponder"] = -7;  // must not wrap into a valid number
  CHECK(msg::parse(pj.dump(), p) == errc::bad_value);
  pj["transponder"] = 7;
  pj.erase("skater");  // null when unknown, never absent
  CHECK(msg::parse(pj.dump(), p) == errc::bad_value);
  pj["skater"] = 3;
  CHECK(msg::parse(pj.dump(), p) == errc::bad_value);
  pj["skater"] = nullptr;
  CHECK(msg::parse(pj.dump(), p) == errc::ok);
  msg::lap l;
  CHECK(msg::parse(pt, l) == errc::bad_value);  // a passing is not a lap

  msg::status st;
  st.devices = {{"ada-iphone", "s1", 99.5, 1.0, 2.0, std::nullopt}};
  std::string stt;
  msg::write(stt, st);
  msg::status sb;
  REQUIRE(msg::parse(stt, sb) == errc::ok);
  sb.t = 42;
  auto sj = nlohmann::json::parse(stt);
  sj["devices"][0].erase("first_seen");
  CHECK(msg::parse(sj.dump(), sb) == errc::bad_value);
  sj["devices"][0]["first_seen"] = 1.0;
  sj["devices"][0]["skater"] = 1;
  CHECK(msg::parse(sj.dump(), sb) == errc::bad_value);
  sj = nlohmann::json::parse(stt);
  sj["decoders"] = {{{"id", "d1"}, {"connected", "yes"}, {"clock_source", "none"}}};
  CHECK(msg::parse(sj.dump(), sb) == errc::bad_value);
  sj = nlohmann::json::parse(stt);
  sj["unknown_devices"] = 3;
  CHECK(msg::parse(sj.dump(), sb) == errc::bad_value);
  CHECK(sb.t == 42);  // unchanged by what failed
}

TEST_CASE("Outgoing JSON strings are valid UTF-8 whatever bytes came in", "[protocol][messages]") {
  const auto written = [](std::string_view in) {
    std::string out;
    msg::append_json_string(out, in);
    return out;
  };
  // GIVEN well-formed text, 2-, 3- and 4-byte characters: THEN it goes out as it came
  CHECK(written("Ølstad-ü-€-😀") == "\"Ølstad-ü-€-😀\"");
  // GIVEN what a datagram can carry that is not UTF-8: a character cut at the 63-byte id limit,
  // Latin-1, overlong forms, surrogates, beyond U+10FFFF, a stray continuation byte
  const std::pair<std::string_view, std::string_view> cases[] = {
      {"ab\xC3", "\"ab\\ufffd\""},
      {"S\xF8rmarka", "\"S\\ufffdrmarka\""},
      {"\xC0\xAF", "\"\\ufffd\\ufffd\""},
      {"\xED\xA0\x80", "\"\\ufffd\\ufffd\\ufffd\""},
      {"\xF4\x90\x80\x80", "\"\\ufffd\\ufffd\\ufffd\\ufffd\""},
      {"\x80z", "\"\\ufffdz\""},
      {"\xE2\x82", "\"\\ufffd\\ufffd\""},
  };
  for (const auto& [in, expected] : cases) {
    INFO(in);
    // THEN each bad byte is U+FFFD, and the result parses as JSON (nlohmann refuses invalid UTF-8)
    const std::string out = written(in);
    CHECK(out == expected);
    CHECK_NOTHROW(nlohmann::json::parse(out));
  }
  // AND every one of the 256 single bytes, and random strings of them, give parseable JSON
  std::uint32_t state = 12345;
  for (int i = 0; i < 2000; ++i) {
    std::string in;
    for (int k = 0; k < 1 + i % 70; ++k) {
      state = state * 1664525u + 1013904223u;
      in.push_back(static_cast<char>(i < 256 && k == 0 ? i : static_cast<int>(state >> 24)));
    }
    CHECK_NOTHROW(nlohmann::json::parse(written(in)));
  }
}

TEST_CASE("An estimates frame carries estimate messages and reads back", "[protocol][messages]") {
  msg::estimate a, b;
  a.skater = "s1";
  a.t = 1765650000.01;
  a.speed = 12.5;
  a.src = msg::source::fused;
  b.skater = "s2";
  b.t = 1765650000.02;
  b.speed = 9.25;
  b.src = msg::source::loops;
  std::string ja, jb, frame;
  msg::write(ja, a);
  msg::write(jb, b);
  const std::vector<std::string_view> parts{ja, jb};
  msg::write_estimates_frame(frame, 1765650000.04, parts);
  const auto j = nlohmann::json::parse(frame);
  CHECK(schema_violation(schema("estimates"), j) == "");
  for (const auto& e : j["estimates"]) CHECK(schema_violation(schema("estimate"), e) == "");
  std::vector<msg::estimate> back;
  REQUIRE(msg::parse(frame, back) == errc::ok);
  REQUIRE(back.size() == 2);
  CHECK(back[0].skater == "s1");
  CHECK(back[0].speed == 12.5);
  CHECK(back[1].src == msg::source::loops);
  CHECK(back[1].t == 1765650000.02);
  // An empty frame is a frame; an estimate is not a frame, nor a frame with a bad element
  frame.clear();
  msg::write_estimates_frame(frame, 1, {});
  CHECK(msg::parse(frame, back) == errc::ok);
  CHECK(back.empty());
  CHECK(msg::parse(ja, back) == errc::bad_value);
  CHECK(msg::parse(R"({"type":"estimates","t":1,"estimates":[{"type":"lap"}]})", back) == errc::bad_value);
  CHECK(msg::parse(R"({"type":"estimates","t":1,"estimates":[{"type":"estimate"}]})", back) == errc::bad_value);
  CHECK(msg::parse(R"({"type":"estimates","t":1,"estimates":[1]})", back) == errc::bad_value);
  CHECK(msg::parse("{", back) == errc::bad_json);
  // A subscriber asks for frames with a boolean
  msg::subscribe s;
  REQUIRE(msg::parse_subscribe(R"({"type":"subscribe","skaters":"*","rate_hz":10,"frames":true})", s) == errc::ok);
  CHECK(s.frames);
  REQUIRE(msg::parse_subscribe(R"({"type":"subscribe","skaters":"*"})", s) == errc::ok);
  CHECK_FALSE(s.frames);
  CHECK(msg::parse_subscribe(R"({"type":"subscribe","frames":1})", s) == errc::bad_value);
}

TEST_CASE("Estimate numbers are written to what they mean, no more", "[protocol][messages]") {
  const auto fixed = [](double v, int decimals) {
    std::string s;
    msg::append_json_fixed(s, v, decimals);
    return s;
  };
  CHECK(fixed(45.769050839216064, 3) == "45.769");
  CHECK(fixed(12.5, 3) == "12.5");
  CHECK(fixed(3.0, 3) == "3");
  CHECK(fixed(-0.0001, 3) == "0");
  CHECK(fixed(-0.0, 3) == "0");
  CHECK(fixed(-12.3456, 2) == "-12.35");
  CHECK(fixed(1797713686.673384, 6) == "1797713686.673384");
  CHECK(fixed(std::numeric_limits<double>::quiet_NaN(), 3) == "0");
  CHECK(fixed(1e300, 3) != "");  // out of fixed range: still a number
  CHECK(nlohmann::json::parse(fixed(1e300, 3)).get<double>() == 1e300);
  msg::estimate e;
  e.skater = "s1";
  e.t = 1765650000.123456;
  e.x = 45.769050839216064;
  e.heading = 1.5707963267948966;
  e.stroke_rate_hz = 1.4000000001;
  std::string s;
  msg::write(s, e);
  CHECK(s.find("\"x\":45.769,") != std::string::npos);
  CHECK(s.find("\"heading\":1.5708,") != std::string::npos);
  CHECK(s.find("\"stroke_rate_hz\":1.4}") != std::string::npos);
  msg::estimate back;
  REQUIRE(msg::parse(s, back) == errc::ok);
  CHECK(back.t == 1765650000.123456);
}
