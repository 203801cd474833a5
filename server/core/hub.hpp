#pragma once
/// The daemon's state and logic without any I/O library: every raw input enters here with its
/// receive time and source; it is recorded, parsed, aligned, routed to the skater pipelines,
/// and the resulting messages leave through `outputs`. Live mode and replay drive the same
/// hub, so the same input gives the same output. Time comes only from the arguments.
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <span>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include <spdlog/spdlog.h>

#include "config/config.hpp"
#include "protocol/imu.hpp"
#include "protocol/messages.hpp"
#include "protocol/p3.hpp"
#include "server/core/recorder.hpp"
#include "server/core/splits.hpp"
#include "server/core/text_table.hpp"
#include "server/fusion/clock_sync.hpp"
#include "server/fusion/odometer.hpp"
#include "server/fusion/skater_pipeline.hpp"
#include "server/fusion/track.hpp"

namespace rinknav::core {

enum class message_kind { estimate, passing, lap, split, status };

/// Every skater's latest estimate at one moment (`{"type":"estimates",...}`), and each of them
/// serialised on its own, for subscribers to some skaters only.
struct estimates_frame {
  std::int64_t t_us = 0;
  std::shared_ptr<const std::string> json;
  std::vector<std::pair<const std::string*, std::shared_ptr<const std::string>>> estimates;  ///< (skater id, message)
};

/// Where the hub's results go (the network layer, or stdout in replay).
struct outputs {
  virtual ~outputs() = default;
  /// A serialised message; `skater` is its skater's id (empty for status, and for a passing
  /// of a transponder no skater has).
  virtual void publish(message_kind kind, const std::string& skater, std::shared_ptr<const std::string> json) = 0;
  /// Whether an estimate of this skater at this time is taken on its own (the hub serialises
  /// and publishes it only then; a live daemon asks its subscribers, the rest take each).
  virtual bool wants_estimate(const std::string& /*skater*/, std::int64_t /*t_us*/) { return true; }
  /// An estimate wanted (its time given for subscribers' rate grids); by default published.
  virtual void publish_estimate(const std::string& skater, std::int64_t /*t_us*/,
                                std::shared_ptr<const std::string> json) {
    publish(message_kind::estimate, skater, std::move(json));
  }
  /// Whether anyone takes frames (the hub builds them, every frame_every_us, only then).
  virtual bool wants_frames() { return false; }
  virtual void publish_frame(const estimates_frame& /*frame*/) {}
  /// Bytes to send back on a TCP source (GET_TIME, RESEND). May be dropped if it is gone.
  virtual void send_to(const std::string& source, std::vector<std::uint8_t> bytes) = 0;
};

class hub {
 public:
  /// Frames at 25 Hz of hub time: what a dashboard draws; slower subscribers take every n-th.
  static constexpr std::int64_t frame_every_us = 40'000;
  /// A skater is in the frames while her latest estimate is younger than this.
  static constexpr std::int64_t frame_keep_us = 2'000'000;
  /// `rec` may be null (replay). `live` makes the hub schedule GET_TIME requests itself; in
  /// replay the recorded "tx" events stand for them.
  hub(const config::config& cfg, outputs& out, recorder* rec, bool live);

  void on_udp(std::int64_t now_us, const std::string& source, std::span<const std::uint8_t> datagram);
  /// A TCP link opened: `source` is "decoder:ID" (dialed) or "bridge:IP:PORT" (accepted).
  void on_tcp_open(std::int64_t now_us, const std::string& source);
  void on_tcp_data(std::int64_t now_us, const std::string& source, std::span<const std::uint8_t> bytes);
  void on_tcp_close(std::int64_t now_us, const std::string& source);
  /// Of the passing records a bridge link has carried since it opened (P3 passings and AMMC
  /// lines, in order), how many the hub is done with: all but those still held for their
  /// decoder's clock. What a bridge's acknowledgement counts (protocol/bridge_hello.hpp).
  std::uint64_t passings_taken(const std::string& source) const;
  /// Brings time forward: loops-only estimates on 100 ms ticks, status every 2 s, GET_TIME
  /// every 10 s (live), expiry of unknown devices, recording flush.
  void advance_to(std::int64_t now_us);

  std::string hello_json() const;
  /// The session so far, for a dashboard that connects mid-session (sent after the hello, as
  /// gpsd's watchers get the current state first): each skater's laps and splits as they were
  /// published (the last skater_splits::events_kept), and her speed over the last
  /// speeds_kept_s at 4 Hz.
  std::string history_json() const;
  static constexpr double speeds_kept_s = 60;
  std::string metrics_text() const;
  /// Each configured decoder's id, and whether a link carries it now (for /healthz).
  std::vector<std::pair<std::string, bool>> decoder_links() const;
  void set_ws_clients(std::size_t n, std::size_t taking_frames) noexcept {
    ws_clients_ = n;
    ws_frame_clients_ = taking_frames;
  }
  void add_queue_drops(std::uint64_t n) noexcept { queue_drops_ += n; }
  /// One recorded input, as it was received (the session file's events in order give the
  /// same output as the live run; pacing them in time is the caller's).
  void replay(const recorded_event& e);
  /// Replays a session file through this hub as fast as it goes; false if it cannot be read.
  bool replay(const std::string& path, std::size_t& bad_lines);
  /// Passings at this loop (an index into the config's loops) are published, laps and loop
  /// splits counted, but the estimators never see them: the truth-free check of
  /// `rinknav-bench holdout` (withhold a loop, see how well the rest predict it).
  void withhold_loop(std::optional<std::size_t> loop) noexcept { withheld_loop_ = loop; }

  /// What must outlive a restart: per decoder its highest passing number and its recent
  /// (number, RTC) pairs, as JSON (the daemon keeps it beside the recordings).
  std::string decoder_memory_json() const;
  /// Changes whenever that memory does (the daemon writes the file only then).
  std::uint64_t decoder_memory_version() const noexcept { return memory_version_; }
  /// Restores it at start: passings a bridge sends again are duplicates, and the first new
  /// one of a decoder shows the downtime's gap, asked for by RESEND. Recorded ("state"), so a
  /// replay restores it too. Unknown decoders are ignored; false (nothing restored) with the
  /// reason if the text is not such a memory.
  bool restore_decoder_memory(std::int64_t now_us, std::string_view json, std::string& error);

 private:
  struct skater {
    skater(const config::skater_config& c, const fusion::track& track, const config::config& all)
        : cfg(&c),
          pipeline(std::make_unique<fusion::skater_pipeline>(track, c.calibration, c.carrier, all.fusion)),
          splits(track, all.loops, c.id),
          odometer(all.fusion.output.distance_catch_up_s) {}
    const config::skater_config* cfg;
    std::unique_ptr<fusion::skater_pipeline> pipeline;
    skater_splits splits;  ///< laps, loop splits, fused 100 m splits
    protocol::imu_dedup dedup;
    std::optional<fusion::phone_clock> clock;
    std::array<double, 3> last_rate_rad_s{0, 0, 0};
    bool has_rate = false;
    double origin_distance_m = 0;           ///< station of the first passing: distance_m counts from it
    fusion::odometer odometer;              ///< distance_m: the path skated, never stepping
    std::uint64_t imu_samples = 0;          ///< accepted into the pipeline (metric)
    std::optional<double> last_acc_time_s;  ///< the previous fused sample's sensor time
    // device stats
    std::int64_t first_seen_us = 0;  ///< her phone's first sample taken (status: from when it streams)
    std::int64_t last_seen_us = 0;
    double rate_hz = 0;
    std::int64_t rate_window_start_us = 0;
    std::uint32_t rate_window_count = 0;
    bool arrival_clock_only = false;
    // The latest estimate (frames take it): what it is made of, kept at every sample; made
    // into a message and serialised once when first wanted (at 100 Hz a skater most are not).
    struct estimate_inputs {
      fusion::skater_state st;
      int lap = 0;
      double distance_m = 0;
      bool recent_loop = false, arrival_clock_only = false;
      std::optional<double> stroke_rate_hz;
    } latest;
    std::uint64_t latest_seq = 0, latest_json_seq = 0;
    std::int64_t latest_at_us = 0;  ///< hub time it was made
    std::shared_ptr<const std::string> latest_json;
    // The session so far (history_json): her speeds (t, m/s) at 4 Hz; `splits` keeps her laps and splits.
    std::deque<std::pair<double, double>> recent_speeds;
  };
  struct decoder {
    explicit decoder(const config::decoder_config& c) : cfg(&c), clock(c.clock_offset_s) {}
    const config::decoder_config* cfg;
    std::optional<std::size_t> loop;  ///< index in cfg.loops
    fusion::decoder_clock clock;
    bool connected = false;
    std::optional<std::int64_t> last_status_us;
    std::optional<std::uint32_t> last_passing_number;
    /// (number, RTC) of recent passings, for "once" across RESEND and reconnects; a reboot
    /// numbers from 1 again, with other times.
    std::deque<std::pair<std::uint32_t, std::uint64_t>> recent_numbers;
    std::set<std::pair<std::uint32_t, std::uint64_t>> recent_set;
    std::vector<std::pair<std::uint32_t, std::uint32_t>> resend_asked;  ///< gaps asked for, from..until
    /// A gap asked for (live) and what of it has not come yet: asked again until it has.
    struct resend_request {
      std::set<std::uint32_t> missing;
      std::int64_t next_try_us;
      int tries;
    };
    std::deque<resend_request> resend_pending;
    /// The link that carries it: its records on another link are refused while this one is
    /// open and has spoken for it within silence_s (a rogue link must not win its clock,
    /// inject its passings or fill its duplicate window); after that another may take over.
    std::string link;
    std::int64_t link_heard_us = 0;  ///< the carrying link's last record for it
    bool warned_other_link = false;
    std::optional<std::int64_t> answered_request_us;  ///< the GET_TIME request it last answered
    /// Passings that came before its clock was known (a backlog right after the link opens,
    /// before the GET_TIME reply): timed when it is, or by arrival after hold_passings_us.
    struct held_passing {
      std::int64_t arrival_us;
      std::optional<std::uint32_t> number;
      std::uint32_t transponder;
      std::uint64_t rtc_us;
    };
    std::deque<held_passing> held;
  };
  struct tcp_source {
    enum class mode { unknown, p3, ammc } kind = mode::unknown;
    protocol::p3::stream_splitter splitter;
    std::string line;                   ///< AMMC text line buffer
    bool skipping_line = false;         ///< the rest of a line over max_ammc_line
    std::uint64_t passing_records = 0;  ///< P3 passings and AMMC lines received
    std::optional<std::int64_t> get_time_sent_us;
    /// The link's first request: passings wait for its reply only (a decoder that never
    /// answers GET_TIME must not hold its passings 2 s after every later request).
    std::optional<std::int64_t> first_get_time_sent_us;
    std::int64_t next_get_time_us = 0;
    decoder* dialed = nullptr;  ///< set for "decoder:ID" sources
    /// Decoders whose GET_TIME reply came on this link: their clock is this boot's (until
    /// then, after a reconnect, it may be the one before a reboot).
    std::set<const decoder*> clock_answered;
    bool is_bridge = false;
  };
  struct udp_source {
    protocol::sensorlog_csv_parser csv;
    bool warned_header = false;
    std::int64_t last_seen_us = 0;
  };
  /// Why an IMU sample was not fused (metric label, fixed set: no allocation per datagram).
  enum drop_reason : std::uint8_t {
    drop_unknown_device,
    drop_unknown_device_cap,
    drop_duplicate,
    drop_incomplete,
    drop_too_dense,  ///< under 1 ms after the previous, in the phone's time: no phone samples at 1 kHz
    drop_late,       ///< older than one already taken, by under a restart's jump: Wi-Fi held it
    drop_reason_count
  };
  struct unknown_device {
    std::int64_t last_seen_us = 0;
    std::uint64_t datagrams = 0;
  };

  void record(std::int64_t t, std::string_view ev, const std::string& src, std::span<const std::uint8_t> b);
  void handle_imu(std::int64_t now_us, const std::string& source, protocol::imu_sample& s);
  void handle_p3(std::int64_t now_us, const std::string& source, tcp_source& ts, const protocol::p3::record& r);
  void handle_ammc_line(std::int64_t now_us, const std::string& source, std::string_view line);
  void handle_passing(std::int64_t now_us, decoder& d, std::optional<std::uint32_t> passing_number,
                      std::uint32_t transponder, std::uint64_t rtc_us, const std::string& link);
  /// False for a passing number already delivered; asks RESEND for a gap before it.
  bool first_delivery(std::int64_t now_us, decoder& d, std::uint32_t number, std::uint64_t rtc_us);
  /// Whether a passing arriving now on link waits for the decoder's GET_TIME reply.
  bool awaiting_clock(std::int64_t now_us, const decoder& d, const std::string& link) const;
  void deliver_passing(std::int64_t now_us, decoder& d, const decoder::held_passing& p);
  void release_held(std::int64_t now_us, decoder& d);
  /// Held passings whose wait is over (no reply within hold_passings_us), timed by arrival.
  void release_overdue(std::int64_t now_us);
  /// A passing of her transponder at d's loop: to her pipeline, laps and splits.
  void fuse_passing(std::int64_t now_us, skater& sk, const decoder& d, std::uint64_t rtc_us, std::int64_t utc_us);
  /// The passing to her pipeline, its outcome counted.
  void to_pipeline(std::int64_t now_us, skater& sk, const decoder& d, std::int64_t utc_us);
  void append_skater_metrics(std::string& out) const;
  void publish_estimate(skater& sk, std::int64_t t_us);
  const std::shared_ptr<const std::string>& latest_json(skater& sk);
  /// The message of a skater's latest estimate.
  protocol::msg::estimate estimate_of(const skater& sk) const;
  void publish_frame(std::int64_t t_us);
  void publish_split(skater& sk, const protocol::msg::split& m);
  void publish_status(std::int64_t now_us);
  void count_rejected(const std::string& port, std::string_view reason);
  void send_get_time(std::int64_t now_us, const std::string& source, tcp_source& ts);
  decoder* decoder_by_p3_id(std::uint32_t id);
  /// Whether `source` may speak for d now (it carries d, or takes it over); counts a refusal.
  bool carried_by(std::int64_t now_us, decoder& d, const std::string& source, bool bridge);
  /// Asks again for what a RESEND has not brought (live), and gives up after a few tries.
  void retry_resends(std::int64_t now_us);
  void send_resend(std::int64_t now_us, decoder& d, std::uint32_t from, std::uint32_t until);

  const config::config& cfg_;
  outputs& out_;
  recorder* rec_;
  bool live_;
  fusion::track track_;
  std::vector<skater> skaters_;
  std::vector<decoder> decoders_;
  /// Hashed by string_view (every CSV datagram looks up its sender; an ordered map compared
  /// long common prefixes like "udp:10.0.0." nine times at 500 phones).
  struct text_hash {
    using is_transparent = void;
    // Not noexcept: libstdc++ then keeps each node's hash, where it otherwise rehashes the
    // next node's key (a sender's name, on the heap) to find a bucket's end.
    std::size_t operator()(std::string_view s) const { return std::hash<std::string_view>{}(s); }
  };
  template <class T>
  using by_text = std::unordered_map<std::string, T, text_hash, std::equal_to<>>;
  text_table<std::size_t> skater_by_device_;
  std::unordered_map<std::uint32_t, std::size_t> skater_by_transponder_;
  std::map<std::string, tcp_source> tcp_;
  by_text<udp_source> udp_;  ///< CSV column maps per sender, expired like unknown devices
  std::map<std::string, unknown_device, std::less<>> unknown_devices_;
  std::int64_t now_us_ = 0;
  std::int64_t next_tick_us_ = 0, next_status_us_ = 0, next_flush_us_ = 0, next_frame_us_ = 0;
  std::string scratch_;

  // metrics
  std::array<std::uint64_t, drop_reason_count> imu_dropped_{};
  std::map<std::string, std::uint64_t> passings_;                          ///< by decoder id
  std::map<std::pair<std::string, std::string>, std::uint64_t> rejected_;  ///< (port, reason)
  std::map<std::string, std::uint64_t> passing_outcomes_;                  ///< accepted/gated/too_old/...
  std::size_t ws_clients_ = 0, ws_frame_clients_ = 0;
  std::optional<std::size_t> withheld_loop_;
  std::uint64_t queue_drops_ = 0;
  std::uint64_t memory_version_ = 0;
  std::map<std::string, std::uint64_t> resend_outcomes_;  ///< sent, retried, filled, abandoned
  double filter_step_seconds_sum_ = 0;
  std::uint64_t filter_steps_ = 0;

 public:
  /// Monotonic processing-time source for the filter-step metric (set by the daemon; the hub
  /// never reads a clock itself). Null in replay.
  std::function<double()> cpu_seconds;
  /// Where the hub logs (decoders lost, passings refused …): the daemon's log. A review
  /// replaying an old session gives its own (those lines are about the past, not the rink now).
  std::shared_ptr<spdlog::logger> logger = spdlog::default_logger();
};

}  // namespace rinknav::core
