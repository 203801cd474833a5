// The recording's line format: what the recorder writes reads back the same, and every way a
// line can be broken (a crash mid-line, a hand edit, another file) is named, never thrown.
#include <catch2/catch.hpp>
#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

#include "protocol/recording.hpp"

using namespace rinknav::protocol;

namespace {
std::string line_of(std::int64_t t_us, std::string_view ev, std::string_view src, const std::vector<std::uint8_t>& b) {
  std::string out;
  append_recorded_line(out, t_us, ev, src, b);
  return out;
}
}  // namespace

TEST_CASE("recording line: written and read back, bytes and odd ids intact", "[protocol][recording]") {
  // GIVEN a line with every byte value and a source id with a quote, a backslash and a control byte
  std::vector<std::uint8_t> bytes(256);
  for (int i = 0; i < 256; ++i) bytes[i] = static_cast<std::uint8_t>(i);
  const std::string line = line_of(1'700'000'000'123'456, "udp", "10.0.0.7:5\"\\\x01", bytes);
  // THEN it is one line, and reads back to the same event
  REQUIRE(line.back() == '\n');
  CHECK(line.find('\n') == line.size() - 1);
  recorded_event e;
  REQUIRE(parse_recorded_line(std::string_view(line).substr(0, line.size() - 1), e) == errc::ok);
  CHECK(e.t_us == 1'700'000'000'123'456);
  CHECK(e.ev == "udp");
  CHECK(e.src == "10.0.0.7:5\"\\\x01");
  CHECK(e.bytes == std::string(bytes.begin(), bytes.end()));
}

TEST_CASE("recording line: the hex is each byte's two lower-case digits, at every length", "[protocol][recording]") {
  // GIVEN datagrams of 0 to 80 bytes (whole 16-byte blocks and the rest), every byte value among them
  for (std::size_t n = 0; n <= 80; ++n) {
    std::vector<std::uint8_t> bytes(n);
    std::string expected;
    for (std::size_t i = 0; i < n; ++i) {
      bytes[i] = static_cast<std::uint8_t>((i * 37 + n * 11) % 256);
      char two[3];
      std::snprintf(two, sizeof two, "%02x", bytes[i]);
      expected += two;
    }
    // THEN the line carries them as printf writes them
    const std::string line = line_of(5, "udp", "a", bytes);
    INFO(n);
    CHECK(line == R"({"t_us":5,"ev":"udp","src":"a","hex":")" + expected + "\"}\n");
  }
}

TEST_CASE("recording line: broken lines are named and leave the event untouched", "[protocol][recording]") {
  const std::string good = R"({"t_us":5,"ev":"udp","src":"a","hex":"0aff"})";
  recorded_event e;
  REQUIRE(parse_recorded_line(good, e) == errc::ok);
  CHECK(e.bytes == "\x0a\xff");
  const std::pair<std::string, errc> cases[] = {
      {good.substr(0, 30), errc::bad_json},                                      // cut by a crash
      {"", errc::bad_json},                                                      // an empty line
      {"[1,2]", errc::bad_json},                                                 // not an object
      {R"({"t_us":5,"src":"a","hex":"00"})", errc::missing_field},               // no ev (was undefined behaviour)
      {R"({"t_us":5,"ev":"udp","hex":"00"})", errc::missing_field},              // no src
      {R"({"t_us":5,"ev":"udp","src":"a"})", errc::missing_field},               // no hex
      {R"({"t_us":"5","ev":"udp","src":"a","hex":"00"})", errc::missing_field},  // time as a string
      {R"({"t_us":5.5,"ev":"udp","src":"a","hex":"00"})", errc::missing_field},  // time not whole µs
      {R"({"t_us":5,"ev":1,"src":"a","hex":"00"})", errc::missing_field},
      {R"({"t_us":5,"ev":"udp","src":"a","hex":"0"})", errc::bad_value},   // odd length
      {R"({"t_us":5,"ev":"udp","src":"a","hex":"0g"})", errc::bad_value},  // not hex
      {R"({"t_us":5,"ev":"udp","src":"a","hex":"0A"})", errc::bad_value},  // we write lower case
      {R"({"t_us":99999999999999999999,"ev":"udp","src":"a","hex":""})", errc::missing_field},
  };
  for (const auto& [line, expected] : cases) {
    INFO(line);
    CHECK(parse_recorded_line(line, e) == expected);
    CHECK(e.bytes == "\x0a\xff");  // the last good event, untouched
  }
}
