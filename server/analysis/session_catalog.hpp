#pragma once
/// The recordings in record_dir, for the daemon's /review: the list (date, duration, size,
/// and skaters and laps once reviewed), a session's review (cached beside the recording as
/// NAME.review.json: a line of its own, then the review — so a second visit is instant) and
/// deletion. Reviews run one at a time on
/// a thread of the catalog's own, never on the network thread. No sockets.
#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <istream>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "config/config.hpp"

namespace rinknav::analysis {

class session_catalog {
 public:
  /// cfg: the rink, loops and skaters a session without its own config is reviewed with (the
  /// daemon's); cfg_text: its text (config::for_recording), which such a cached review is for.
  session_catalog(config::config cfg, std::string dir, std::string_view cfg_text);
  ~session_catalog();
  session_catalog(const session_catalog&) = delete;
  session_catalog& operator=(const session_catalog&) = delete;

  /// `{"sessions":[{name, bytes, start_t, end_t, duration_s, recording, reviewed, skaters,
  /// laps}…] newest first, "can_delete":…}`; `recording` is the file being written.
  std::string list_json(const std::string& recording, bool can_delete);

  /// The review of the session `name` (a file in the folder), as (HTTP status, JSON body):
  /// 200 and the review, 404 for no such session, 500 if it does not read. `done` is called on
  /// the catalog's thread (or at once for a cached review or a bad name).
  using reply = std::function<void(unsigned status, std::string body)>;
  void review(const std::string& name, const std::string& recording, reply done);

  enum class removal { deleted, not_found, recording, failed };
  /// Deletes the session and its cached review; never the file being recorded.
  removal remove(const std::string& name, const std::string& recording);

  /// A session's name: a file name (no folder, not hidden) ending in .jsonl.
  static bool valid_name(const std::string& name);

 private:
  struct summary {  ///< what the list shows, kept while the file keeps its size
    std::uint64_t bytes = 0;
    double start_t = 0, end_t = 0;
    std::optional<std::vector<std::string>> skaters;
    std::optional<std::size_t> laps;
  };
  struct job {
    std::string name;
    bool cache;
    std::vector<reply> waiting;
  };
  struct cache_header {  ///< the first line of NAME.review.json
    int version = 0;
    std::uint64_t bytes = 0;   ///< the recording's size when reviewed
    std::string given_config;  ///< the fingerprint of the config given, if not the recorded one
    std::vector<std::string> skaters;
    std::size_t laps = 0;
  };
  static std::optional<cache_header> read_cache_header(std::istream& in);
  void run();
  std::optional<std::string> cached_review(const std::string& path, std::uint64_t bytes);
  bool still_valid(const std::optional<cache_header>& h, std::uint64_t bytes) const;
  summary& summary_of(const std::string& name, std::uint64_t bytes);

  const config::config cfg_;
  const std::string dir_;
  const std::string cfg_fingerprint_;
  std::mutex mutex_;
  std::condition_variable wake_;
  std::deque<job> jobs_;
  std::map<std::string, summary> summaries_;
  std::atomic<bool> stopping_{false};
  std::thread worker_;
};

}  // namespace rinknav::analysis
