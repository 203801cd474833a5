#pragma once
/// One error vocabulary for every codec (STYLE.md §3): parse errors travel in the same
/// std::error_code as socket errors and are counted by their enumerator name.
#include <string_view>
#include <system_error>

namespace rinknav::protocol {

enum class errc {
  ok = 0,
  need_more,       ///< input ends inside a record; feed more bytes
  bad_crc,         ///< P3 CRC does not match the record
  bad_length,      ///< P3 length field differs from the unescaped size, or a TLV overruns
  truncated,       ///< a record was cut off (a new 0x8E arrived before 0x8F)
  too_long,        ///< record exceeds the size cap (no real P3 record is > 1 KiB)
  bad_version,     ///< P3 version byte not 0, 1 or 2
  bad_escape,      ///< 0x8D followed by a byte that does not un-escape to 0x8D..0x8F
  garbage,         ///< bytes outside any record
  bad_json,        ///< malformed JSON text
  bad_csv,         ///< malformed CSV line
  no_header,       ///< CSV data line before any header
  missing_field,   ///< a required field is absent
  bad_value,       ///< a field is present but not a valid number / out of range
  bad_time,        ///< a timestamp string could not be parsed
  unknown_format,  ///< datagram matches no known format
};

const std::error_category& protocol_category() noexcept;

inline std::error_code make_error_code(errc e) noexcept { return {static_cast<int>(e), protocol_category()}; }

/// Short stable name, used as the `reason` label in metrics and in `{"error":...}` output.
std::string_view errc_name(errc e) noexcept;

}  // namespace rinknav::protocol

template <>
struct std::is_error_code_enum<rinknav::protocol::errc> : std::true_type {};
