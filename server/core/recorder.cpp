#include "server/core/recorder.hpp"

#include <fcntl.h>
#include <spdlog/spdlog.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "protocol/messages.hpp"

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
      return;
    }
  }
}

void recorder::append(std::int64_t t_us, std::string_view ev, std::string_view src,
                      std::span<const std::uint8_t> bytes) {
  static constexpr char hex[] = "0123456789abcdef";
  // Straight into the pending lines: one buffer, no copy per record.
  pending_ += "{\"t_us\":";
  pending_ += std::to_string(t_us);
  pending_ += ",\"ev\":";
  protocol::msg::append_json_string(pending_, ev);
  pending_ += ",\"src\":";
  protocol::msg::append_json_string(pending_, src);  // "decoder:ID" carries a config id
  pending_ += ",\"hex\":\"";
  for (auto b : bytes) {
    pending_.push_back(hex[b >> 4]);
    pending_.push_back(hex[b & 15]);
  }
  pending_ += "\"}\n";
  ++pending_lines_;
  if (pending_.size() >= 1u << 20) flush();  // a burst: write now rather than hold it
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

bool read_session(const std::string& path, const std::function<void(const recorded_event&)>& on_event,
                  std::size_t& bad_lines) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  std::string line;
  bad_lines = 0;
  auto nib = [](char c) -> int {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    return -1;
  };
  while (std::getline(in, line)) {
    const auto j = nlohmann::json::parse(line, nullptr, false);
    if (j.is_discarded() || !j.is_object() || !j.contains("t_us") || !j.contains("hex")) {
      ++bad_lines;
      continue;
    }
    try {
      recorded_event e;
      e.t_us = j["t_us"].get<std::int64_t>();
      e.ev = j["ev"].get<std::string>();
      e.src = j["src"].get<std::string>();
      const auto& h = j["hex"].get_ref<const std::string&>();
      if (h.size() % 2) {
        ++bad_lines;
        continue;
      }
      e.bytes.resize(h.size() / 2);
      bool ok = true;
      for (std::size_t i = 0; i < e.bytes.size(); ++i) {
        const int a = nib(h[2 * i]), b = nib(h[2 * i + 1]);
        if (a < 0 || b < 0) {
          ok = false;
          break;
        }
        e.bytes[i] = static_cast<char>(a << 4 | b);
      }
      if (!ok) {
        ++bad_lines;
        continue;
      }
      on_event(e);
    } catch (const std::exception&) {
      ++bad_lines;
    }
  }
  return true;
}

}  // namespace rinknav::core
