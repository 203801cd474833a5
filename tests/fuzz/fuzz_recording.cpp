// libFuzzer target: session recordings (and the bridge's spool) read back line by line, as
// --replay and the bridge do after a crash cut the last line anywhere.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <span>
#include <string>
#include <string_view>

#include "protocol/recording.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace rinknav::protocol;
  std::string_view text(reinterpret_cast<const char*>(data), size);
  while (!text.empty()) {
    const auto nl = text.find('\n');
    const auto line = text.substr(0, nl);
    recorded_event e;
    if (parse_recorded_line(line, e) == errc::ok) {
      // What was read writes back to a line that reads the same (ev and src re-escaped).
      std::string again;
      append_recorded_line(again, e.t_us, e.ev, e.src,
                           std::span(reinterpret_cast<const std::uint8_t*>(e.bytes.data()), e.bytes.size()));
      recorded_event back;
      if (again.back() != '\n' || again.find('\n') != again.size() - 1) std::abort();
      again.pop_back();
      if (parse_recorded_line(again, back) != errc::ok) std::abort();
      if (back.t_us != e.t_us || back.bytes != e.bytes) std::abort();
    }
    text.remove_prefix(nl == std::string_view::npos ? text.size() : nl + 1);
  }
  return 0;
}
