#include "server/core/recorder.hpp"

#include <ctime>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "protocol/messages.hpp"

namespace rinknav::core {

recorder::recorder(const std::string& dir, std::int64_t now_us) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  const std::time_t secs = static_cast<std::time_t>(now_us / 1000000);
  std::tm tm{};
  gmtime_r(&secs, &tm);
  char name[64];
  std::strftime(name, sizeof name, "session-%Y%m%d-%H%M%S", &tm);
  path_ = (std::filesystem::path(dir) / (std::string(name) + ".jsonl")).string();
  // Two runs in the same second must not share a file.
  for (int i = 1; std::filesystem::exists(path_); ++i)
    path_ = (std::filesystem::path(dir) / (std::string(name) + "-" + std::to_string(i) + ".jsonl")).string();
  out_.open(path_, std::ios::binary | std::ios::app);
}

recorder::recorder(const std::string& file_path) : path_(file_path) {
  out_.open(path_, std::ios::binary | std::ios::app);
}

void recorder::append(std::int64_t t_us, std::string_view ev, std::string_view src,
                      std::span<const std::uint8_t> bytes) {
  static constexpr char hex[] = "0123456789abcdef";
  line_.clear();
  line_ += "{\"t_us\":";
  line_ += std::to_string(t_us);
  line_ += ",\"ev\":";
  protocol::msg::append_json_string(line_, ev);
  line_ += ",\"src\":";
  protocol::msg::append_json_string(line_, src);  // "decoder:ID" carries a config id
  line_ += ",\"hex\":\"";
  for (auto b : bytes) {
    line_.push_back(hex[b >> 4]);
    line_.push_back(hex[b & 15]);
  }
  line_ += "\"}\n";
  out_.write(line_.data(), static_cast<std::streamsize>(line_.size()));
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
