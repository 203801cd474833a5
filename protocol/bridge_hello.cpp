#include "protocol/bridge_hello.hpp"

#include <algorithm>
#include <charconv>

namespace rinknav::protocol {

namespace {

/// The line at the start of `text` that begins with `word` followed by a space or the line's
/// end: ok with the rest of the line (spaces and a CR trimmed) and the bytes taken; else the
/// status and 0.
std::size_t word_line(std::string_view text, std::string_view word, std::size_t max_bytes, std::string_view& rest,
                      errc& status) noexcept {
  const std::size_t prefix = std::min(text.size(), word.size());
  if (text.substr(0, prefix) != word.substr(0, prefix)) {
    status = errc::unknown_format;
    return 0;
  }
  const auto nl = text.find('\n');
  if (nl == std::string_view::npos) {
    status = text.size() < max_bytes ? errc::need_more : errc::too_long;
    return 0;
  }
  if (nl + 1 > max_bytes) {
    status = errc::too_long;
    return 0;
  }
  std::string_view line = text.substr(0, nl);
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  if (line.size() > word.size() && line[word.size()] != ' ') {
    status = errc::unknown_format;  // "rinknav-bridgeX": not our word
    return 0;
  }
  rest = line.substr(word.size());
  while (!rest.empty() && rest.front() == ' ') rest.remove_prefix(1);
  while (!rest.empty() && rest.back() == ' ') rest.remove_suffix(1);
  for (const char c : rest)
    if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) {
      status = errc::bad_value;
      return 0;
    }
  status = errc::ok;
  return nl + 1;
}

std::string_view as_text(std::span<const std::uint8_t> in) noexcept {
  return {reinterpret_cast<const char*>(in.data()), in.size()};
}

}  // namespace

std::string encode_bridge_hello(const bridge_hello& hello) {
  std::string line(bridge_hello_word);
  if (hello.acks) (line += ' ') += bridge_acks_option;
  if (!hello.token.empty()) (line += ' ') += hello.token;
  line += '\n';
  return line;
}

std::size_t parse_bridge_hello(std::span<const std::uint8_t> in, bridge_hello& hello, errc& status) noexcept {
  std::string_view rest;
  const std::size_t used = word_line(as_text(in), bridge_hello_word, max_bridge_hello_bytes, rest, status);
  if (status != errc::ok) return 0;
  bridge_hello seen;
  bool has_token = false;
  try {
    while (!rest.empty()) {
      const auto end = std::min(rest.find(' '), rest.size());
      const auto word = rest.substr(0, end);
      rest.remove_prefix(end);
      while (!rest.empty() && rest.front() == ' ') rest.remove_prefix(1);
      if (word.front() == '+') {
        seen.acks = seen.acks || word == bridge_acks_option;
      } else if (has_token) {
        status = errc::bad_value;  // a token has no spaces
        return 0;
      } else {
        seen.token.assign(word);
        has_token = true;
      }
    }
  } catch (...) {
    status = errc::too_long;
    return 0;
  }
  hello = std::move(seen);
  return used;
}

std::string encode_bridge_ack(std::uint64_t passings) {
  std::string line(bridge_ack_word);
  line += ' ';
  line += std::to_string(passings);
  line += '\n';
  return line;
}

std::size_t parse_bridge_ack(std::span<const std::uint8_t> in, std::uint64_t& passings, errc& status) noexcept {
  std::string_view rest;
  const std::size_t used = word_line(as_text(in), bridge_ack_word, max_bridge_ack_bytes, rest, status);
  if (status != errc::ok) return 0;
  std::uint64_t n = 0;
  const auto [end, ec] = std::from_chars(rest.data(), rest.data() + rest.size(), n);
  if (rest.empty() || ec != std::errc() || end != rest.data() + rest.size() || n >= (1ULL << 63)) {
    status = errc::bad_value;
    return 0;
  }
  passings = n;
  return used;
}

}  // namespace rinknav::protocol
