#include "config/config.hpp"

#include <arpa/inet.h>

#include <cstring>

#include <cctype>
#include <charconv>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <numbers>
#include <set>
#include <sstream>
#include <type_traits>

namespace rinknav::config {

namespace {

using nlohmann::json;

/// Thrown only inside this file and turned into the one-line message by parse().
struct config_error {
  std::string path;
  std::string reason;
};

[[noreturn]] void fail(const std::string& path, std::string reason) { throw config_error{path, std::move(reason)}; }

std::string join(const std::string& path, std::string_view key) {
  return path.empty() ? std::string(key) : path + "." + std::string(key);
}

/// Walks one JSON object, handing out its keys and refusing any it was not asked for.
class object_reader {
 public:
  object_reader(const json& j, std::string path) : j_(j), path_(std::move(path)) {
    if (!j_.is_object()) fail(path_.empty() ? "(root)" : path_, "expected an object");
  }
  /// Call after reading every key: any key not asked for is a typo and an error.
  void finish() const {
    for (auto it = j_.begin(); it != j_.end(); ++it)
      if (!seen_.count(it.key())) fail(join(path_, it.key()), "unknown key");
  }
  const json* get(const std::string& key) {
    seen_.insert(key);
    auto it = j_.find(key);
    return it == j_.end() ? nullptr : &*it;
  }
  std::string path(const std::string& key) const { return join(path_, key); }

  std::string str(const std::string& key, std::optional<std::string> def = std::nullopt) {
    const json* v = get(key);
    if (!v) {
      if (def) return *def;
      fail(path(key), "required");
    }
    if (!v->is_string()) fail(path(key), "expected a string");
    auto s = v->get<std::string>();
    if (s.empty()) fail(path(key), "must not be empty");
    return s;
  }
  /// A name that goes into every message, recording line and metric label: at most 63 bytes
  /// (a datagram's device id is cut there: a longer imu_device could never match) and no
  /// control characters.
  std::string id(const std::string& key) {
    auto s = str(key);
    if (s.size() > max_id_bytes) fail(path(key), "longer than 63 bytes");
    for (const char c : s)
      if (static_cast<unsigned char>(c) < 0x20 || c == 0x7F) fail(path(key), "contains a control character");
    return s;
  }
  std::optional<std::string> opt_id(const std::string& key) {
    if (!j_.contains(key)) {
      seen_.insert(key);
      return std::nullopt;
    }
    return id(key);
  }
  static constexpr std::size_t max_id_bytes = 63;
  std::optional<std::string> opt_str(const std::string& key) {
    if (!j_.contains(key)) {
      seen_.insert(key);
      return std::nullopt;
    }
    return str(key);
  }
  double number(const std::string& key, std::optional<double> def, double min, double max) {
    const json* v = get(key);
    if (!v) {
      if (def) return *def;
      fail(path(key), "required");
    }
    if (!v->is_number()) fail(path(key), "expected a number");
    const double d = v->get<double>();
    if (!(d >= min && d <= max)) {
      std::ostringstream o;
      o << "must be between " << min << " and " << max << " (got " << d << ")";
      fail(path(key), o.str());
    }
    return d;
  }
  std::optional<double> opt_number(const std::string& key, double min, double max) {
    if (!j_.contains(key)) {
      seen_.insert(key);
      return std::nullopt;
    }
    return number(key, std::nullopt, min, max);
  }
  std::optional<std::uint64_t> opt_integer(const std::string& key, std::uint64_t max) {
    const json* v = get(key);
    if (!v) return std::nullopt;
    if (!v->is_number_integer() || v->is_number_float()) fail(path(key), "expected an integer");
    if (v->is_number_integer() && !v->is_number_unsigned() && v->get<std::int64_t>() < 0)
      fail(path(key), "must not be negative");
    const auto u = v->get<std::uint64_t>();
    if (u > max) fail(path(key), "must be at most " + std::to_string(max));
    return u;
  }
  const json& array(const std::string& key, bool required) {
    static const json empty = json::array();
    const json* v = get(key);
    if (!v) {
      if (required) fail(path(key), "required");
      return empty;
    }
    if (!v->is_array()) fail(path(key), "expected an array");
    return *v;
  }
  std::array<double, 3> vec3(const std::string& key, std::array<double, 3> def) {
    const json* v = get(key);
    if (!v) return def;
    if (!v->is_array() || v->size() != 3) fail(path(key), "expected an array of 3 numbers");
    std::array<double, 3> out{};
    for (std::size_t i = 0; i < 3; ++i) {
      if (!(*v)[i].is_number()) fail(path(key) + "[" + std::to_string(i) + "]", "expected a number");
      out[i] = (*v)[i].get<double>();
    }
    return out;
  }

 private:
  const json& j_;
  std::string path_;
  std::set<std::string> seen_;
};

endpoint read_endpoint(object_reader& r, const std::string& key, const endpoint& def) {
  if (!r.get(key)) return def;
  const auto text = r.str(key);
  auto ep = parse_endpoint(text);
  if (!ep) fail(r.path(key), "expected \"HOST:PORT\" (got \"" + text + "\")");
  return *ep;
}

allow_list read_allow_list(object_reader& r, const std::string& key) {
  allow_list out;
  const json& a = r.array(key, false);
  for (std::size_t i = 0; i < a.size(); ++i) {
    const std::string at = r.path(key) + "[" + std::to_string(i) + "]";
    if (!a[i].is_string()) fail(at, "expected a string \"ADDRESS[/BITS]\"");
    const auto n = parse_network(a[i].get<std::string>());
    if (!n) fail(at, "expected \"ADDRESS[/BITS]\" such as \"10.20.0.0/16\" (got \"" + a[i].get<std::string>() + "\")");
    out.networks.push_back(*n);
  }
  if (r.get(key) && out.networks.empty()) fail(r.path(key), "empty: nobody could connect (leave it out to allow any)");
  return out;
}

/// The `fusion` section: sections of numbers, each one of params.hpp's names.
void read_fusion(const json& j, fusion::params& p) {
  object_reader top(j, "fusion");
  std::set<std::string> sections;
  fusion::visit_params(p, [&](const char* section, const char*, auto&, auto, auto) { sections.insert(section); });
  for (const auto& name : sections) {
    const json* sj = top.get(name);
    if (!sj) continue;
    object_reader r(*sj, top.path(name));
    fusion::visit_params(p, [&](const char* section, const char* key, auto& value, auto min, auto max) {
      if (name != section) return;
      using T = std::remove_reference_t<decltype(value)>;
      const json* v = r.get(key);
      if (!v) return;
      if constexpr (std::is_integral_v<T>) {
        if (!v->is_number_integer()) fail(r.path(key), "expected an integer");
      }
      const double d = r.number(key, std::nullopt, static_cast<double>(min), static_cast<double>(max));
      value = static_cast<T>(d);
    });
    r.finish();
  }
  top.finish();
}

/// "Sørmarka Arena" -> "sormarka-arena": a topic level and a client id of plain ASCII (the
/// Nordic letters spelled out, anything else not a letter or digit a dash).
std::string slug(std::string_view name) {
  std::string ascii;
  for (std::size_t i = 0; i < name.size(); ++i) {
    static constexpr std::pair<std::string_view, std::string_view> nordic[] = {
        {"ø", "o"}, {"Ø", "o"}, {"æ", "ae"}, {"Æ", "ae"}, {"å", "a"}, {"Å", "a"}, {"ä", "a"}, {"ö", "o"}, {"ü", "u"}};
    bool spelled = false;
    for (const auto& [from, to] : nordic)
      if (name.substr(i).starts_with(from)) {
        ascii += to;
        i += from.size() - 1;
        spelled = true;
        break;
      }
    if (!spelled) ascii.push_back(name[i]);
  }
  std::string s;
  for (const char ch : ascii) {
    const auto u = static_cast<unsigned char>(ch);
    if (std::isalnum(u) && u < 0x80)
      s.push_back(static_cast<char>(std::tolower(u)));
    else if (!s.empty() && s.back() != '-')
      s.push_back('-');
  }
  while (!s.empty() && s.back() == '-') s.pop_back();
  return s.empty() ? "rink" : s;
}

mqtt_config read_mqtt(const json& j, const std::string& rink_name) {
  object_reader r(j, "mqtt");
  mqtt_config m;
  const auto url = r.str("url");
  constexpr std::string_view scheme = "mqtt://";
  if (!url.starts_with(scheme)) fail(r.path("url"), "expected mqtt://HOST[:PORT]");
  const std::string rest = url.substr(scheme.size());
  if (rest.find(':') != std::string::npos) {  // HOST:PORT or [IPV6]:PORT
    const auto ep = parse_endpoint(rest);
    if (!ep) fail(r.path("url"), "expected mqtt://HOST[:PORT] with a port of 1 to 65535");
    m.host = ep->host;
    m.port = ep->port;
  } else {
    m.host = rest;
  }
  if (m.host.empty() || m.host.find('/') != std::string::npos) fail(r.path("url"), "expected mqtt://HOST[:PORT]");
  if (m.port == 0) fail(r.path("url"), "port 0 is no broker's");
  m.topic = r.str("topic", "rinknav/" + slug(rink_name));
  if (m.topic.find_first_of("#+") != std::string::npos || m.topic.back() == '/' || m.topic.front() == '/')
    fail(r.path("topic"), "a topic prefix: no wildcards (# +), no leading or trailing /");
  m.rate_hz = r.number("rate_hz", m.rate_hz, 1, 25);
  m.client_id = r.str("client_id", "rinknavd-" + slug(rink_name));
  if (m.client_id.size() > 23) m.client_id.resize(23);  // MQTT 3.1's limit, which brokers still apply
  r.finish();
  return m;
}

config read_config(const json& root) {
  config c;
  object_reader top(root, "");
  if (const json* l = top.get("listen")) {
    object_reader r(*l, "listen");
    c.listen.http = read_endpoint(r, "http", c.listen.http);
    c.listen.imu_udp = read_endpoint(r, "imu_udp", c.listen.imu_udp);
    c.listen.bridge_tcp = read_endpoint(r, "bridge_tcp", c.listen.bridge_tcp);
    if (const json* al = r.get("allow")) {
      object_reader ar(*al, r.path("allow"));
      c.listen.allow_http = read_allow_list(ar, "http");
      c.listen.allow_imu_udp = read_allow_list(ar, "imu_udp");
      c.listen.allow_bridge_tcp = read_allow_list(ar, "bridge_tcp");
      ar.finish();
    }
    if (r.get("token")) {
      const auto t = r.str("token");
      // Carried in a URL and a text line: only what a URL never encodes (RFC 3986 unreserved),
      // so a page's ?token= reaches the server as typed.
      if (t.size() < 16 || t.size() > 128) fail(r.path("token"), "must be 16 to 128 characters");
      for (const char ch : t)
        if (!std::isalnum(static_cast<unsigned char>(ch)) && ch != '-' && ch != '.' && ch != '_' && ch != '~')
          fail(r.path("token"), "only letters, digits and - . _ ~");
      c.listen.token = t;
    }
    r.finish();
  }
  if (const json* rk = top.get("rink")) {
    object_reader r(*rk, "rink");
    c.rink.name = r.str("name", c.rink.name);
    c.rink.straight_m = r.number("straight_m", c.rink.straight_m, 10, 500);
    c.rink.inner_radius_m = r.number("inner_radius_m", c.rink.inner_radius_m, 5, 100);
    c.rink.lane_width_m = r.number("lane_width_m", c.rink.lane_width_m, 1, 10);
    r.finish();
  }
  const double lap = lap_length_m(c.rink);

  std::set<std::string> decoder_ids;
  std::set<std::uint32_t> decoder_p3_ids;
  const json& decoders = top.array("decoders", false);
  for (std::size_t i = 0; i < decoders.size(); ++i) {
    const std::string path = "decoders[" + std::to_string(i) + "]";
    object_reader r(decoders[i], path);
    decoder_config d;
    d.id = r.id("id");
    if (!decoder_ids.insert(d.id).second) fail(r.path("id"), "duplicate decoder id \"" + d.id + "\"");
    d.host = r.opt_str("host");
    if (auto p = r.opt_integer("port", 65535)) d.port = static_cast<std::uint16_t>(*p);
    if (auto id = r.opt_integer("decoder_id", 0xFFFFFFFFu)) {
      d.decoder_id = static_cast<std::uint32_t>(*id);
      if (!decoder_p3_ids.insert(*d.decoder_id).second) fail(r.path("decoder_id"), "duplicate decoder_id");
    }
    d.clock_offset_s = r.opt_number("clock_offset_s", -1e10, 1e10);
    d.silence_s = r.number("silence_s", d.silence_s, 1.0, 600.0);
    r.finish();
    if (!d.host && !d.decoder_id) fail(path, "needs \"host\" (server dials it) or \"decoder_id\" (bridged records)");
    c.decoders.push_back(std::move(d));
  }

  std::set<std::string> loop_names;
  const json& loops = top.array("loops", false);
  for (std::size_t i = 0; i < loops.size(); ++i) {
    object_reader r(loops[i], "loops[" + std::to_string(i) + "]");
    loop_config l;
    l.name = r.id("name");
    if (!loop_names.insert(l.name).second) fail(r.path("name"), "duplicate loop name \"" + l.name + "\"");
    l.s_m = r.number("s_m", std::nullopt, 0, lap - 1e-9);
    l.decoder = r.str("decoder");
    if (!decoder_ids.count(l.decoder)) fail(r.path("decoder"), "no decoder with id \"" + l.decoder + "\"");
    for (const auto& other : c.loops)
      if (other.decoder == l.decoder)
        fail(r.path("decoder"), "decoder \"" + l.decoder + "\" already reads loop \"" + other.name + "\"");
    r.finish();
    c.loops.push_back(std::move(l));
  }

  std::set<std::string> skater_ids, devices;
  std::set<std::uint32_t> transponders;
  const json& skaters = top.array("skaters", false);
  for (std::size_t i = 0; i < skaters.size(); ++i) {
    object_reader r(skaters[i], "skaters[" + std::to_string(i) + "]");
    skater_config s;
    s.id = r.id("id");
    if (!skater_ids.insert(s.id).second) fail(r.path("id"), "duplicate skater id \"" + s.id + "\"");
    s.name = r.str("name", s.id);
    if (auto t = r.opt_integer("transponder", 0xFFFFFFFFu)) {
      s.transponder = static_cast<std::uint32_t>(*t);
      if (!transponders.insert(*s.transponder).second) fail(r.path("transponder"), "transponder already assigned");
    }
    s.imu_device = r.opt_id("imu_device");
    if (s.imu_device && !devices.insert(*s.imu_device).second) fail(r.path("imu_device"), "device already assigned");
    if (const json* cal = r.get("imu_calibration")) {
      object_reader cr(*cal, r.path("imu_calibration"));
      imu_calibration k;
      k.acc_offset_mps2 = cr.vec3("acc_offset_mps2", k.acc_offset_mps2);
      k.acc_scale = cr.vec3("acc_scale", k.acc_scale);
      k.gyro_offset_rad_s = cr.vec3("gyro_offset_rad_s", k.gyro_offset_rad_s);
      k.gyro_scale = cr.vec3("gyro_scale", k.gyro_scale);
      for (int a = 0; a < 3; ++a) {
        if (!(k.acc_scale[a] > 0.5 && k.acc_scale[a] < 1.5))
          fail(cr.path("acc_scale"), "scale must be between 0.5 and 1.5");
        if (!(k.gyro_scale[a] > 0.5 && k.gyro_scale[a] < 1.5))
          fail(cr.path("gyro_scale"), "scale must be between 0.5 and 1.5");
      }
      cr.finish();
      s.calibration = k;
    }
    const std::string carrier_name = r.str("carrier", "skater");
    if (carrier_name == "box")
      s.carrier = carrier::box;
    else if (carrier_name != "skater")
      fail(r.path("carrier"), "expected \"skater\" or \"box\" (got \"" + carrier_name + "\")");
    r.finish();
    if (!s.transponder && !s.imu_device)
      fail("skaters[" + std::to_string(i) + "]", "needs \"transponder\" and/or \"imu_device\"");
    c.skaters.push_back(std::move(s));
  }
  if (const json* m = top.get("mqtt")) {
    c.mqtt = read_mqtt(*m, c.rink.name);
    // Each skater is a topic level ({topic}/ID/estimate): a '/' would make two, and a
    // wildcard a topic no broker takes.
    for (std::size_t i = 0; i < c.skaters.size(); ++i)
      if (c.skaters[i].id.find_first_of("/+#") != std::string::npos)
        fail("skaters[" + std::to_string(i) + "].id",
             "contains / + or #, which an MQTT topic level cannot (mqtt is set)");
  }
  c.record_dir = top.str("record_dir", c.record_dir);
  c.record_keep_gb = top.number("record_keep_gb", c.record_keep_gb, 0, 1e6);
  c.record_keep_days = top.number("record_keep_days", c.record_keep_days, 0, 36500);
  if (const json* f = top.get("fusion")) read_fusion(*f, c.fusion);
  top.finish();
  return c;
}

}  // namespace

std::optional<endpoint> parse_endpoint(std::string_view text) {
  std::string_view host, port;
  if (text.starts_with("[")) {
    auto close = text.find(']');
    if (close == std::string_view::npos || close + 1 >= text.size() || text[close + 1] != ':') return std::nullopt;
    host = text.substr(1, close - 1);
    port = text.substr(close + 2);
  } else {
    auto colon = text.rfind(':');
    if (colon == std::string_view::npos) return std::nullopt;
    host = text.substr(0, colon);
    port = text.substr(colon + 1);
  }
  unsigned p = 0;
  auto [ptr, ec] = std::from_chars(port.data(), port.data() + port.size(), p);
  if (host.empty() || port.empty() || ec != std::errc{} || ptr != port.data() + port.size() || p > 65535)
    return std::nullopt;
  return endpoint{std::string(host), static_cast<std::uint16_t>(p)};
}

std::optional<network> parse_network(std::string_view text) {
  network n;
  std::string addr(text.substr(0, text.find('/')));
  if (addr.find('\0') != std::string::npos) return std::nullopt;
  const bool has_bits = text.find('/') != std::string_view::npos;
  in_addr v4{};
  in6_addr v6{};
  int max_bits = 128, offset = 0;
  if (::inet_pton(AF_INET, addr.c_str(), &v4) == 1) {
    n.address[10] = n.address[11] = 0xff;  // ::ffff:a.b.c.d
    std::memcpy(n.address.data() + 12, &v4, 4);
    max_bits = 32;
    offset = 96;
  } else if (::inet_pton(AF_INET6, addr.c_str(), &v6) == 1) {
    std::memcpy(n.address.data(), &v6, 16);
  } else {
    return std::nullopt;
  }
  int bits = max_bits;
  if (has_bits) {
    const auto b = text.substr(text.find('/') + 1);
    auto [p, ec] = std::from_chars(b.data(), b.data() + b.size(), bits);
    if (b.empty() || ec != std::errc{} || p != b.data() + b.size() || bits < 0 || bits > max_bits) return std::nullopt;
  }
  n.prefix_bits = bits + offset;
  return n;
}

bool network::contains(const std::array<std::uint8_t, 16>& a) const noexcept {
  for (int bit = 0; bit < prefix_bits; bit += 8) {
    const int n = std::min(8, prefix_bits - bit);
    const auto mask = static_cast<std::uint8_t>(0xff << (8 - n));
    if ((a[bit / 8] & mask) != (address[bit / 8] & mask)) return false;
  }
  return true;
}

bool allow_list::allows(const std::array<std::uint8_t, 16>& a) const noexcept {
  if (networks.empty()) return true;
  for (const auto& n : networks)
    if (n.contains(a)) return true;
  return false;
}

double lap_length_m(const rink_config& r) noexcept {
  return 2 * r.straight_m + 2 * std::numbers::pi * (r.inner_radius_m + 0.5);
}

std::optional<config> parse(std::string_view text, std::string& error) {
  const json root = json::parse(text.begin(), text.end(), nullptr, false);
  if (root.is_discarded()) {
    // Re-parse with exceptions only to get the byte position of the syntax error.
    try {
      [[maybe_unused]] auto again = json::parse(text.begin(), text.end());
    } catch (const json::parse_error& e) {
      error = "config: (syntax): invalid JSON at byte " + std::to_string(e.byte);
      return std::nullopt;
    } catch (const json::exception&) {  // out_of_range 406: a number beyond a double (found by fuzz_config)
      error = "config: (syntax): a number too large for a double";
      return std::nullopt;
    }
    error = "config: (syntax): invalid JSON";
    return std::nullopt;
  }
  try {
    return read_config(root);
  } catch (const config_error& e) {
    error = "config: " + e.path + ": " + e.reason;
  } catch (const std::exception& e) {
    error = std::string("config: (root): ") + e.what();
  }
  return std::nullopt;
}

std::optional<std::string> for_recording(std::string_view json_text) {
  auto j = json::parse(json_text, nullptr, false);
  if (!j.is_object()) return std::nullopt;
  j.erase("listen");
  j.erase("mqtt");
  return j.dump(-1, ' ', false, json::error_handler_t::replace);
}

std::optional<config> load(const std::string& path, std::string& error) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    error = "config: " + path + ": cannot be read";
    return std::nullopt;
  }
  std::ostringstream ss;
  ss << in.rdbuf();
  return parse(ss.str(), error);
}

}  // namespace rinknav::config
