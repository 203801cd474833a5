#pragma once
/// A lexer for flat JSON objects, the shape every SensorLog record and native IMU datagram
/// has: `{"key": value, ...}` with string, number, bool or null values, and arrays of numbers.
/// It allocates nothing and calls back once per top-level key (gpsd's json.c idea: parse only
/// what is needed). Nested objects/arrays of other kinds are skipped, not errors.
#include <array>
#include <cctype>
#include <charconv>
#include <cstddef>
#include <string_view>

#include "protocol/errc.hpp"

namespace rinknav::protocol::json {

enum class kind : unsigned char { string, number, boolean, null, number_array, other };

/// A value as it appears in the text. `text` is the raw content (without quotes for strings,
/// escapes left as-is); numbers in arrays are already converted.
struct value {
  kind type = kind::other;
  std::string_view text;
  std::array<double, 4> numbers{};  ///< first 4 elements of a number array
  std::size_t count = 0;            ///< elements in a number array
  bool boolean = false;
};

/// Parses a number from a JSON number or a numeric string ("0.054116"); false if not numeric.
inline bool to_double(std::string_view s, double& out) noexcept {
  while (!s.empty() && (s.front() == ' ' || s.front() == '+')) s.remove_prefix(1);
  while (!s.empty() && s.back() == ' ') s.remove_suffix(1);
  if (s.empty()) return false;
  auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), out);
  return ec == std::errc{} && p == s.data() + s.size();
}

namespace detail {
inline void skip_ws(std::string_view in, std::size_t& i) noexcept {
  while (i < in.size() && (in[i] == ' ' || in[i] == '\t' || in[i] == '\n' || in[i] == '\r')) ++i;
}
/// At an opening quote; leaves i after the closing quote. Returns false if unterminated.
inline bool scan_string(std::string_view in, std::size_t& i, std::string_view& out) noexcept {
  const std::size_t start = ++i;
  while (i < in.size()) {
    if (in[i] == '\\') {
      i += 2;
      continue;
    }
    if (in[i] == '"') {
      out = in.substr(start, i - start);
      ++i;
      return true;
    }
    if (static_cast<unsigned char>(in[i]) < 0x20) return false;
    ++i;
  }
  return false;
}
/// Skips any JSON value (used for nested values we do not need). Depth-limited.
inline bool skip_value(std::string_view in, std::size_t& i, int depth = 0) noexcept {
  if (depth > 32) return false;
  skip_ws(in, i);
  if (i >= in.size()) return false;
  const char c = in[i];
  if (c == '"') {
    std::string_view s;
    return scan_string(in, i, s);
  }
  if (c == '{' || c == '[') {
    const char close = c == '{' ? '}' : ']';
    ++i;
    skip_ws(in, i);
    if (i < in.size() && in[i] == close) {
      ++i;
      return true;
    }
    for (;;) {
      if (c == '{') {
        skip_ws(in, i);
        std::string_view k;
        if (i >= in.size() || in[i] != '"' || !scan_string(in, i, k)) return false;
        skip_ws(in, i);
        if (i >= in.size() || in[i] != ':') return false;
        ++i;
      }
      if (!skip_value(in, i, depth + 1)) return false;
      skip_ws(in, i);
      if (i >= in.size()) return false;
      if (in[i] == ',') {
        ++i;
        continue;
      }
      if (in[i] == close) {
        ++i;
        return true;
      }
      return false;
    }
  }
  const std::size_t start = i;
  while (i < in.size() &&
         (std::isalnum(static_cast<unsigned char>(in[i])) || in[i] == '-' || in[i] == '+' || in[i] == '.'))
    ++i;
  return i > start;
}
}  // namespace detail

/// Scans one object starting at the first non-blank byte of `in` (leading `[`/`,`/`]` of an
/// array of records are skipped). Calls `on_field(std::string_view key, const value&)`.
/// Sets `consumed` to the bytes used, also on error, so a caller can resynchronise.
/// Returns ok, need_more (only blanks/separators left) or bad_json.
template <typename OnField>
errc scan_object(std::string_view in, std::size_t& consumed, OnField&& on_field) noexcept {
  std::size_t i = 0;
  while (i < in.size() && (in[i] == ' ' || in[i] == '\t' || in[i] == '\n' || in[i] == '\r' || in[i] == '[' ||
                           in[i] == ']' || in[i] == ',' || in[i] == '\0'))
    ++i;
  consumed = i;
  if (i == in.size()) return errc::need_more;
  auto fail = [&]() noexcept {
    // Resynchronise at the next '{' (or the end) so one bad record does not hide the next.
    auto next = in.find('{', consumed + 1);
    consumed = next == std::string_view::npos ? in.size() : next;
    return errc::bad_json;
  };
  if (in[i] != '{') return fail();
  ++i;
  detail::skip_ws(in, i);
  if (i < in.size() && in[i] == '}') {
    consumed = i + 1;
    return errc::ok;
  }
  for (;;) {
    detail::skip_ws(in, i);
    std::string_view key;
    if (i >= in.size() || in[i] != '"' || !detail::scan_string(in, i, key)) return fail();
    detail::skip_ws(in, i);
    if (i >= in.size() || in[i] != ':') return fail();
    ++i;
    detail::skip_ws(in, i);
    if (i >= in.size()) return fail();
    value v;
    const char c = in[i];
    if (c == '"') {
      v.type = kind::string;
      if (!detail::scan_string(in, i, v.text)) return fail();
    } else if (c == '[') {
      // An array of numbers (native format) is read; anything else in it makes it `other`.
      const std::size_t start = i;
      ++i;
      v.type = kind::number_array;
      for (;;) {
        detail::skip_ws(in, i);
        if (i < in.size() && in[i] == ']' && v.count == 0) {
          ++i;
          break;
        }
        const std::size_t ns = i;
        while (i < in.size() && in[i] != ',' && in[i] != ']' && in[i] != ' ') ++i;
        double d = 0;
        if (v.type == kind::number_array && json::to_double(in.substr(ns, i - ns), d)) {
          if (v.count < v.numbers.size()) v.numbers[v.count] = d;
          ++v.count;
        } else {
          v.type = kind::other;
          i = start;
          if (!detail::skip_value(in, i)) return fail();
          break;
        }
        detail::skip_ws(in, i);
        if (i < in.size() && in[i] == ',') {
          ++i;
          continue;
        }
        if (i < in.size() && in[i] == ']') {
          ++i;
          break;
        }
        return fail();
      }
      v.text = in.substr(start, i - start);
    } else if (c == '{') {
      const std::size_t start = i;
      if (!detail::skip_value(in, i)) return fail();
      v.type = kind::other;
      v.text = in.substr(start, i - start);
    } else {
      const std::size_t start = i;
      if (!detail::skip_value(in, i)) return fail();
      v.text = in.substr(start, i - start);
      if (v.text == "null")
        v.type = kind::null;
      else if (v.text == "true" || v.text == "false") {
        v.type = kind::boolean;
        v.boolean = v.text == "true";
      } else
        v.type = kind::number;
      double d;
      if (v.type == kind::number && !json::to_double(v.text, d)) return fail();
    }
    on_field(key, v);
    detail::skip_ws(in, i);
    if (i >= in.size()) return fail();
    if (in[i] == ',') {
      ++i;
      continue;
    }
    if (in[i] == '}') {
      consumed = i + 1;
      return errc::ok;
    }
    return fail();
  }
}

}  // namespace rinknav::protocol::json
