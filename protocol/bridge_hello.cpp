#include "protocol/bridge_hello.hpp"

#include <algorithm>

namespace rinknav::protocol {

std::string encode_bridge_hello(std::string_view token) {
  std::string line(bridge_hello_word);
  line += ' ';
  line += token;
  line += '\n';
  return line;
}

std::size_t parse_bridge_hello(std::span<const std::uint8_t> in, std::string& token, errc& status) noexcept {
  const std::string_view text(reinterpret_cast<const char*>(in.data()), in.size());
  const std::size_t word = std::min(text.size(), bridge_hello_word.size());
  if (text.substr(0, word) != bridge_hello_word.substr(0, word)) {
    status = errc::unknown_format;
    return 0;
  }
  const auto nl = text.find('\n');
  if (nl == std::string_view::npos) {
    status = text.size() < max_bridge_hello_bytes ? errc::need_more : errc::too_long;
    return 0;
  }
  std::string_view line = text.substr(0, nl);
  if (nl + 1 > max_bridge_hello_bytes) {
    status = errc::too_long;
    return 0;
  }
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  if (line.size() > bridge_hello_word.size() && line[bridge_hello_word.size()] != ' ') {
    status = errc::unknown_format;  // "rinknav-bridgeX": not our word
    return 0;
  }
  std::string_view rest = line.substr(bridge_hello_word.size());
  while (!rest.empty() && rest.front() == ' ') rest.remove_prefix(1);
  while (!rest.empty() && rest.back() == ' ') rest.remove_suffix(1);
  for (const char c : rest)
    if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) {
      status = errc::bad_value;
      return 0;
    }
  try {
    token.assign(rest);
  } catch (...) {
    status = errc::too_long;
    return 0;
  }
  status = errc::ok;
  return nl + 1;
}

}  // namespace rinknav::protocol
