#include "protocol/p3.hpp"

#include <cstdio>
#include <limits>

namespace rinknav::protocol::p3 {

namespace {

constexpr std::array<std::uint16_t, 256> make_crc_table() {
  std::array<std::uint16_t, 256> table{};
  for (unsigned i = 0; i < 256; ++i) {
    std::uint16_t c = static_cast<std::uint16_t>(i << 8);
    for (int bit = 0; bit < 8; ++bit)
      c = (c & 0x8000) ? static_cast<std::uint16_t>((c << 1) ^ 0x1021) : static_cast<std::uint16_t>(c << 1);
    table[i] = c;
  }
  return table;
}
constexpr auto crc_table = make_crc_table();

std::uint16_t crc_step(std::uint16_t crc, std::uint8_t b) noexcept {
  return static_cast<std::uint16_t>(crc_table[(crc >> 8) & 0xFF] ^ static_cast<std::uint16_t>(crc << 8) ^ b);
}

std::uint16_t get_u16(const std::uint8_t* p) noexcept { return static_cast<std::uint16_t>(p[0] | (p[1] << 8)); }

/// Little-endian unsigned of 1..8 bytes; nullopt for an empty (request) or oversize value.
std::optional<std::uint64_t> get_uint(std::span<const std::uint8_t> v) noexcept {
  if (v.empty() || v.size() > 8) return std::nullopt;
  std::uint64_t x = 0;
  for (std::size_t i = v.size(); i-- > 0;) x = (x << 8) | v[i];
  return x;
}

/// Stores the value into `field` if it fits the field's type; returns false otherwise so the
/// caller keeps the TLV as unknown instead of silently truncating it.
template <typename T>
bool set_uint(std::optional<T>& field, std::span<const std::uint8_t> v) noexcept {
  auto x = get_uint(v);
  if (!x) return v.empty();  // an empty TLV (request form) is valid and leaves the field unset
  if (*x > static_cast<std::uint64_t>(std::numeric_limits<T>::max())) return false;
  field = static_cast<T>(*x);
  return true;
}

bool set_text(std::optional<std::string>& field, std::span<const std::uint8_t> v) {
  std::string s(v.begin(), v.end());
  while (!s.empty() && s.back() == '\0') s.pop_back();  // fixed-width fields are NUL padded
  field = std::move(s);
  return true;
}

struct body_reader {
  std::span<const std::uint8_t> v;
  std::uint8_t tag;

  bool operator()(other&) const { return false; }
  bool operator()(unlock&) const { return false; }
  bool operator()(passing& p) const {
    switch (tag) {
      case 0x01: return set_uint(p.passing_number, v);
      case 0x03: return set_uint(p.transponder, v);
      case 0x04: return set_uint(p.rtc_time_us, v);
      case 0x05: return set_uint(p.strength, v);
      case 0x06: return set_uint(p.hits, v);
      case 0x08: return set_uint(p.flags, v);
      case 0x0A: return set_text(p.tran_code, v);
      case 0x10: return set_uint(p.utc_time_us, v);
      default: return false;
    }
  }
  bool operator()(status& s) const {
    switch (tag) {
      case 0x01: return set_uint(s.noise, v);
      case 0x06: return set_uint(s.gps, v);
      case 0x07: {
        std::optional<std::uint16_t> raw;
        if (!set_uint(raw, v)) return false;
        if (raw)
          s.temperature = static_cast<std::int16_t>(v.size() == 1 ? static_cast<std::int8_t>(*raw)
                                                                  : static_cast<std::int16_t>(*raw));
        return true;
      }
      case 0x0A: return set_uint(s.satellites, v);
      case 0x0C: return set_uint(s.input_voltage_dv, v);
      default: return false;
    }
  }
  bool operator()(get_time& g) const {
    switch (tag) {
      case 0x01: return set_uint(g.rtc_time_us, v);
      case 0x04: return set_uint(g.flags, v);
      case 0x05: return set_uint(g.utc_time_us, v);
      default: return false;
    }
  }
  bool operator()(resend& r) const {
    switch (tag) {
      case 0x01: return set_uint(r.from_passing, v);
      case 0x02: return set_uint(r.until_passing, v);
      default: return false;
    }
  }
  bool operator()(version_info& r) const {
    switch (tag) {
      case 0x01: return set_uint(r.decoder_type, v);
      case 0x02: return set_text(r.description, v);
      case 0x03: return set_text(r.version, v);
      case 0x04: return set_uint(r.release_s, v);
      case 0x0A: return set_uint(r.build_number, v);
      default: return false;
    }
  }
  bool operator()(error_info& e) const {
    switch (tag) {
      case 0x01: return set_uint(e.code, v);
      case 0x02: return set_text(e.description, v);
      default: return false;
    }
  }
};

}  // namespace

std::uint16_t crc16(std::span<const std::uint8_t> bytes) noexcept {
  std::uint16_t crc = 0xFFFF;
  for (auto b : bytes) crc = crc_step(crc, b);
  return crc;
}

std::uint16_t record_crc(std::span<const std::uint8_t> record) noexcept {
  std::uint16_t crc = 0xFFFF;
  for (std::size_t i = 0; i < record.size(); ++i) crc = crc_step(crc, (i == 4 || i == 5) ? 0 : record[i]);
  return crc;
}

std::size_t stream_splitter::put(std::span<const std::uint8_t> in, errc& status) noexcept {
  for (std::size_t i = 0; i < in.size(); ++i) {
    std::uint8_t b = in[i];
    if (b == start_of_record) {
      // A raw SOR always begins a record; a partial one before it is reported, not glued on.
      const bool abandoned = in_record();
      state_ = state::body;
      garbage_reported_ = false;
      size_ = 0;
      buffer_[size_++] = b;
      if (abandoned) {
        status = errc::truncated;
        return i + 1;
      }
      continue;
    }
    switch (state_) {
      case state::idle:
        if (!garbage_reported_) {
          garbage_reported_ = true;  // one report per run of junk, not one per byte
          status = errc::garbage;
          return i + 1;
        }
        continue;
      case state::skipping: continue;
      case state::escaped:
      case state::body:
        if (b == end_of_record) {
          // Raw EOR ends the record even right after 0x8D; decode() then rejects it.
          buffer_[size_++] = b;
          state_ = state::idle;
          status = errc::ok;
          return i + 1;
        }
        if (state_ == state::body && b == escape_byte) {
          state_ = state::escaped;
          continue;
        }
        if (state_ == state::escaped) {
          b = static_cast<std::uint8_t>(b - 0x20);
          state_ = state::body;
        }
        if (size_ + 1 >= max_record_size) {  // keep one slot for EOR
          state_ = state::skipping;
          status = errc::too_long;
          return i + 1;
        }
        buffer_[size_++] = b;
        continue;
    }
  }
  status = errc::need_more;
  return in.size();
}

std::string tor_name(std::uint16_t t) {
  switch (static_cast<tor>(t)) {
    case tor::reset: return "RESET";
    case tor::passing: return "PASSING";
    case tor::status: return "STATUS";
    case tor::version: return "VERSION";
    case tor::resend: return "RESEND";
    case tor::clear_passing: return "CLEAR_PASSING";
    case tor::unlock_functions: return "UNLOCK_FUNCTIONS";
    case tor::ping: return "PING";
    case tor::get_time: return "GET_TIME";
    case tor::error: return "ERROR";
  }
  char buf[8];
  std::snprintf(buf, sizeof buf, "0x%04X", t);
  return buf;
}

errc decode(std::span<const std::uint8_t> r, record& out) noexcept {
  try {
    out = record{};
    if (r.size() < min_record_size || r.front() != start_of_record || r.back() != end_of_record)
      return errc::bad_length;
    out.version = r[1];
    if (out.version > 2) return errc::bad_version;
    const std::uint16_t length = get_u16(&r[2]);
    // Host requests in the wild (ambp3client's GET_TIME) use version 0 with length 0.
    if (length != r.size() && !(length == 0 && out.version == 0)) return errc::bad_length;
    if (get_u16(&r[4]) != record_crc(r)) return errc::bad_crc;
    out.flags = get_u16(&r[6]);
    out.tor = get_u16(&r[8]);
    switch (static_cast<tor>(out.tor)) {
      case tor::passing: out.body = passing{}; break;
      case tor::status: out.body = status{}; break;
      case tor::get_time: out.body = get_time{}; break;
      case tor::resend: out.body = resend{}; break;
      case tor::version: out.body = version_info{}; break;
      case tor::error: out.body = error_info{}; break;
      case tor::unlock_functions: out.body = unlock{}; break;
      default: out.body = other{}; break;
    }
    const std::size_t end = r.size() - 1;
    for (std::size_t pos = header_size; pos < end;) {
      if (pos + 2 > end) return errc::bad_length;
      const std::uint8_t tag = r[pos];
      const std::size_t len = r[pos + 1];
      if (pos + 2 + len > end) return errc::bad_length;
      auto value = r.subspan(pos + 2, len);
      bool used = false;
      if (tag == 0x81) {
        used = set_uint(out.decoder_id, value);
      } else {
        used = std::visit(body_reader{value, tag}, out.body);
      }
      if (!used) out.unknown.push_back(tlv{tag, {value.begin(), value.end()}});
      pos += 2 + len;
    }
    return errc::ok;
  } catch (...) {
    return errc::bad_value;  // only std::bad_alloc can get here; never escape a codec
  }
}

record_builder::record_builder(std::uint16_t t, std::uint8_t version) {
  body_ = {start_of_record,
           version,
           0,
           0,
           0,
           0,
           0,
           0,
           static_cast<std::uint8_t>(t & 0xFF),
           static_cast<std::uint8_t>(t >> 8)};
}

record_builder& record_builder::empty(std::uint8_t tag) { return bytes(tag, {}); }

record_builder& record_builder::u8(std::uint8_t tag, std::uint8_t v) { return bytes(tag, std::span(&v, 1)); }

record_builder& record_builder::u16(std::uint8_t tag, std::uint16_t v) {
  const std::uint8_t b[2] = {static_cast<std::uint8_t>(v), static_cast<std::uint8_t>(v >> 8)};
  return bytes(tag, b);
}

record_builder& record_builder::u32(std::uint8_t tag, std::uint32_t v) {
  std::uint8_t b[4];
  for (int i = 0; i < 4; ++i) b[i] = static_cast<std::uint8_t>(v >> (8 * i));
  return bytes(tag, b);
}

record_builder& record_builder::u64(std::uint8_t tag, std::uint64_t v) {
  std::uint8_t b[8];
  for (int i = 0; i < 8; ++i) b[i] = static_cast<std::uint8_t>(v >> (8 * i));
  return bytes(tag, b);
}

record_builder& record_builder::bytes(std::uint8_t tag, std::span<const std::uint8_t> v) {
  body_.push_back(tag);
  body_.push_back(static_cast<std::uint8_t>(v.size()));
  body_.insert(body_.end(), v.begin(), v.end());
  return *this;
}

record_builder& record_builder::text(std::uint8_t tag, std::string_view v) {
  return bytes(tag, std::span(reinterpret_cast<const std::uint8_t*>(v.data()), v.size()));
}

std::vector<std::uint8_t> record_builder::unescaped() const {
  std::vector<std::uint8_t> r = body_;
  r.push_back(end_of_record);
  r[2] = static_cast<std::uint8_t>(r.size());
  r[3] = static_cast<std::uint8_t>(r.size() >> 8);
  const std::uint16_t crc = record_crc(r);
  r[4] = static_cast<std::uint8_t>(crc);
  r[5] = static_cast<std::uint8_t>(crc >> 8);
  return r;
}

std::vector<std::uint8_t> record_builder::wire() const { return escape(unescaped()); }

std::vector<std::uint8_t> escape(std::span<const std::uint8_t> r) {
  std::vector<std::uint8_t> out;
  out.reserve(r.size() + 8);
  for (std::size_t i = 0; i < r.size(); ++i) {
    const std::uint8_t b = r[i];
    const bool inside = i != 0 && i + 1 != r.size();
    if (inside && b >= escape_byte && b <= end_of_record) {
      out.push_back(escape_byte);
      out.push_back(static_cast<std::uint8_t>(b + 0x20));
    } else {
      out.push_back(b);
    }
  }
  return out;
}

std::vector<std::uint8_t> encode_get_time_request() {
  return record_builder(static_cast<std::uint16_t>(tor::get_time)).empty(0x01).empty(0x04).empty(0x05).wire();
}

std::vector<std::uint8_t> encode_resend(std::uint32_t from_passing, std::uint32_t until_passing,
                                        std::optional<std::uint32_t> decoder_id) {
  record_builder b(static_cast<std::uint16_t>(tor::resend));
  b.u32(0x01, from_passing).u32(0x02, until_passing);
  if (decoder_id) b.u32(0x81, *decoder_id);
  return b.wire();
}

std::vector<std::uint8_t> encode_get_time_reply(std::uint64_t rtc_time_us, std::uint32_t decoder_id) {
  return record_builder(static_cast<std::uint16_t>(tor::get_time))
      .u64(0x01, rtc_time_us)
      .u16(0x04, 0)
      .u32(0x81, decoder_id)
      .wire();
}

std::vector<std::uint8_t> encode_passing(const passing& p, std::uint32_t decoder_id) {
  record_builder b(static_cast<std::uint16_t>(tor::passing));
  if (p.passing_number) b.u32(0x01, *p.passing_number);
  if (p.transponder) b.u32(0x03, *p.transponder);
  if (p.rtc_time_us) b.u64(0x04, *p.rtc_time_us);
  if (p.strength) b.u16(0x05, *p.strength);
  if (p.hits) b.u16(0x06, *p.hits);
  if (p.flags) b.u16(0x08, *p.flags);
  if (p.tran_code) b.text(0x0A, *p.tran_code);
  if (p.utc_time_us) b.u64(0x10, *p.utc_time_us);
  b.u32(0x81, decoder_id);
  return b.wire();
}

std::vector<std::uint8_t> encode_status(const status& s, std::uint32_t decoder_id) {
  record_builder b(static_cast<std::uint16_t>(tor::status));
  if (s.noise) b.u16(0x01, *s.noise);
  if (s.temperature) b.u16(0x07, static_cast<std::uint16_t>(*s.temperature));
  if (s.input_voltage_dv) b.u8(0x0C, *s.input_voltage_dv);
  if (s.gps) b.u8(0x06, *s.gps);
  if (s.satellites) b.u8(0x0A, *s.satellites);
  b.u32(0x81, decoder_id);
  return b.wire();
}

}  // namespace rinknav::protocol::p3
