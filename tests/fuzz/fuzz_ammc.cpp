// libFuzzer target: AMMC JSON payloads, subscribe requests, the server's messages read back
// and wall-clock strings.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "protocol/ammc.hpp"
#include "protocol/messages.hpp"
#include "protocol/time_parse.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace rinknav::protocol;
  std::string_view text(reinterpret_cast<const char*>(data), size);
  std::vector<ammc::message> out;
  (void)ammc::parse(text, out);
  msg::subscribe s;
  (void)msg::parse_subscribe(text, s);
  msg::estimate e;
  (void)msg::parse(text, e);
  msg::passing p;
  (void)msg::parse(text, p);
  msg::lap l;
  (void)msg::parse(text, l);
  (void)parse_datetime_us(text);
  return 0;
}
