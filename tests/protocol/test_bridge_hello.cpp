// The bridge's hello line: told apart from P3 and AMMC from its first byte, the token read
// whatever the TCP segments, and anything else refused by name.
#include "protocol/bridge_hello.hpp"

#include <catch2/catch.hpp>
#include <string>

#include "protocol/p3.hpp"

using namespace rinknav::protocol;

namespace {
std::span<const std::uint8_t> bytes(const std::string& s) {
  return {reinterpret_cast<const std::uint8_t*>(s.data()), s.size()};
}
}  // namespace

TEST_CASE("bridge hello: the token is read, and the P3 after it is left for the link", "[protocol][bridge]") {
  const auto p3 = p3::encode_get_time_reply(123, 5);
  std::string link = encode_bridge_hello("0123456789abcdef") + std::string(p3.begin(), p3.end());
  std::string token;
  errc st;
  // WHEN it comes one byte at a time: need_more until the newline, then the hello's bytes
  for (std::size_t n = 1; n < sizeof("rinknav-bridge 0123456789abcdef") - 1 + 1; ++n) {
    INFO(n);
    CHECK(parse_bridge_hello(bytes(link.substr(0, n)), token, st) == 0);
    CHECK(st == errc::need_more);
  }
  const std::size_t used = parse_bridge_hello(bytes(link), token, st);
  CHECK(st == errc::ok);
  CHECK(token == "0123456789abcdef");
  CHECK(used == link.size() - p3.size());
  CHECK(static_cast<std::uint8_t>(link[used]) == 0x8E);
  // AND a line without a token, or ending in CRLF, reads too
  CHECK(parse_bridge_hello(bytes("rinknav-bridge\n"), token, st) == 15);
  CHECK(st == errc::ok);
  CHECK(token.empty());
  CHECK(parse_bridge_hello(bytes("rinknav-bridge  tok \r\n"), token, st) == 22);
  CHECK(token == "tok");
}

TEST_CASE("bridge hello: P3, AMMC and junk are no hello", "[protocol][bridge]") {
  std::string token = "kept";
  errc st;
  const auto p3 = p3::encode_get_time_request();
  CHECK(parse_bridge_hello(std::span(p3.data(), p3.size()), token, st) == 0);
  CHECK(st == errc::unknown_format);
  CHECK(parse_bridge_hello(bytes(R"({"msg":"PASSING"})"), token, st) == 0);
  CHECK(st == errc::unknown_format);
  CHECK(parse_bridge_hello(bytes("rinknav-bridgeX tok\n"), token, st) == 0);
  CHECK(st == errc::unknown_format);
  CHECK(parse_bridge_hello(bytes("rinknav-bridge " + std::string(300, 'a')), token, st) == 0);
  CHECK(st == errc::too_long);
  CHECK(parse_bridge_hello(bytes("rinknav-bridge " + std::string(250, 'a') + "\n"), token, st) == 0);
  CHECK(st == errc::too_long);
  CHECK(parse_bridge_hello(bytes("rinknav-bridge t\x01k\n"), token, st) == 0);
  CHECK(st == errc::bad_value);
  CHECK(token == "kept");
}
