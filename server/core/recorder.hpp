#pragma once
/// Session recording: every raw input with its receive time and source, as JSON lines
/// (`{"t_us":..,"ev":"udp|open|data|close|tx|state|config","src":"..","hex":".."}`; "config" is
/// the daemon's config the file begins with (config::for_recording), "state" is the
/// decoders' memory restored at start). A line is complete or
/// absent (whole lines per write(2)), so a crash loses at most the last unflushed second.
/// Replay reads the same lines.
#include <cstdint>
#include <functional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "protocol/recording.hpp"

namespace rinknav::core {

class recorder {
 public:
  /// Opens `dir/session-YYYYmmdd-HHMMSS.jsonl` (creating dir); check ok(). A file that grows
  /// past max_file_bytes is closed and the next one opened (the same name, -1, -2 …).
  recorder(const std::string& dir, std::int64_t now_utc_us, std::uint64_t max_file_bytes = default_max_file_bytes);
  /// Appends to the file at `file_path` (the simulator's sessions, the bridge's spool).
  explicit recorder(const std::string& file_path);
  ~recorder();
  recorder(const recorder&) = delete;
  recorder& operator=(const recorder&) = delete;
  /// The file is open and its last write succeeded.
  bool ok() const noexcept { return fd_ >= 0 && !failing_; }
  const std::string& path() const noexcept { return path_; }
  void append(std::int64_t t_us, std::string_view ev, std::string_view src, std::span<const std::uint8_t> bytes);
  /// A line every file of this session begins with (the daemon's config: a part after a
  /// rotation is reviewed with it too). Appended now, and first in each next file.
  void begin_files_with(std::int64_t t_us, std::string_view ev, std::string_view src,
                        std::span<const std::uint8_t> bytes);
  /// Writes the lines appended since the last flush, whole lines only: a crash loses at most
  /// them, never half a line. A failed write (a full disk) is undone, counted, logged once;
  /// recording goes on at the next flush that succeeds.
  void flush();
  std::uint64_t write_errors() const noexcept { return write_errors_; }
  std::uint64_t lines_lost() const noexcept { return lines_lost_; }
  /// Below this much free space nothing is written (the arena's disk is for more than us).
  static constexpr std::uint64_t min_free_bytes = 64ull << 20;
  static constexpr std::uint64_t default_max_file_bytes = 2ull << 30;

 private:
  bool open_file(const std::string& path);
  void next_file();
  std::string dir_, base_name_;
  std::string path_;
  int fd_ = -1;
  std::uint64_t file_bytes_ = 0, max_file_bytes_ = 0;
  int file_index_ = 0;
  std::string file_header_;  ///< begin_files_with's line
  std::string pending_;      ///< whole lines not yet written (its capacity reused: no allocation per record once warm)
  std::size_t pending_lines_ = 0;
  bool failing_ = false;
  std::uint64_t write_errors_ = 0, lines_lost_ = 0;
};

using protocol::recorded_event;

/// Where a session's review (server/analysis) is kept: the file's name without .jsonl, then
/// .review.json. Deleted with its session.
std::string review_cache_path(const std::string& session_path);

/// Deletes session files (`session-*.jsonl`) in dir, oldest first by modification time, while
/// they total over keep_bytes (0: no limit), and those last written over keep_age_us ago (0:
/// none); `current` (the file being written) is never deleted. Returns the files deleted.
std::vector<std::string> prune_recordings(const std::string& dir, std::uint64_t keep_bytes, std::int64_t keep_age_us,
                                          const std::string& current);

/// Replaces the file at path with text, whole or not at all (written beside it, synced, then
/// renamed over it: a crash leaves the old file or the new one). False on any error.
bool write_file_atomically(const std::string& path, std::string_view text);

/// Reads a session file line by line; malformed lines (a crash mid-line) are counted, skipped.
/// Returns false if the file cannot be opened.
bool read_session(const std::string& path, const std::function<void(const recorded_event&)>& on_event,
                  std::size_t& bad_lines);

}  // namespace rinknav::core
