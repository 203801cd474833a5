/// rinknav-decode: the codecs on the command line (like gpsdecode). Reads a byte stream and
/// prints one JSON object per record; a summary goes to stderr at the end.
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iostream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "protocol/ammc.hpp"
#include "protocol/imu.hpp"
#include "protocol/p3.hpp"

namespace p3 = rinknav::protocol::p3;
using rinknav::protocol::errc;
using rinknav::protocol::errc_name;
using ordered = nlohmann::ordered_json;

namespace {

struct counters {
  std::size_t records = 0;
  std::size_t rejected = 0;
};

void emit(const ordered& j) { std::cout << j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) << '\n'; }

void emit_error(const char* cls, errc e, counters& c) {
  ++c.rejected;
  emit(ordered{{"class", cls}, {"error", errc_name(e)}});
}

template <typename T>
void put_opt(ordered& j, const char* key, const std::optional<T>& v) {
  if (v) j[key] = *v;
}

struct body_printer {
  ordered& j;
  void operator()(const p3::other&) const {}
  void operator()(const p3::unlock&) const {}
  void operator()(const p3::passing& p) const {
    put_opt(j, "passing_number", p.passing_number);
    put_opt(j, "transponder", p.transponder);
    put_opt(j, "rtc_time_us", p.rtc_time_us);
    put_opt(j, "strength", p.strength);
    put_opt(j, "hits", p.hits);
    put_opt(j, "flags", p.flags);
    put_opt(j, "tran_code", p.tran_code);
    put_opt(j, "utc_time_us", p.utc_time_us);
  }
  void operator()(const p3::status& s) const {
    put_opt(j, "noise", s.noise);
    put_opt(j, "gps", s.gps);
    put_opt(j, "temperature", s.temperature);
    put_opt(j, "satellites", s.satellites);
    put_opt(j, "input_voltage_dv", s.input_voltage_dv);
  }
  void operator()(const p3::get_time& g) const {
    if (g.is_request()) j["request"] = true;
    put_opt(j, "rtc_time_us", g.rtc_time_us);
    put_opt(j, "utc_time_us", g.utc_time_us);
  }
  void operator()(const p3::resend& r) const {
    put_opt(j, "from_passing", r.from_passing);
    put_opt(j, "until_passing", r.until_passing);
  }
  void operator()(const p3::version_info& v) const {
    put_opt(j, "decoder_type", v.decoder_type);
    put_opt(j, "description", v.description);
    put_opt(j, "version_string", v.version);
    put_opt(j, "release_s", v.release_s);
    put_opt(j, "build_number", v.build_number);
  }
  void operator()(const p3::error_info& e) const {
    put_opt(j, "code", e.code);
    put_opt(j, "description", e.description);
  }
};

void emit_p3(const p3::record& r) {
  ordered j{{"class", "p3"}, {"tor", r.tor}, {"record", p3::tor_name(r.tor)}, {"version", r.version}};
  std::visit(body_printer{j}, r.body);
  put_opt(j, "decoder_id", r.decoder_id);
  if (!r.unknown.empty()) {
    ordered tags = ordered::array();
    for (const auto& t : r.unknown) tags.push_back(t.tag);
    j["unknown_tags"] = tags;
  }
  emit(j);
}

void decode_p3(std::span<const std::uint8_t> bytes, p3::stream_splitter& sp, counters& c) {
  while (!bytes.empty()) {
    errc st;
    const auto n = sp.put(bytes, st);
    bytes = bytes.subspan(n);
    if (st == errc::need_more) break;
    if (st != errc::ok) {
      emit_error("p3", st, c);
      continue;
    }
    p3::record rec;
    const errc e = p3::decode(sp.record(), rec);
    if (e != errc::ok) {
      emit_error("p3", e, c);
      continue;
    }
    ++c.records;
    emit_p3(rec);
  }
}

std::vector<std::uint8_t> hex_to_bytes(std::string_view line, bool& ok) {
  std::vector<std::uint8_t> out;
  ok = true;
  int nibble = -1;
  for (char ch : line) {
    int v;
    if (ch >= '0' && ch <= '9')
      v = ch - '0';
    else if (ch >= 'a' && ch <= 'f')
      v = ch - 'a' + 10;
    else if (ch >= 'A' && ch <= 'F')
      v = ch - 'A' + 10;
    else if (ch == ' ' || ch == '\t' || ch == '\r')
      continue;
    else {
      ok = false;
      return out;
    }
    if (nibble < 0)
      nibble = v;
    else {
      out.push_back(static_cast<std::uint8_t>(nibble << 4 | v));
      nibble = -1;
    }
  }
  if (nibble >= 0) ok = false;
  return out;
}

void emit_imu(const rinknav::protocol::imu_sample& s) {
  ordered j{{"class", "imu"}, {"device", std::string(s.device.view())}, {"t_sensor", s.sensor_time_s()}};
  if (s.has_acc) j["acc"] = {s.specific_force_mps2[0], s.specific_force_mps2[1], s.specific_force_mps2[2]};
  if (s.has_gyro) {
    if (s.has_acc && s.gyro_time_s != s.acc_time_s) j["t_gyro"] = s.gyro_time_s;
    j["gyro"] = {s.rate_rad_s[0], s.rate_rad_s[1], s.rate_rad_s[2]};
  }
  if (s.wall_time_us) j["wall_time"] = static_cast<double>(*s.wall_time_us) / 1e6;
  if (s.sample_number) j["sample"] = *s.sample_number;
  emit(j);
}

void decode_sensorlog(std::string_view text, counters& c) {
  using namespace rinknav::protocol;
  imu_dedup dedup;
  const bool json = classify_datagram(text) == datagram_kind::json;
  sensorlog_csv_parser csv;
  bool warned_no_header = false;
  while (!text.empty()) {
    imu_sample s;
    errc st;
    const auto n = json ? parse_imu_json(text, s, st) : csv.parse(text, s, st);
    text.remove_prefix(std::max<std::size_t>(n, 1));
    if (st == errc::need_more) continue;
    if (st == errc::no_header && !warned_no_header) {
      warned_no_header = true;
      std::cerr << "rinknav-decode: CSV data before any header; dropping lines until a header arrives\n";
    }
    if (st != errc::ok) {
      emit_error("imu", st, c);
      continue;
    }
    if (!json && csv.layout_guessed() && !warned_no_header) {
      warned_no_header = true;
      std::cerr << "rinknav-decode: no CSV header; columns taken from a known SensorLog layout by count\n";
    }
    if (!dedup.accept(s)) continue;  // a repeat of the previous sample, not a new record
    ++c.records;
    emit_imu(s);
  }
}

void decode_ammc(std::string_view text, counters& c) {
  using namespace rinknav::protocol;
  // AMMC over WebSocket is one JSON value per message; files hold one per line.
  std::size_t start = 0;
  while (start < text.size()) {
    auto nl = text.find('\n', start);
    auto line = text.substr(start, nl == std::string_view::npos ? std::string_view::npos : nl - start);
    start = nl == std::string_view::npos ? text.size() : nl + 1;
    if (line.find_first_not_of(" \t\r") == std::string_view::npos) continue;
    std::vector<ammc::message> msgs;
    const errc e = ammc::parse(line, msgs);
    for (const auto& m : msgs) {
      ++c.records;
      ordered j{{"class", "ammc"}, {"record", m.msg}};
      put_opt(j, "passing_number", m.passing_number);
      put_opt(j, "transponder", m.transponder);
      put_opt(j, "rtc_time_us", m.rtc_time_us);
      put_opt(j, "strength", m.strength);
      put_opt(j, "hits", m.hits);
      put_opt(j, "tran_code", m.tran_code);
      put_opt(j, "decoder_id", m.decoder_id_value);
      emit(j);
    }
    if (e != errc::ok) emit_error("ammc", e, c);
  }
}

std::string detect(const std::string& data) {
  const auto first = data.find_first_not_of(" \t\r\n");
  if (first == std::string::npos) return "p3";
  // 0x8E is not printable text: a raw P3 stream (possibly after junk bytes) has one early on.
  if (data.substr(0, 4096).find(static_cast<char>(p3::start_of_record)) != std::string::npos) return "p3";
  const auto b = static_cast<unsigned char>(data[first]);
  if (b == '{' || b == '[') {
    const auto head = data.substr(first, 4096);
    return head.find("\"msg\"") != std::string::npos ? "ammc" : "sensorlog";
  }
  const auto line = data.substr(first, data.find('\n', first) - first);
  if (line.find_first_not_of("0123456789abcdefABCDEF \t\r") == std::string::npos) return "p3hex";
  return "sensorlog";
}

int usage() {
  std::cerr << "usage: rinknav-decode [--format auto|p3|p3hex|sensorlog|ammc] [FILE|-]\n";
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  std::string format = "auto", path = "-";
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    if (a == "--format" && i + 1 < argc)
      format = argv[++i];
    else if (a.rfind("--format=", 0) == 0)
      format = a.substr(9);
    else if (a == "-h" || a == "--help")
      return usage(), 0;
    else if (a.size() > 1 && a[0] == '-')
      return usage();
    else
      path = a;
  }
  if (format != "auto" && format != "p3" && format != "p3hex" && format != "sensorlog" && format != "ammc")
    return usage();
  std::string data;
  if (path == "-") {
    data.assign(std::istreambuf_iterator<char>(std::cin), {});
  } else {
    std::ifstream in(path, std::ios::binary);
    if (!in) {
      std::cerr << "rinknav-decode: cannot read " << path << ": " << std::strerror(errno) << "\n";
      return 1;
    }
    data.assign(std::istreambuf_iterator<char>(in), {});
  }
  if (format == "auto") format = detect(data);
  counters c;
  if (format == "p3") {
    p3::stream_splitter sp;
    decode_p3({reinterpret_cast<const std::uint8_t*>(data.data()), data.size()}, sp, c);
  } else if (format == "p3hex") {
    p3::stream_splitter sp;
    std::size_t start = 0;
    while (start < data.size()) {
      auto nl = data.find('\n', start);
      std::string_view line(data.data() + start, (nl == std::string::npos ? data.size() : nl) - start);
      start = nl == std::string::npos ? data.size() : nl + 1;
      if (line.find_first_not_of(" \t\r") == std::string_view::npos) continue;
      bool ok;
      auto bytes = hex_to_bytes(line, ok);
      if (!ok) {
        emit_error("p3", errc::garbage, c);
        continue;
      }
      decode_p3(bytes, sp, c);
    }
  } else if (format == "sensorlog") {
    decode_sensorlog(data, c);
  } else {
    decode_ammc(data, c);
  }
  std::cerr << nlohmann::ordered_json{{"class", "summary"}, {"records", c.records}, {"rejected", c.rejected}}.dump()
            << "\n";
  return 0;
}
