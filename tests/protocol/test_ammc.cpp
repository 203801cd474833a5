#include "protocol/ammc.hpp"

#include <catch2/catch.hpp>

using namespace rinknav::protocol;

TEST_CASE("AMMC passing object and array", "[protocol][ammc]") {
  const std::string one =
      R"({"msg":"PASSING","decoder_id":"0C00D0","passing_number":8857,"transponder":102758186,)"
      R"("tran_code":"FL-94890","rtc_time":"2025-10-30 20:24:21.817733 +00:00","strength":133,"hits":29})";
  std::vector<ammc::message> out;
  REQUIRE(ammc::parse(one, out) == errc::ok);
  REQUIRE(out.size() == 1);
  CHECK(out[0].kind == ammc::message_kind::passing);
  CHECK(out[0].decoder_id_value == 0x0C00D0u);
  CHECK(out[0].passing_number == 8857u);
  CHECK(out[0].transponder == 102758186u);
  CHECK(out[0].tran_code == "FL-94890");
  CHECK(out[0].rtc_time_us == 1761855861817733);
  CHECK(out[0].strength == 133u);
  out.clear();
  const std::string arr =
      "[" + one + R"(,{"msg":"STATUS","decoder_id":"0C00D0","noise":53},)" +
      R"({"msg":"PASSING","decoder_id":"0C00D0","transponder":5,"rtc_time":"2025-10-30 22:24:21.5 +02:00"}])";
  REQUIRE(ammc::parse(arr, out) == errc::ok);
  REQUIRE(out.size() == 3);
  CHECK(out[1].kind == ammc::message_kind::status);
  CHECK(out[2].rtc_time_us == 1761855861500000);
}

TEST_CASE("AMMC bad input is reported, the rest of an array kept", "[protocol][ammc]") {
  std::vector<ammc::message> out;
  CHECK(ammc::parse("{not json", out) == errc::bad_json);
  CHECK(ammc::parse(R"({"msg":"PASSING","transponder":5})", out) == errc::missing_field);
  CHECK(ammc::parse(R"({"msg":"PASSING","transponder":5,"rtc_time":"soon"})", out) == errc::bad_time);
  CHECK(ammc::parse(R"({"msg":"PASSING","transponder":5,"rtc_time":12})", out) == errc::bad_value);
  CHECK(out.empty());
  CHECK(
      ammc::parse(
          R"([{"msg":"PASSING","transponder":5},{"msg":"PASSING","transponder":6,"rtc_time":"2025-01-01 00:00:00.0 UTC"}])",
          out) == errc::missing_field);
  REQUIRE(out.size() == 1);
  CHECK(out[0].transponder == 6u);
}
