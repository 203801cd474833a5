#pragma once
/// Session recording: every raw input with its receive time and source, as JSON lines
/// (`{"t_us":..,"ev":"udp|open|data|close|tx","src":"..","hex":".."}`). A line is complete or
/// absent, so a crash loses at most the last unflushed second. Replay reads the same lines.
#include <cstdint>
#include <fstream>
#include <functional>
#include <span>
#include <string>
#include <string_view>

namespace rinknav::core {

class recorder {
 public:
  /// Opens `dir/session-YYYYmmdd-HHMMSS.jsonl` (creating dir); check ok().
  recorder(const std::string& dir, std::int64_t now_utc_us);
  /// Appends to the file at `file_path` (the simulator's sessions, the bridge's spool).
  explicit recorder(const std::string& file_path);
  bool ok() const noexcept { return out_.good(); }
  const std::string& path() const noexcept { return path_; }
  void append(std::int64_t t_us, std::string_view ev, std::string_view src, std::span<const std::uint8_t> bytes);
  void flush() { out_.flush(); }

 private:
  std::string path_;
  std::ofstream out_;
  std::string line_;  ///< reused buffer: no allocation per record once warm
};

/// One recorded event as read back.
struct recorded_event {
  std::int64_t t_us = 0;
  std::string ev, src;
  std::string bytes;
};

/// Reads a session file line by line; malformed lines (a crash mid-line) are counted, skipped.
/// Returns false if the file cannot be opened.
bool read_session(const std::string& path, const std::function<void(const recorded_event&)>& on_event,
                  std::size_t& bad_lines);

}  // namespace rinknav::core
