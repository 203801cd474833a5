// libFuzzer target: the configuration loader on arbitrary text; it must name what is wrong
// or give a config, never crash or throw.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>

#include "config/config.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::string error;
  const auto cfg = rinknav::config::parse(std::string_view(reinterpret_cast<const char*>(data), size), error);
  if (!cfg && error.rfind("config: ", 0) != 0) std::abort();  // a refusal always says where
  return 0;
}
