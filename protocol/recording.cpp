#include "protocol/recording.hpp"

#include <array>
#include <charconv>
#include <cstring>

#include <nlohmann/json.hpp>

#include "protocol/messages.hpp"

namespace rinknav::protocol {

namespace {
/// Two hex digits for each byte value: one copy a byte instead of two lookups.
constexpr std::array<char, 512> hex_pairs = [] {
  constexpr char digits[] = "0123456789abcdef";
  std::array<char, 512> t{};
  for (int b = 0; b < 256; ++b) {
    t[2 * b] = digits[b >> 4];
    t[2 * b + 1] = digits[b & 15];
  }
  return t;
}();
}  // namespace

void append_recorded_line(std::string& out, std::int64_t t_us, std::string_view ev, std::string_view src,
                          std::span<const std::uint8_t> bytes) {
  out += "{\"t_us\":";
  char number[24];
  out.append(number, std::to_chars(number, number + sizeof number, t_us).ptr);
  out += ",\"ev\":";
  msg::append_json_string(out, ev);
  out += ",\"src\":";
  msg::append_json_string(out, src);  // "decoder:ID" carries a config id
  out += ",\"hex\":\"";
  // Sized once, then written: every datagram passes here (100 a second a phone).
  const std::size_t at = out.size();
  out.resize(at + 2 * bytes.size());
  char* p = out.data() + at;
  for (auto b : bytes) {
    std::memcpy(p, &hex_pairs[2 * b], 2);
    p += 2;
  }
  out += "\"}\n";
}

errc parse_recorded_line(std::string_view line, recorded_event& out) noexcept {
  const auto nib = [](char c) -> int {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    return -1;
  };
  try {
    const auto j = nlohmann::json::parse(line.begin(), line.end(), nullptr, false);
    if (j.is_discarded() || !j.is_object()) return errc::bad_json;
    const auto t = j.find("t_us"), ev = j.find("ev"), src = j.find("src"), hex = j.find("hex");
    if (t == j.end() || !t->is_number_integer() || ev == j.end() || !ev->is_string() || src == j.end() ||
        !src->is_string() || hex == j.end() || !hex->is_string())
      return errc::missing_field;
    const auto& h = hex->get_ref<const std::string&>();
    if (h.size() % 2) return errc::bad_value;
    recorded_event e;
    e.t_us = t->get<std::int64_t>();
    e.ev = ev->get<std::string>();
    e.src = src->get<std::string>();
    e.bytes.resize(h.size() / 2);
    for (std::size_t i = 0; i < e.bytes.size(); ++i) {
      const int a = nib(h[2 * i]), b = nib(h[2 * i + 1]);
      if (a < 0 || b < 0) return errc::bad_value;
      e.bytes[i] = static_cast<char>(a << 4 | b);
    }
    out = std::move(e);
    return errc::ok;
  } catch (...) {
    return errc::bad_value;  // allocation failure or an integer out of range
  }
}

}  // namespace rinknav::protocol
