#pragma once
/// Mylaps / AMB P3: the binary record protocol timing decoders speak over TCP port 5403.
///
/// Record (all little-endian, lengths and CRC over the *unescaped* bytes):
///   8E | version u8 | length u16 | crc u16 | flags u16 | tor u16 | TLV* | 8F
/// TLV = tag u8, len u8, value[len]. Inside a record 0x8D/0x8E/0x8F travel as `8D, b+0x20`.
/// Facts and evidence: research/mylaps.md (§1). Pure code: no I/O, no clocks, never throws on input.
#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <variant>
#include <vector>

#include "protocol/errc.hpp"

namespace rinknav::protocol::p3 {

inline constexpr std::uint8_t start_of_record = 0x8E;
inline constexpr std::uint8_t end_of_record = 0x8F;
inline constexpr std::uint8_t escape_byte = 0x8D;
inline constexpr std::size_t header_size = 10;      ///< SOR..TOR
inline constexpr std::size_t min_record_size = 11;  ///< header + EOR, no TLVs
/// Largest unescaped record accepted; real records are 27..61 bytes, 1 KiB leaves room for
/// VERSION strings and unknown TORs while bounding memory per connection.
inline constexpr std::size_t max_record_size = 1024;

/// Type of record (TOR) values seen or documented (research/mylaps.md §1.5).
enum class tor : std::uint16_t {
  reset = 0x0000,
  passing = 0x0001,
  status = 0x0002,
  version = 0x0003,
  resend = 0x0004,
  clear_passing = 0x0005,
  unlock_functions = 0x001C,
  ping = 0x0020,
  get_time = 0x0024,
  error = 0xFFFF,
};

/// The AMB CRC-16: poly 0x1021, init 0xFFFF, `crc = T[(crc>>8)&0xFF] ^ (crc<<8) ^ byte`.
/// NOT CRC-16/CCITT-FALSE (which XORs the byte into the table index). "123456789" -> 0xA69D.
std::uint16_t crc16(std::span<const std::uint8_t> bytes) noexcept;

/// CRC of an unescaped record as stored at offset 4: computed with bytes 4..5 taken as zero.
std::uint16_t record_crc(std::span<const std::uint8_t> record) noexcept;

/// Splits a TCP byte stream into unescaped records (push parser, STYLE.md §2).
///
/// Usage: loop `n = put(in, st); in = in.subspan(n);` — on `st == ok` the record is in
/// `record()` (valid until the next put); on `need_more` all input was consumed; any other
/// status reports one rejected fragment (truncated, too_long, garbage) and parsing goes on.
/// A raw 0x8E never occurs inside a record, so it always starts a new record.
class stream_splitter {
 public:
  std::size_t put(std::span<const std::uint8_t> in, errc& status) noexcept;
  /// The last complete, unescaped record (SOR..EOR); empty before the first.
  std::span<const std::uint8_t> record() const noexcept { return {buffer_.data(), size_}; }
  /// True while bytes of an unfinished record are buffered.
  bool in_record() const noexcept { return state_ != state::idle && state_ != state::skipping; }

 private:
  enum class state : std::uint8_t { idle, body, escaped, skipping };
  state state_ = state::idle;
  bool garbage_reported_ = false;
  std::size_t size_ = 0;
  std::array<std::uint8_t, max_record_size> buffer_{};
};

/// PASSING (TOR 0x0001); every field optional because presence varies by decoder.
struct passing {
  std::optional<std::uint32_t> passing_number;  ///< 0x01, decoder-global running number
  std::optional<std::uint32_t> transponder;     ///< 0x03
  std::optional<std::uint64_t> rtc_time_us;     ///< 0x04, decoder clock, µs (epoch-scaled on v2)
  std::optional<std::uint16_t> strength;        ///< 0x05
  std::optional<std::uint16_t> hits;            ///< 0x06
  std::optional<std::uint16_t> flags;           ///< 0x08, bit meanings unknown
  std::optional<std::string> tran_code;         ///< 0x0A, ASCII e.g. "FL-94890"
  std::optional<std::uint64_t> utc_time_us;     ///< 0x10, GPS UTC, µs since 1970
};

/// STATUS (TOR 0x0002), sent by decoders about every 5 s.
struct status {
  std::optional<std::uint16_t> noise;            ///< 0x01
  std::optional<std::uint8_t> gps;               ///< 0x06, 0/1
  std::optional<std::int16_t> temperature;       ///< 0x07, raw (°C on AMB RC decoders)
  std::optional<std::uint8_t> satellites;        ///< 0x0A
  std::optional<std::uint8_t> input_voltage_dv;  ///< 0x0C, volts × 10
};

/// GET_TIME (TOR 0x0024). A request carries empty TLVs; a reply carries the values.
struct get_time {
  std::optional<std::uint64_t> rtc_time_us;  ///< 0x01, absent in a request
  std::optional<std::uint16_t> flags;        ///< 0x04
  std::optional<std::uint64_t> utc_time_us;  ///< 0x05
  bool is_request() const noexcept { return !rtc_time_us; }
};

/// RESEND (TOR 0x0004): ask the decoder to send passings FROM..UNTIL again.
struct resend {
  std::optional<std::uint32_t> from_passing;   ///< 0x01
  std::optional<std::uint32_t> until_passing;  ///< 0x02
};

/// VERSION (TOR 0x0003).
struct version_info {
  std::optional<std::uint8_t> decoder_type;   ///< 0x01
  std::optional<std::string> description;     ///< 0x02
  std::optional<std::string> version;         ///< 0x03
  std::optional<std::uint32_t> release_s;     ///< 0x04
  std::optional<std::uint16_t> build_number;  ///< 0x0A
};

/// ERROR (TOR 0xFFFF).
struct error_info {
  std::optional<std::uint16_t> code;       ///< 0x01 (1 CRC, 2 SOR missing, 3 header, 4 TOR, ...)
  std::optional<std::string> description;  ///< 0x02
};

/// UNLOCK_FUNCTIONS (0x001C): an RC4 feature-unlock challenge some decoders send at connect;
/// nothing has to answer it, so it is recognised and ignored.
struct unlock {};

/// A record type this codec does not interpret; kept for logging and recording.
struct other {};

/// One raw TLV as it appeared in the record.
struct tlv {
  std::uint8_t tag = 0;
  std::vector<std::uint8_t> value;
};

/// A decoded record: header, the general 0x81 decoder id, the typed body, and every TLV
/// whose tag the body did not interpret (unknown tags are kept, not errors).
struct record {
  std::uint8_t version = 0;
  std::uint16_t flags = 0;
  std::uint16_t tor = 0;
  std::optional<std::uint32_t> decoder_id;  ///< 0x81, valid in every TOR
  std::variant<other, passing, status, get_time, resend, version_info, error_info, unlock> body;
  std::vector<tlv> unknown;
};

/// Name of a TOR for output ("PASSING", "STATUS", "GET_TIME", ..., "0x0045" if unnamed).
std::string tor_name(std::uint16_t tor);

/// Decodes one unescaped record (as from stream_splitter::record()).
/// Checks framing, version, the length field and the CRC; then reads TLVs by tag.
/// Returns errc::ok and fills `out`, or the reason for rejection.
errc decode(std::span<const std::uint8_t> unescaped, record& out) noexcept;

/// Builds a record TLV by TLV and returns the escaped wire bytes (the one way to encode).
class record_builder {
 public:
  explicit record_builder(std::uint16_t tor, std::uint8_t version = 2);
  record_builder& empty(std::uint8_t tag);
  record_builder& u8(std::uint8_t tag, std::uint8_t v);
  record_builder& u16(std::uint8_t tag, std::uint16_t v);
  record_builder& u32(std::uint8_t tag, std::uint32_t v);
  record_builder& u64(std::uint8_t tag, std::uint64_t v);
  record_builder& bytes(std::uint8_t tag, std::span<const std::uint8_t> v);
  record_builder& text(std::uint8_t tag, std::string_view v);
  /// Unescaped record with length and CRC filled in.
  std::vector<std::uint8_t> unescaped() const;
  /// Wire bytes: the unescaped record with exactly 0x8D..0x8F escaped between SOR and EOR.
  std::vector<std::uint8_t> wire() const;

 private:
  std::vector<std::uint8_t> body_;  ///< header bytes 0..9 then TLVs
};

/// Escapes an unescaped record for the wire (0x8D..0x8F inside SOR..EOR become 8D, b+0x20).
std::vector<std::uint8_t> escape(std::span<const std::uint8_t> unescaped);

/// GET_TIME request: TOR 0x0024 with empty TLVs 0x01, 0x04, 0x05.
std::vector<std::uint8_t> encode_get_time_request();
/// RESEND request for passing numbers from..until (inclusive). With decoder_id (0x81), for a
/// bridge: it passes the request to that decoder alone, without the id (passing numbers are
/// each decoder's own).
std::vector<std::uint8_t> encode_resend(std::uint32_t from_passing, std::uint32_t until_passing,
                                        std::optional<std::uint32_t> decoder_id = std::nullopt);
/// GET_TIME reply as a decoder sends it (used by the simulator and test decoders).
std::vector<std::uint8_t> encode_get_time_reply(std::uint64_t rtc_time_us, std::uint32_t decoder_id);
/// PASSING as a decoder sends it (simulator, tests); absent optionals are left out.
std::vector<std::uint8_t> encode_passing(const passing& p, std::uint32_t decoder_id);
/// STATUS as a decoder sends it (simulator, tests).
std::vector<std::uint8_t> encode_status(const status& s, std::uint32_t decoder_id);

}  // namespace rinknav::protocol::p3
