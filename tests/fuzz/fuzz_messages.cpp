// libFuzzer target: what a WebSocket client sends (subscribe requests), and the server's own
// messages read back as the watch CLI and the tests read them.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "protocol/messages.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace rinknav::protocol;
  std::string_view text(reinterpret_cast<const char*>(data), size);
  msg::subscribe s;
  if (msg::parse_subscribe(text, s) == errc::ok) {
    // What the server relies on when it searches the list for every estimate.
    if (s.skaters.size() > msg::subscribe::max_skaters) std::abort();
    for (const auto& id : s.skaters)
      if (id.size() > 63) std::abort();
    if (!(s.rate_hz == 0 || (s.rate_hz >= 1 && s.rate_hz <= 100))) std::abort();
  }
  msg::estimate e;
  (void)msg::parse(text, e);
  msg::passing p;
  (void)msg::parse(text, p);
  msg::lap l;
  (void)msg::parse(text, l);
  std::vector<msg::estimate> frame;
  (void)msg::parse(text, frame);
  return 0;
}
