#include "protocol/recording.hpp"

#include <array>
#include <charconv>
#include <cstring>

#include <nlohmann/json.hpp>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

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

/// Writes 2·n hex digits at p: every datagram is recorded (100 a second a phone), and a byte
/// at a time this was 3–4 % of the daemon at 500 phones. Sixteen bytes a step where SSE2 is
/// (every x86-64): each byte's nibbles interleaved, then '0' added and the letters' gap.
void write_hex(char* p, const std::uint8_t* b, std::size_t n) noexcept {
#if defined(__SSE2__)
  const __m128i low_nibble = _mm_set1_epi8(0x0f), nine = _mm_set1_epi8(9);
  const __m128i zero_char = _mm_set1_epi8('0'), letter_gap = _mm_set1_epi8('a' - '0' - 10);
  const auto digits = [&](__m128i v) {
    return _mm_add_epi8(_mm_add_epi8(v, zero_char), _mm_and_si128(_mm_cmpgt_epi8(v, nine), letter_gap));
  };
  for (; n >= 16; n -= 16, b += 16, p += 32) {
    const __m128i x = _mm_loadu_si128(reinterpret_cast<const __m128i*>(b));
    const __m128i hi = _mm_and_si128(_mm_srli_epi16(x, 4), low_nibble), lo = _mm_and_si128(x, low_nibble);
    _mm_storeu_si128(reinterpret_cast<__m128i*>(p), digits(_mm_unpacklo_epi8(hi, lo)));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(p + 16), digits(_mm_unpackhi_epi8(hi, lo)));
  }
#endif
  for (; n > 0; --n, ++b, p += 2) std::memcpy(p, &hex_pairs[2 * *b], 2);
}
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
  write_hex(out.data() + at, bytes.data(), bytes.size());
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
