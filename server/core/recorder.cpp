#include "server/core/recorder.hpp"

#include <fcntl.h>
#include <spdlog/spdlog.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>

namespace rinknav::core {

recorder::recorder(const std::string& dir, std::int64_t now_us, std::uint64_t max_file_bytes)
    : dir_(dir), max_file_bytes_(max_file_bytes) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  const std::time_t secs = static_cast<std::time_t>(now_us / 1000000);
  std::tm tm{};
  gmtime_r(&secs, &tm);
  char name[64];
  std::strftime(name, sizeof name, "session-%Y%m%d-%H%M%S", &tm);
  base_name_ = name;
  next_file();
}

recorder::recorder(const std::string& file_path) : path_(file_path) { open_file(file_path); }

recorder::~recorder() {
  flush();
  if (fd_ >= 0) ::close(fd_);
}

bool recorder::open_file(const std::string& path) {
  if (fd_ >= 0) ::close(fd_);
  path_ = path;
  fd_ = ::open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  struct stat st {};
  file_bytes_ = fd_ >= 0 && ::fstat(fd_, &st) == 0 ? static_cast<std::uint64_t>(st.st_size) : 0;
  return fd_ >= 0;
}

void recorder::next_file() {
  // Two runs in the same second, or the next part of a long one, never share a file.
  for (;; ++file_index_) {
    const std::string name = file_index_ == 0 ? base_name_ : base_name_ + "-" + std::to_string(file_index_);
    const auto candidate = (std::filesystem::path(dir_) / (name + ".jsonl")).string();
    if (!std::filesystem::exists(candidate)) {
      open_file(candidate);
      if (!file_header_.empty()) {  // ahead of whatever is pending (flush empties it before a rotation)
        pending_.insert(0, file_header_);
        ++pending_lines_;
      }
      return;
    }
  }
}

void recorder::append(std::int64_t t_us, std::string_view ev, std::string_view src,
                      std::span<const std::uint8_t> bytes) {
  protocol::append_recorded_line(pending_, t_us, ev, src, bytes);  // straight into the pending lines: no copy
  ++pending_lines_;
  if (pending_.size() >= 1u << 20) flush();  // a burst: write now rather than hold it
}

void recorder::begin_files_with(std::int64_t t_us, std::string_view ev, std::string_view src,
                                std::span<const std::uint8_t> bytes) {
  file_header_.clear();
  protocol::append_recorded_line(file_header_, t_us, ev, src, bytes);
  pending_ += file_header_;
  ++pending_lines_;
}

void recorder::flush() {
  if (pending_.empty()) return;
  const auto fail = [&](const char* why) {
    if (!failing_) spdlog::error("recording {}: {}; going on without recording until it works", path_, why);
    failing_ = true;
    ++write_errors_;
    lines_lost_ += pending_lines_;
    pending_.clear();
    pending_lines_ = 0;
  };
  if (fd_ < 0) return fail("not open");  // counted, and never held in memory
  struct statvfs fs {};
  if (!dir_.empty() && ::fstatvfs(fd_, &fs) == 0 &&
      static_cast<std::uint64_t>(fs.f_bavail) * fs.f_frsize < min_free_bytes + pending_.size())
    return fail("disk nearly full");
  std::size_t done = 0;
  while (done < pending_.size()) {
    const ssize_t n = ::write(fd_, pending_.data() + done, pending_.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      // Undo a partial write: the file ends with a whole line, or the next one would be cut.
      if (done > 0 && ::ftruncate(fd_, static_cast<off_t>(file_bytes_)) != 0) file_bytes_ += done;
      return fail(std::strerror(errno));
    }
    done += static_cast<std::size_t>(n);
  }
  file_bytes_ += done;
  pending_.clear();
  pending_lines_ = 0;
  if (failing_) spdlog::info("recording {}: writing again", path_);
  failing_ = false;
  if (max_file_bytes_ && file_bytes_ >= max_file_bytes_ && !dir_.empty()) {
    spdlog::info("recording {}: {} MB, continued in the next file", path_, file_bytes_ >> 20);
    next_file();
  }
}

std::string review_cache_path(const std::string& session_path) {
  const std::string_view stem(session_path);
  return std::string(stem.ends_with(".jsonl") ? stem.substr(0, stem.size() - 6) : stem) + ".review.json";
}

std::vector<std::string> prune_recordings(const std::string& dir, std::uint64_t keep_bytes, std::int64_t keep_age_us,
                                          const std::string& current) {
  namespace fs = std::filesystem;
  struct session_file {
    fs::file_time_type written;
    std::uint64_t bytes;
    fs::path path;
  };
  std::vector<session_file> files;
  std::uint64_t total = 0;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    const auto name = it->path().filename().string();
    if (name.rfind("session-", 0) != 0 || !name.ends_with(".jsonl") || !it->is_regular_file(ec)) continue;
    std::error_code e2;
    const auto bytes = it->file_size(e2);
    const auto written = it->last_write_time(e2);
    if (e2) continue;
    total += bytes;
    if (fs::equivalent(it->path(), current, e2)) continue;  // counted, never deleted
    files.push_back({written, bytes, it->path()});
  }
  std::sort(files.begin(), files.end(), [](const auto& a, const auto& b) { return a.written < b.written; });
  const auto now = fs::file_time_type::clock::now();
  std::vector<std::string> deleted;
  for (const auto& f : files) {
    const bool too_much = keep_bytes && total > keep_bytes;
    const bool too_old = keep_age_us && now - f.written > std::chrono::microseconds(keep_age_us);
    if (!too_much && !too_old) continue;
    if (fs::remove(f.path, ec)) {
      total -= f.bytes;
      deleted.push_back(f.path.string());
      fs::remove(review_cache_path(f.path.string()), ec);
    }
  }
  return deleted;
}

bool write_file_atomically(const std::string& path, std::string_view text) {
  const std::string tmp = path + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return false;
  std::size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    done += static_cast<std::size_t>(n);
  }
  const bool ok = done == text.size() && ::fsync(fd) == 0;
  ::close(fd);
  if (!ok || std::rename(tmp.c_str(), path.c_str()) != 0) {
    ::unlink(tmp.c_str());
    return false;
  }
  return true;
}

bool read_session(const std::string& path, const std::function<void(const recorded_event&)>& on_event,
                  std::size_t& bad_lines) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  std::string line;
  bad_lines = 0;
  recorded_event e;
  while (std::getline(in, line)) {
    if (protocol::parse_recorded_line(line, e) == protocol::errc::ok) {
      on_event(e);
    } else {
      ++bad_lines;  // a line cut by a crash, or not ours
    }
  }
  return true;
}

}  // namespace rinknav::core
