#include "protocol/messages.hpp"

#include <charconv>
#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>
#include <type_traits>

namespace rinknav::protocol::msg {

std::string_view source_name(source s) noexcept {
  switch (s) {
    case source::fused: return "fused";
    case source::loops: return "loops";
    case source::imu: return "imu";
  }
  return "loops";
}

namespace {

/// The length of the well-formed UTF-8 sequence at the start of s (RFC 3629: no overlong
/// forms, no surrogates, nothing beyond U+10FFFF), or 0.
std::size_t utf8_sequence_length(std::string_view s) noexcept {
  const auto b = [&](std::size_t i) { return static_cast<unsigned char>(s[i]); };
  const unsigned char c = b(0);
  std::size_t n;
  unsigned char lo = 0x80, hi = 0xBF;  // the allowed range of the second byte
  if (c >= 0xC2 && c <= 0xDF) {
    n = 2;
  } else if (c >= 0xE0 && c <= 0xEF) {
    n = 3;
    if (c == 0xE0) lo = 0xA0;  // overlong
    if (c == 0xED) hi = 0x9F;  // surrogates
  } else if (c >= 0xF0 && c <= 0xF4) {
    n = 4;
    if (c == 0xF0) lo = 0x90;  // overlong
    if (c == 0xF4) hi = 0x8F;  // beyond U+10FFFF
  } else {
    return 0;
  }
  if (s.size() < n || b(1) < lo || b(1) > hi) return 0;
  for (std::size_t i = 2; i < n; ++i)
    if (b(i) < 0x80 || b(i) > 0xBF) return 0;
  return n;
}

}  // namespace

void append_json_string(std::string& out, std::string_view s) {
  out.push_back('"');
  for (std::size_t i = 0; i < s.size();) {
    // A run that needs no escape in one append (every estimate's strings and every recorded
    // line's pass here).
    std::size_t plain_end = i;
    while (plain_end < s.size() && s[plain_end] >= 0x20 && s[plain_end] != '"' && s[plain_end] != '\\') ++plain_end;
    if (plain_end > i) {
      out.append(s.data() + i, plain_end - i);
      i = plain_end;
      continue;
    }
    const char c = s[i];
    if (static_cast<unsigned char>(c) >= 0x80) {
      // Whatever came in (a device id cut mid-character, Latin-1 bytes), a text frame must be
      // UTF-8 (RFC 6455 §8.1: a browser drops the connection otherwise).
      const std::size_t n = utf8_sequence_length(s.substr(i));
      if (n == 0) {
        out += "\\ufffd";
        ++i;
      } else {
        out.append(s.substr(i, n));
        i += n;
      }
      continue;
    }
    ++i;
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\r': out += "\\r"; break;
      case '\t': out += "\\t"; break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04x", c);
          out += buf;
        } else {
          out.push_back(c);
        }
    }
  }
  out.push_back('"');
}

void append_json_number(std::string& out, double v) {
  if (!std::isfinite(v)) v = 0;
  char buf[32];
  auto [p, ec] = std::to_chars(buf, buf + sizeof buf, v);
  out.append(buf, ec == std::errc{} ? p : buf);
}

void append_json_fixed(std::string& out, double v, int decimals) {
  if (!std::isfinite(v)) v = 0;
  char buf[48];
  auto [p, ec] = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::fixed, decimals);
  if (ec != std::errc{}) return append_json_number(out, v);  // beyond 1e40: not a rink value
  if (decimals > 0) {                                        // 12.500 -> 12.5, 3.000 -> 3
    while (p[-1] == '0') --p;
    if (p[-1] == '.') --p;
  }
  if (p - buf == 2 && buf[0] == '-' && buf[1] == '0') return out.push_back('0');  // -0.0001 rounds to 0
  out.append(buf, p);
}

namespace {

/// Minimal object writer: keeps the commas right, nothing else.
class object_writer {
 public:
  explicit object_writer(std::string& out) : out_(out) { out_.push_back('{'); }
  ~object_writer() { out_.push_back('}'); }
  object_writer& key(std::string_view k) {
    if (!first_) out_.push_back(',');
    first_ = false;
    append_json_string(out_, k);
    out_.push_back(':');
    return *this;
  }
  object_writer& str(std::string_view k, std::string_view v) {
    key(k);
    append_json_string(out_, v);
    return *this;
  }
  object_writer& fixed(std::string_view k, double v, int decimals) {
    key(k);
    append_json_fixed(out_, v, decimals);
    return *this;
  }
  object_writer& num(std::string_view k, double v) {
    key(k);
    append_json_number(out_, v);
    return *this;
  }
  object_writer& integer(std::string_view k, std::int64_t v) {
    key(k);
    out_ += std::to_string(v);
    return *this;
  }
  object_writer& boolean(std::string_view k, bool v) {
    key(k);
    out_ += v ? "true" : "false";
    return *this;
  }
  object_writer& opt_num(std::string_view k, const std::optional<double>& v) {
    if (v) num(k, *v);
    return *this;
  }
  std::string& raw() { return out_; }

 private:
  std::string& out_;
  bool first_ = true;
};

template <typename T, typename F>
void array(std::string& out, const std::vector<T>& items, F&& each) {
  out.push_back('[');
  for (std::size_t i = 0; i < items.size(); ++i) {
    if (i) out.push_back(',');
    each(items[i]);
  }
  out.push_back(']');
}

}  // namespace

void write(std::string& out, const hello& m) {
  object_writer w(out);
  w.str("type", "hello").integer("version", protocol_version).str("server", m.server);
  w.key("rink");
  {
    object_writer r(out);
    r.str("name", m.rink.name)
        .num("straight_m", m.rink.straight_m)
        .num("inner_radius_m", m.rink.inner_radius_m)
        .num("lane_width_m", m.rink.lane_width_m)
        .num("lap_m", m.rink.lap_m);
  }
  w.key("loops");
  array(out, m.loops, [&](const loop_info& l) { object_writer(out).str("name", l.name).num("s_m", l.s_m); });
  w.key("skaters");
  array(out, m.skaters, [&](const skater_info& s) { object_writer(out).str("id", s.id).str("name", s.name); });
}

void write(std::string& out, const estimate& m) {
  object_writer w(out);
  w.str("type", "estimate")
      .str("skater", m.skater)
      // To what the numbers mean (time to the µs, metres and m/s to the mm, angles to 0.1 mrad):
      // half the bytes of the shortest round trip, and a frame of 500 skaters 25 times a second
      // to 50 dashboards is mostly these.
      .fixed("t", m.t, 6)
      .fixed("x", m.x, 3)
      .fixed("y", m.y, 3)
      .fixed("s", m.s, 3)
      .integer("lap", m.lap)
      .fixed("distance_m", m.distance_m, 3)
      .fixed("speed", m.speed, 3)
      .fixed("vx", m.vx, 3)
      .fixed("vy", m.vy, 3)
      .fixed("heading", m.heading, 4)
      .fixed("sigma_pos", m.sigma_pos, 3)
      .fixed("sigma_speed", m.sigma_speed, 3)
      .str("source", source_name(m.src));
  if (m.stroke_rate_hz) w.fixed("stroke_rate_hz", *m.stroke_rate_hz, 3);
}

void write_estimates_frame(std::string& out, double t, std::span<const std::string_view> estimates) {
  out += "{\"type\":\"estimates\",\"t\":";
  append_json_number(out, t);
  out += ",\"estimates\":[";
  for (std::size_t i = 0; i < estimates.size(); ++i) {
    if (i) out.push_back(',');
    out += estimates[i];
  }
  out += "]}";
}

void write_frame_events_tail(std::string& out, std::span<const std::shared_ptr<const std::string>> events) {
  out += ",\"events\":[";
  for (std::size_t i = 0; i < events.size(); ++i) {
    if (i) out.push_back(',');
    out += *events[i];
  }
  out += "]}";
}

void write(std::string& out, const passing& m) {
  object_writer w(out);
  w.str("type", "passing");
  w.key("skater");
  if (m.skater)
    append_json_string(out, *m.skater);
  else
    out += "null";
  w.integer("transponder", m.transponder)
      .str("loop", m.loop)
      .str("decoder", m.decoder)
      .num("t", m.t)
      .integer("rtc_time_us", static_cast<std::int64_t>(m.rtc_time_us));
  if (m.passing_number) w.integer("passing_number", *m.passing_number);
}

void write(std::string& out, const lap& m) {
  object_writer(out)
      .str("type", "lap")
      .str("skater", m.skater)
      .integer("lap", m.lap)
      .num("lap_time", m.lap_time)
      .num("t", m.t);
}

void write(std::string& out, const split& m) {
  object_writer(out)
      .str("type", "split")
      .str("skater", m.skater)
      .str("loop", m.loop)
      .str("from_loop", m.from_loop)
      .num("split_time", m.split_time)
      .num("t", m.t)
      .str("source", m.fused ? "fused" : "loops");
}

void write(std::string& out, const status& m) {
  object_writer w(out);
  w.str("type", "status").num("t", m.t);
  w.key("decoders");
  array(out, m.decoders, [&](const decoder_status& d) {
    object_writer(out)
        .str("id", d.id)
        .boolean("connected", d.connected)
        .opt_num("clock_offset_s", d.clock_offset_s)
        .opt_num("last_status", d.last_status)
        .str("clock_source", d.clock_source);
  });
  w.key("devices");
  array(out, m.devices, [&](const device_status& d) {
    object_writer(out)
        .str("device", d.device)
        .str("skater", d.skater)
        .num("rate_hz", d.rate_hz)
        .num("first_seen", d.first_seen)
        .num("last_seen", d.last_seen)
        .opt_num("clock_offset_s", d.clock_offset_s);
  });
  w.key("unknown_devices");
  array(out, m.unknown_devices, [&](const unknown_device& d) {
    object_writer(out)
        .str("device", d.device)
        .num("last_seen", d.last_seen)
        .integer("datagrams", static_cast<std::int64_t>(d.datagrams));
  });
}

namespace {

/// The fields of one parsed message, read by name; the first missing or mistyped one is kept.
class field_reader {
 public:
  explicit field_reader(const nlohmann::json& doc) : doc_(doc) {}
  bool ok() const noexcept { return ok_; }
  void fail() noexcept { ok_ = false; }
  void num(const char* key, double& out) {
    const auto it = doc_.find(key);
    if (it == doc_.end() || !it->is_number())
      ok_ = false;
    else
      out = it->get<double>();
  }
  template <class Int>
  void integer(const char* key, Int& out) {
    const auto it = doc_.find(key);
    if (it == doc_.end() || !it->is_number_integer()) {
      ok_ = false;
    } else if constexpr (std::is_unsigned_v<Int>) {
      // A negative or too large number must not wrap into a valid-looking one.
      if (!it->is_number_unsigned() || it->get<std::uint64_t>() > std::numeric_limits<Int>::max())
        ok_ = false;
      else
        out = static_cast<Int>(it->get<std::uint64_t>());
    } else {
      out = it->get<Int>();
    }
  }
  void boolean(const char* key, bool& out) {
    const auto it = doc_.find(key);
    if (it == doc_.end() || !it->is_boolean())
      ok_ = false;
    else
      out = it->get<bool>();
  }
  void str(const char* key, std::string& out) {
    const auto it = doc_.find(key);
    if (it == doc_.end() || !it->is_string())
      ok_ = false;
    else
      out = it->get<std::string>();
  }
  void opt_num(const char* key, std::optional<double>& out) {
    const auto it = doc_.find(key);
    if (it == doc_.end() || it->is_null())
      out.reset();
    else if (!it->is_number())
      ok_ = false;
    else
      out = it->get<double>();
  }

 private:
  const nlohmann::json& doc_;
  bool ok_ = true;
};

/// Parses text as one object of the given type and hands its fields to `read`.
template <class Read>
errc parse_message(std::string_view text, std::string_view type, Read&& read) noexcept {
  try {
    const auto doc = nlohmann::json::parse(text.begin(), text.end(), nullptr, false);
    if (doc.is_discarded() || !doc.is_object()) return errc::bad_json;
    const auto t = doc.find("type");
    if (t == doc.end() || !t->is_string() || t->get<std::string>() != type) return errc::bad_value;
    field_reader f(doc);
    read(doc, f);
    return f.ok() ? errc::ok : errc::bad_value;
  } catch (...) {
    return errc::bad_value;
  }
}

}  // namespace

namespace {
/// doc[key], an array of objects, each read into a T by `read`; false if it is not that.
template <class T, class Read>
bool read_objects(const nlohmann::json& doc, const char* key, std::vector<T>& out, Read&& read) {
  const auto list = doc.find(key);
  if (list == doc.end() || !list->is_array()) return false;
  for (const auto& item : *list) {
    if (!item.is_object()) return false;
    field_reader f(item);
    T m;
    read(f, m);
    if (!f.ok()) return false;
    out.push_back(std::move(m));
  }
  return true;
}

void read_estimate(field_reader& f, estimate& m) {
  std::string src;
  f.str("skater", m.skater);
  f.num("t", m.t);
  f.num("x", m.x);
  f.num("y", m.y);
  f.num("s", m.s);
  f.integer("lap", m.lap);
  f.num("distance_m", m.distance_m);
  f.num("speed", m.speed);
  f.num("vx", m.vx);
  f.num("vy", m.vy);
  f.num("heading", m.heading);
  f.num("sigma_pos", m.sigma_pos);
  f.num("sigma_speed", m.sigma_speed);
  f.str("source", src);
  f.opt_num("stroke_rate_hz", m.stroke_rate_hz);
  if (src == "fused")
    m.src = source::fused;
  else if (src == "imu")
    m.src = source::imu;
  else if (src == "loops")
    m.src = source::loops;
  else
    f.fail();
}
}  // namespace

errc parse(std::string_view text, estimate& out) noexcept {
  estimate m;
  const errc e = parse_message(text, "estimate", [&](const nlohmann::json&, field_reader& f) { read_estimate(f, m); });
  if (e == errc::ok) out = std::move(m);
  return e;
}

errc parse(std::string_view text, std::vector<estimate>& out) noexcept {
  std::vector<estimate> all;
  const errc e = parse_message(text, "estimates", [&](const nlohmann::json& doc, field_reader& f) {
    const bool each_ok = read_objects(doc, "estimates", all, [](field_reader& one, estimate& m) {
      std::string type;
      one.str("type", type);
      if (type != "estimate") one.fail();
      read_estimate(one, m);
    });
    if (!each_ok) f.fail();
  });
  if (e == errc::ok) out = std::move(all);
  return e;
}

errc parse(std::string_view text, passing& out) noexcept {
  passing m;
  bool skater_ok = true;
  const errc e = parse_message(text, "passing", [&](const nlohmann::json& doc, field_reader& f) {
    const auto it = doc.find("skater");
    if (it != doc.end() && it->is_string())
      m.skater = it->get<std::string>();
    else
      skater_ok = it != doc.end() && it->is_null();
    f.integer("transponder", m.transponder);
    f.str("loop", m.loop);
    f.str("decoder", m.decoder);
    f.num("t", m.t);
    f.integer("rtc_time_us", m.rtc_time_us);
    if (doc.contains("passing_number")) {
      std::uint32_t n = 0;
      f.integer("passing_number", n);
      m.passing_number = n;
    }
  });
  if (e != errc::ok) return e;
  if (!skater_ok) return errc::bad_value;
  out = std::move(m);
  return errc::ok;
}

errc parse(std::string_view text, lap& out) noexcept {
  lap m;
  const errc e = parse_message(text, "lap", [&](const nlohmann::json&, field_reader& f) {
    f.str("skater", m.skater);
    f.integer("lap", m.lap);
    f.num("lap_time", m.lap_time);
    f.num("t", m.t);
  });
  if (e == errc::ok) out = std::move(m);
  return e;
}

errc parse(std::string_view text, status& out) noexcept {
  status m;
  const errc e = parse_message(text, "status", [&](const nlohmann::json& doc, field_reader& f) {
    f.num("t", m.t);
    const bool lists_ok =
        read_objects(doc, "decoders", m.decoders,
                     [](field_reader& d, decoder_status& s) {
                       d.str("id", s.id);
                       d.boolean("connected", s.connected);
                       d.opt_num("clock_offset_s", s.clock_offset_s);
                       d.opt_num("last_status", s.last_status);
                       d.str("clock_source", s.clock_source);
                     }) &&
        read_objects(doc, "devices", m.devices,
                     [](field_reader& d, device_status& s) {
                       d.str("device", s.device);
                       d.str("skater", s.skater);
                       d.num("rate_hz", s.rate_hz);
                       d.num("first_seen", s.first_seen);
                       d.num("last_seen", s.last_seen);
                       d.opt_num("clock_offset_s", s.clock_offset_s);
                     }) &&
        read_objects(doc, "unknown_devices", m.unknown_devices, [](field_reader& d, unknown_device& s) {
          d.str("device", s.device);
          d.num("last_seen", s.last_seen);
          d.integer("datagrams", s.datagrams);
        });
    if (!lists_ok) f.fail();
  });
  if (e == errc::ok) out = std::move(m);
  return e;
}

errc parse_subscribe(std::string_view text, subscribe& out) noexcept {
  try {
    const auto doc = nlohmann::json::parse(text.begin(), text.end(), nullptr, false);
    if (doc.is_discarded() || !doc.is_object()) return errc::bad_json;
    auto type = doc.find("type");
    if (type == doc.end() || !type->is_string() || *type != "subscribe") return errc::bad_value;
    subscribe s;
    if (auto it = doc.find("skaters"); it != doc.end()) {
      if (it->is_string() && *it == "*") {
        s.all_skaters = true;
      } else if (it->is_array()) {
        s.all_skaters = false;
        // Searched for every estimate: a short list of short ids, or refused.
        if (it->size() > subscribe::max_skaters) return errc::bad_value;
        for (const auto& id : *it) {
          if (!id.is_string() || id.get_ref<const std::string&>().size() > 63) return errc::bad_value;
          s.skaters.push_back(id.get<std::string>());
        }
      } else {
        return errc::bad_value;
      }
    }
    if (auto it = doc.find("frames"); it != doc.end()) {
      if (!it->is_boolean()) return errc::bad_value;
      s.frames = it->get<bool>();
    }
    if (auto it = doc.find("rate_hz"); it != doc.end()) {
      if (!it->is_number()) return errc::bad_value;
      const double r = it->get<double>();
      if (!(r == 0 || (r >= 1 && r <= 100))) return errc::bad_value;
      s.rate_hz = r;
    }
    out = std::move(s);
    return errc::ok;
  } catch (...) {
    return errc::bad_value;
  }
}

}  // namespace rinknav::protocol::msg
