#include "server/analysis/session_catalog.hpp"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <spdlog/spdlog.h>
#include <nlohmann/json.hpp>

#include "protocol/recording.hpp"
#include "server/analysis/session_review.hpp"
#include "server/core/recorder.hpp"

namespace rinknav::analysis {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

/// The last line is looked for in the file's last bytes (a recorded line is at most a UDP
/// payload, 64 KiB, in hex: twice that).
constexpr std::uint64_t tail_bytes = 160 * 1024;

std::string error_json(const std::string& what) { return json{{"error", what}}.dump(); }

std::optional<double> line_time(std::string_view line) {
  protocol::recorded_event e;
  if (protocol::parse_recorded_line(line, e) != protocol::errc::ok) return std::nullopt;
  return static_cast<double>(e.t_us) / 1e6;
}

/// The first and last recorded input's times, from the file's first line and last whole line.
std::pair<double, double> first_and_last(const fs::path& path, std::uint64_t bytes) {
  std::ifstream in(path, std::ios::binary);
  std::string line;
  double first = 0, last = 0;
  while (std::getline(in, line))
    if (auto t = line_time(line)) {
      first = last = *t;
      break;
    }
  in.clear();
  in.seekg(static_cast<std::streamoff>(bytes > tail_bytes ? bytes - tail_bytes : 0));
  std::string tail((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::size_t end = tail.size();
  while (end > 0) {
    const auto start = tail.rfind('\n', end - 1);
    const std::size_t from = start == std::string::npos ? 0 : start + 1;
    if (auto t = line_time(std::string_view(tail).substr(from, end - from))) {
      last = *t;
      break;
    }
    if (start == std::string::npos) break;
    end = start;
  }
  return {first, last};
}

bool is_session_file(const fs::path& path) {
  std::error_code ec;
  return fs::symlink_status(path, ec).type() == fs::file_type::regular;
}

/// FNV-1a of the config text, in hex: the same on every build (std::hash need not be).
std::string fingerprint(std::string_view text) {
  std::uint64_t h = 14695981039346656037ull;
  for (const unsigned char c : text) h = (h ^ c) * 1099511628211ull;
  char out[17];
  std::snprintf(out, sizeof out, "%016llx", static_cast<unsigned long long>(h));
  return out;
}

}  // namespace

session_catalog::session_catalog(config::config cfg, std::string dir, std::string_view cfg_text)
    : cfg_(std::move(cfg)), dir_(std::move(dir)), cfg_fingerprint_(fingerprint(cfg_text)), worker_([this] { run(); }) {}

session_catalog::~session_catalog() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  wake_.notify_all();
  worker_.join();
}

bool session_catalog::valid_name(const std::string& name) {
  return !name.empty() && name.size() <= 255 && name.front() != '.' && name.ends_with(".jsonl") &&
         name.find_first_of("/\\") == std::string::npos && name.find('\0') == std::string::npos;
}

/// The cache file: one line of what the list shows and what makes it valid (the review's
/// version, the recording's size), then the review as sent. The list reads the first line
/// only, a visit sends the rest as it is: neither parses megabytes on the network thread.
std::optional<session_catalog::cache_header> session_catalog::read_cache_header(std::istream& in) {
  std::string line;
  if (!std::getline(in, line)) return std::nullopt;
  const auto j = json::parse(line, nullptr, false);
  if (!j.is_object()) return std::nullopt;
  cache_header h;
  h.version = j.value("version", 0);
  h.bytes = j.value("bytes", std::uint64_t{0});
  h.laps = j.value("laps", std::size_t{0});
  h.given_config = j.value("given_config", std::string());
  for (const auto& n : j.value("skaters", json::array()))
    if (n.is_string()) h.skaters.push_back(n.get<std::string>());
  return h;
}

/// A cached review is of this version of the review, of the recording at this size, and (if it
/// was made with the daemon's config, the recording having none) with the daemon's config now.
bool session_catalog::still_valid(const std::optional<cache_header>& h, std::uint64_t bytes) const {
  return h && h->version == review_version && h->bytes == bytes &&
         (h->given_config.empty() || h->given_config == cfg_fingerprint_);
}

std::optional<std::string> session_catalog::cached_review(const std::string& path, std::uint64_t bytes) {
  std::ifstream in(core::review_cache_path(path), std::ios::binary);
  const auto header = read_cache_header(in);
  if (!still_valid(header, bytes)) return std::nullopt;  // redone
  std::string body((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (body.empty()) return std::nullopt;
  return body;
}

session_catalog::summary& session_catalog::summary_of(const std::string& name, std::uint64_t bytes) {
  auto& s = summaries_[name];
  if (s.bytes == bytes && s.start_t != 0 && bytes != 0) return s;
  const auto path = fs::path(dir_) / name;
  s = summary{};
  s.bytes = bytes;
  std::tie(s.start_t, s.end_t) = first_and_last(path, bytes);
  if (s.start_t == 0) {  // nothing recorded yet (a session just begun): when the file was made
    std::error_code ec;
    const auto written = fs::last_write_time(path, ec);
    if (!ec)
      s.start_t = s.end_t =
          std::chrono::duration<double>(std::chrono::file_clock::to_sys(written).time_since_epoch()).count();
  }
  std::ifstream in(core::review_cache_path(path.string()), std::ios::binary);
  if (const auto h = read_cache_header(in); still_valid(h, bytes)) {
    s.skaters = h->skaters;
    s.laps = h->laps;
  }
  return s;
}

std::string session_catalog::list_json(const std::string& recording, bool can_delete) {
  json sessions = json::array();
  std::error_code ec;
  std::vector<std::pair<double, json>> rows;
  std::lock_guard lock(mutex_);
  for (fs::directory_iterator it(dir_, ec), end; !ec && it != end; it.increment(ec)) {
    const auto name = it->path().filename().string();
    if (!valid_name(name) || !is_session_file(it->path())) continue;
    std::error_code e2;
    const auto bytes = it->file_size(e2);
    if (e2) continue;
    const auto& s = summary_of(name, bytes);
    json row = {{"name", name},
                {"bytes", bytes},
                {"start_t", s.start_t},
                {"end_t", s.end_t},
                {"duration_s", std::max(0.0, s.end_t - s.start_t)},
                {"recording", fs::equivalent(it->path(), recording, e2)},
                {"reviewed", s.laps.has_value()},
                {"skaters", s.skaters ? json(*s.skaters) : json(nullptr)},
                {"laps", s.laps ? json(*s.laps) : json(nullptr)}};
    rows.emplace_back(s.start_t, std::move(row));
  }
  std::sort(rows.begin(), rows.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
  for (auto& [t, row] : rows) sessions.push_back(std::move(row));
  return json{{"sessions", std::move(sessions)}, {"can_delete", can_delete}}.dump(-1, ' ', false,
                                                                                  json::error_handler_t::replace);
}

void session_catalog::review(const std::string& name, const std::string& recording, reply done) {
  const auto path = fs::path(dir_) / name;
  std::error_code ec;
  if (!valid_name(name) || !is_session_file(path)) {
    done(404, error_json("no session " + name + " in " + dir_));
    return;
  }
  const bool growing = fs::equivalent(path, recording, ec);
  if (!growing) {
    if (auto text = cached_review(path.string(), fs::file_size(path, ec))) {
      done(200, std::move(*text));
      return;
    }
  }
  {
    std::lock_guard lock(mutex_);
    // Asked again while it runs or waits: one review, every asker answered.
    const auto same = std::find_if(jobs_.begin(), jobs_.end(), [&](const job& j) { return j.name == name; });
    if (same != jobs_.end()) {
      same->waiting.push_back(std::move(done));
      return;
    }
    jobs_.push_back({name, !growing, {}});
    jobs_.back().waiting.push_back(std::move(done));
  }
  wake_.notify_one();
}

void session_catalog::run() {
  for (;;) {
    std::string name;
    bool cache = false;
    {
      std::unique_lock lock(mutex_);
      wake_.wait(lock, [&] { return stopping_ || !jobs_.empty(); });
      if (stopping_) return;
      name = jobs_.front().name;
      cache = jobs_.front().cache;
    }
    const auto path = (fs::path(dir_) / name).string();
    std::string err;
    const auto started = std::chrono::steady_clock::now();
    const auto result = review_session(cfg_, path, err, &stopping_);
    if (stopping_) return;
    unsigned status = 200;
    std::string body;
    if (result) {
      body = review_json(*result);
      spdlog::info("review of {}: {} skaters in {:.1f} s", name, result->skaters.size(),
                   std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count());
      if (cache) {
        json header = {{"version", review_version}, {"bytes", result->bytes}, {"laps", 0}};
        if (!result->recorded_config) header["given_config"] = cfg_fingerprint_;
        header["skaters"] = json::array();
        for (const auto& sk : result->skaters) {
          header["skaters"].push_back(sk.name);
          header["laps"] = header["laps"].get<std::size_t>() + sk.laps.size();
        }
        const auto text = header.dump(-1, ' ', false, json::error_handler_t::replace) + "\n" + body;
        if (!core::write_file_atomically(core::review_cache_path(path), text))
          spdlog::warn("cannot keep the review beside {} (it is redone next time)", path);
      }
    } else {
      status = 500;
      body = error_json(err);
    }
    std::vector<reply> waiting;
    {
      std::lock_guard lock(mutex_);
      waiting = std::move(jobs_.front().waiting);
      jobs_.pop_front();
      if (result) summaries_.erase(name);  // the list reads the new review's skaters and laps
    }
    for (auto& w : waiting) w(status, body);
  }
}

session_catalog::removal session_catalog::remove(const std::string& name, const std::string& recording) {
  const auto path = fs::path(dir_) / name;
  std::error_code ec;
  if (!valid_name(name) || !is_session_file(path)) return removal::not_found;
  if (fs::equivalent(path, recording, ec)) return removal::recording;
  if (!fs::remove(path, ec)) return removal::failed;
  fs::remove(core::review_cache_path(path.string()), ec);
  std::lock_guard lock(mutex_);
  summaries_.erase(name);
  spdlog::info("session {} deleted from the review page", name);
  return removal::deleted;
}

}  // namespace rinknav::analysis
