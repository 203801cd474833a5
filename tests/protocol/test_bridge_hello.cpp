// The bridge's hello line: told apart from P3 and AMMC from its first byte, the token and
// options read whatever the TCP segments, and anything else refused by name. The server's
// acknowledgement line, told apart from the P3 it sends back.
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
  std::string link = encode_bridge_hello({.token = "0123456789abcdef"}) + std::string(p3.begin(), p3.end());
  bridge_hello hello;
  errc st;
  // WHEN it comes one byte at a time: need_more until the newline, then the hello's bytes
  for (std::size_t n = 1; n < sizeof("rinknav-bridge 0123456789abcdef") - 1 + 1; ++n) {
    INFO(n);
    CHECK(parse_bridge_hello(bytes(link.substr(0, n)), hello, st) == 0);
    CHECK(st == errc::need_more);
  }
  const std::size_t used = parse_bridge_hello(bytes(link), hello, st);
  CHECK(st == errc::ok);
  CHECK(hello.token == "0123456789abcdef");
  CHECK_FALSE(hello.acks);
  CHECK(used == link.size() - p3.size());
  CHECK(static_cast<std::uint8_t>(link[used]) == 0x8E);
  // AND a line without a token, or ending in CRLF, reads too
  CHECK(parse_bridge_hello(bytes("rinknav-bridge\n"), hello, st) == 15);
  CHECK(st == errc::ok);
  CHECK(hello.token.empty());
  CHECK(parse_bridge_hello(bytes("rinknav-bridge  tok \r\n"), hello, st) == 22);
  CHECK(hello.token == "tok");
}

TEST_CASE("bridge hello: +acks asks for acknowledgements, other options are ignored", "[protocol][bridge]") {
  bridge_hello hello;
  errc st;
  const auto line = encode_bridge_hello({.token = "arena-token-0123456789", .acks = true});
  CHECK(line == "rinknav-bridge +acks arena-token-0123456789\n");
  CHECK(parse_bridge_hello(bytes(line), hello, st) == line.size());
  CHECK(st == errc::ok);
  CHECK(hello.acks);
  CHECK(hello.token == "arena-token-0123456789");
  // a bridge without a token, and one from a later version with an option unknown here
  CHECK(encode_bridge_hello({.token = {}, .acks = true}) == "rinknav-bridge +acks\n");
  CHECK(parse_bridge_hello(bytes("rinknav-bridge +acks\n"), hello, st) == 21);
  CHECK((hello.acks && hello.token.empty()));
  CHECK(parse_bridge_hello(bytes("rinknav-bridge +zip tok +acks\n"), hello, st) == 30);
  CHECK((st == errc::ok && hello.acks && hello.token == "tok"));
  CHECK(parse_bridge_hello(bytes("rinknav-bridge +zip\n"), hello, st) == 20);
  CHECK((st == errc::ok && !hello.acks && hello.token.empty()));
  // two tokens: refused
  CHECK(parse_bridge_hello(bytes("rinknav-bridge tok en\n"), hello, st) == 0);
  CHECK(st == errc::bad_value);
}

TEST_CASE("bridge ack: read between the server's P3 records, whatever the segments", "[protocol][bridge]") {
  const auto get_time = p3::encode_get_time_request();
  const std::string from_server = encode_bridge_ack(1234567) + std::string(get_time.begin(), get_time.end());
  CHECK(from_server.substr(0, 20) == "rinknav-ack 1234567\n");
  std::uint64_t passings = 99;
  errc st;
  for (std::size_t n = 1; n < 20; ++n) {
    INFO(n);
    CHECK(parse_bridge_ack(bytes(from_server.substr(0, n)), passings, st) == 0);
    CHECK(st == errc::need_more);
  }
  CHECK(parse_bridge_ack(bytes(from_server), passings, st) == 20);
  CHECK(st == errc::ok);
  CHECK(passings == 1234567);
  CHECK(parse_bridge_ack(bytes(encode_bridge_ack(0)), passings, st) == 14);
  CHECK(passings == 0);
  // P3 is no ack; nor is a count that is not one
  passings = 7;
  CHECK(parse_bridge_ack(std::span(get_time.data(), get_time.size()), passings, st) == 0);
  CHECK(st == errc::unknown_format);
  for (const std::string bad : {"rinknav-ack\n", "rinknav-ack -1\n", "rinknav-ack 12x\n", "rinknav-ack 1 2\n",
                                "rinknav-ack 99999999999999999999\n", "rinknav-ack 9223372036854775808\n"}) {
    INFO(bad);
    CHECK(parse_bridge_ack(bytes(bad), passings, st) == 0);
    CHECK(st == errc::bad_value);
  }
  CHECK(parse_bridge_ack(bytes("rinknav-acks 1\n"), passings, st) == 0);
  CHECK(st == errc::unknown_format);
  CHECK(parse_bridge_ack(bytes("rinknav-ack " + std::string(40, '1')), passings, st) == 0);
  CHECK(st == errc::too_long);
  CHECK(passings == 7);
}

TEST_CASE("bridge hello: P3, AMMC and junk are no hello", "[protocol][bridge]") {
  bridge_hello hello{.token = "kept"};
  errc st;
  const auto p3 = p3::encode_get_time_request();
  CHECK(parse_bridge_hello(std::span(p3.data(), p3.size()), hello, st) == 0);
  CHECK(st == errc::unknown_format);
  CHECK(parse_bridge_hello(bytes(R"({"msg":"PASSING"})"), hello, st) == 0);
  CHECK(st == errc::unknown_format);
  CHECK(parse_bridge_hello(bytes("rinknav-bridgeX tok\n"), hello, st) == 0);
  CHECK(st == errc::unknown_format);
  CHECK(parse_bridge_hello(bytes("rinknav-bridge " + std::string(300, 'a')), hello, st) == 0);
  CHECK(st == errc::too_long);
  CHECK(parse_bridge_hello(bytes("rinknav-bridge " + std::string(250, 'a') + "\n"), hello, st) == 0);
  CHECK(st == errc::too_long);
  CHECK(parse_bridge_hello(bytes("rinknav-bridge t\x01k\n"), hello, st) == 0);
  CHECK(st == errc::bad_value);
  CHECK(hello.token == "kept");
}
