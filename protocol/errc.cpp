#include "protocol/errc.hpp"

#include <string>

namespace rinknav::protocol {

std::string_view errc_name(errc e) noexcept {
  switch (e) {
    case errc::ok: return "ok";
    case errc::need_more: return "need_more";
    case errc::bad_crc: return "crc";
    case errc::bad_length: return "length";
    case errc::truncated: return "truncated";
    case errc::too_long: return "too_long";
    case errc::bad_version: return "version";
    case errc::bad_escape: return "escape";
    case errc::garbage: return "garbage";
    case errc::bad_json: return "json";
    case errc::bad_csv: return "csv";
    case errc::no_header: return "no_header";
    case errc::missing_field: return "missing_field";
    case errc::bad_value: return "bad_value";
    case errc::bad_time: return "bad_time";
    case errc::unknown_format: return "unknown_format";
  }
  return "unknown";
}

namespace {
class category final : public std::error_category {
 public:
  const char* name() const noexcept override { return "rinknav.protocol"; }
  std::string message(int ev) const override { return std::string(errc_name(static_cast<errc>(ev))); }
};
}  // namespace

const std::error_category& protocol_category() noexcept {
  static const category instance;
  return instance;
}

}  // namespace rinknav::protocol
