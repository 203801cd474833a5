#include "protocol/ammc.hpp"

#include <charconv>
#include <nlohmann/json.hpp>

#include "protocol/time_parse.hpp"

namespace rinknav::protocol::ammc {

namespace {

using nlohmann::json;

template <typename T>
std::optional<T> get_uint(const json& o, const char* key) {
  auto it = o.find(key);
  if (it == o.end()) return std::nullopt;
  if (it->is_number_unsigned()) return static_cast<T>(it->get<std::uint64_t>());
  if (it->is_number_integer() && it->get<std::int64_t>() >= 0) return static_cast<T>(it->get<std::int64_t>());
  if (it->is_string()) {
    const auto& s = it->get_ref<const std::string&>();
    std::uint64_t v = 0;
    auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
    if (ec == std::errc{} && p == s.data() + s.size()) return static_cast<T>(v);
  }
  return std::nullopt;
}

errc read_one(const json& o, std::vector<message>& out) {
  if (!o.is_object()) return errc::bad_json;
  message m;
  if (auto it = o.find("msg"); it != o.end() && it->is_string()) m.msg = it->get<std::string>();
  std::string upper = m.msg;
  for (auto& c : upper) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  m.kind = upper == "PASSING" ? message_kind::passing : upper == "STATUS" ? message_kind::status : message_kind::other;
  if (auto it = o.find("decoder_id"); it != o.end()) {
    if (it->is_string()) {
      m.decoder_id = it->get<std::string>();
      std::string_view hex = m.decoder_id;
      if (hex.starts_with("0x") || hex.starts_with("0X")) hex.remove_prefix(2);
      std::uint32_t v = 0;
      auto [p, ec] = std::from_chars(hex.data(), hex.data() + hex.size(), v, 16);
      if (ec == std::errc{} && p == hex.data() + hex.size() && !hex.empty()) m.decoder_id_value = v;
    } else if (it->is_number_unsigned()) {
      m.decoder_id_value = it->get<std::uint32_t>();
      m.decoder_id = std::to_string(*m.decoder_id_value);
    }
  }
  if (m.kind == message_kind::passing) {
    m.passing_number = get_uint<std::uint32_t>(o, "passing_number");
    m.transponder = get_uint<std::uint32_t>(o, "transponder");
    m.strength = get_uint<std::uint32_t>(o, "strength");
    m.hits = get_uint<std::uint32_t>(o, "hits");
    if (auto it = o.find("tran_code"); it != o.end() && it->is_string()) m.tran_code = it->get<std::string>();
    auto it = o.find("rtc_time");
    if (it == o.end() || (!m.transponder && !m.tran_code)) return errc::missing_field;
    if (!it->is_string()) return errc::bad_value;
    m.rtc_time_us = parse_datetime_us(it->get_ref<const std::string&>());
    if (!m.rtc_time_us) return errc::bad_time;
  }
  out.push_back(std::move(m));
  return errc::ok;
}

}  // namespace

errc parse(std::string_view text, std::vector<message>& out) noexcept {
  try {
    const json doc = json::parse(text.begin(), text.end(), nullptr, /*allow_exceptions=*/false);
    if (doc.is_discarded()) return errc::bad_json;
    if (!doc.is_array()) return read_one(doc, out);
    errc first_error = errc::ok;
    for (const auto& item : doc) {
      const errc e = read_one(item, out);
      if (e != errc::ok && first_error == errc::ok) first_error = e;
    }
    return first_error;
  } catch (...) {
    return errc::bad_value;
  }
}

}  // namespace rinknav::protocol::ammc
