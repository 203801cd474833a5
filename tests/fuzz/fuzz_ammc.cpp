// libFuzzer target: AMMC JSON payloads and the wall-clock strings they carry.
#include <cstddef>
#include <cstdint>
#include <string_view>
#include <vector>

#include "protocol/ammc.hpp"
#include "protocol/time_parse.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace rinknav::protocol;
  std::string_view text(reinterpret_cast<const char*>(data), size);
  std::vector<ammc::message> out;
  (void)ammc::parse(text, out);
  (void)parse_datetime_us(text);
  return 0;
}
