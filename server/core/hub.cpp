#include "server/core/hub.hpp"

#include <spdlog/spdlog.h>

#include <cmath>

#include "protocol/ammc.hpp"
#include "protocol/messages.hpp"
#include "protocol/units.hpp"

namespace rinknav::core {

namespace p3 = protocol::p3;
using protocol::errc;
using protocol::errc_name;

namespace {
constexpr std::int64_t tick_us = 100'000;  ///< loops-only estimates at 10 Hz
constexpr std::int64_t status_every_us = 2'000'000;
constexpr std::int64_t unknown_device_ttl_us = 60'000'000;
constexpr double min_imu_spacing_s = 0.001;  ///< 1 kHz: faster than any phone samples
/// A sample this much older (in the phone's time) than the newest taken is one Wi-Fi held
/// back, and dropped (the filter has moved past it); further back, the phone restarted.
constexpr double max_late_sample_s = 5.0;
constexpr std::size_t max_unknown_devices = 256;   ///< a scan of junk senders cannot grow memory
constexpr std::size_t max_csv_sources = 1024;      ///< same bound for per-sender CSV header state
constexpr std::int64_t phone_silent_us = 500'000;  ///< after this, ticks predict the skater
}  // namespace

hub::hub(const config::config& cfg, outputs& out, recorder* rec, bool live)
    : cfg_(cfg), out_(out), rec_(rec), live_(live), track_(cfg.rink) {
  skaters_.reserve(cfg_.skaters.size());
  for (const auto& s : cfg_.skaters) {
    if (s.imu_device) skater_by_device_.assign(*s.imu_device, skaters_.size());
    if (s.transponder) skater_by_transponder_[*s.transponder] = skaters_.size();
    skaters_.emplace_back(s, track_, cfg_);
  }
  decoders_.reserve(cfg_.decoders.size());
  for (const auto& d : cfg_.decoders) {
    decoder dec(d);
    for (std::size_t i = 0; i < cfg_.loops.size(); ++i)
      if (cfg_.loops[i].decoder == d.id) dec.loop = i;
    decoders_.push_back(std::move(dec));
  }
}

void hub::record(std::int64_t t, std::string_view ev, const std::string& src, std::span<const std::uint8_t> b) {
  if (rec_) rec_->append(t, ev, src, b);
}

void hub::count_rejected(const std::string& port, std::string_view reason) { ++rejected_[{port, std::string(reason)}]; }

// ---- phones ---------------------------------------------------------------------------------

void hub::on_udp(std::int64_t now_us, const std::string& source, std::span<const std::uint8_t> datagram) {
  advance_to(now_us);
  record(now_us, "udp", source, datagram);
  const std::string_view text(reinterpret_cast<const char*>(datagram.data()), datagram.size());
  const auto kind = protocol::classify_datagram(text);
  if (kind == protocol::datagram_kind::unknown) {
    count_rejected("imu_udp", errc_name(errc::unknown_format));
    return;
  }
  std::string_view rest = text;
  udp_source* us = nullptr;
  while (!rest.empty()) {
    protocol::imu_sample s;
    errc st;
    std::size_t n;
    if (kind == protocol::datagram_kind::json) {
      n = protocol::parse_imu_json(rest, s, st);
    } else {
      if (!us) {
        auto it = udp_.find(source);
        if (it == udp_.end()) {
          if (udp_.size() >= max_csv_sources) {
            count_rejected("imu_udp", "csv_source_cap");
            return;
          }
          it = udp_.emplace(source, udp_source{}).first;
        }
        us = &it->second;
        us->last_seen_us = now_us;
      }
      n = us->csv.parse(rest, s, st);
      if (st == errc::no_header && !us->warned_header) {
        us->warned_header = true;
        logger->warn("{}: SensorLog CSV without a header; dropping lines until one arrives", source);
      }
    }
    rest.remove_prefix(std::max<std::size_t>(n, 1));
    if (st == errc::need_more) continue;
    if (st != errc::ok) {
      count_rejected("imu_udp", errc_name(st));
      continue;
    }
    handle_imu(now_us, source, s);
  }
}

void hub::handle_imu(std::int64_t now_us, const std::string& source, protocol::imu_sample& s) {
  // Route by deviceID, or by the sender's address for sources without one.
  const std::string_view key = s.device.empty() ? std::string_view(source) : s.device.view();
  const std::size_t* index = skater_by_device_.find(key);
  if (!index && !s.device.empty()) index = skater_by_device_.find(source);
  if (!index) {
    ++imu_dropped_[drop_unknown_device];
    auto u = unknown_devices_.find(key);
    if (u == unknown_devices_.end()) {
      if (unknown_devices_.size() >= max_unknown_devices) {
        ++imu_dropped_[drop_unknown_device_cap];
        return;
      }
      logger->info("unknown IMU device \"{}\" from {} (assign it to a skater's imu_device)", key, source);
      u = unknown_devices_.emplace(std::string(key), unknown_device{}).first;
    }
    u->second.last_seen_us = now_us;
    ++u->second.datagrams;
    return;
  }
  skater& sk = skaters_[*index];
  if (!sk.dedup.accept(s)) {
    ++imu_dropped_[drop_duplicate];
    return;
  }
  // Before the clock sees it: a held-back datagram a second old would read as a restart.
  if (sk.last_acc_time_s && s.has_acc && s.acc_time_s < *sk.last_acc_time_s &&
      s.acc_time_s > *sk.last_acc_time_s - max_late_sample_s) {
    ++imu_dropped_[drop_late];
    return;
  }
  if (sk.last_seen_us == 0) {
    logger->info("device \"{}\" seen: skater {} ({})", key, sk.cfg->id, sk.cfg->name);
    sk.first_seen_us = now_us;
  }
  sk.last_seen_us = now_us;
  if (!sk.clock) sk.clock.emplace();
  if (sk.clock->observe(s.sensor_time_s(), now_us))
    logger->warn("device \"{}\": sensor clock jumped back (phone restart?), clock re-estimated", key);
  if (s.has_gyro) {
    sk.last_rate_rad_s = s.rate_rad_s;
    sk.has_rate = true;
  }
  if (!s.has_acc || !sk.has_rate) {
    ++imu_dropped_[drop_incomplete];
    return;
  }
  // Device rate, from accelerometer samples per second of receive time.
  if (now_us - sk.rate_window_start_us >= 1'000'000) {
    if (sk.rate_window_start_us) sk.rate_hz = sk.rate_window_count / seconds(now_us - sk.rate_window_start_us);
    sk.rate_window_start_us = now_us;
    sk.rate_window_count = 0;
  }
  ++sk.rate_window_count;
  // A known device's samples grow the filter's history: samples closer in the phone's own
  // time than a phone takes them are refused (10 s of history stays under 10 000 samples).
  // Its time, not the receive time: a Wi-Fi burst brings a second's samples in a millisecond.
  if (sk.last_acc_time_s && s.acc_time_s > *sk.last_acc_time_s &&
      s.acc_time_s - *sk.last_acc_time_s < min_imu_spacing_s) {
    ++imu_dropped_[drop_too_dense];
    return;
  }
  sk.last_acc_time_s = s.acc_time_s;
  const auto t_us = *sk.clock->to_utc_us(s.acc_time_s);
  ++sk.imu_samples;
  // One step in 16 timed: two clock reads a sample were 4 % of the daemon at 500 phones.
  const bool timed = cpu_seconds && (sk.imu_samples & 15) == 0;
  const double t0 = timed ? cpu_seconds() : 0;
  sk.pipeline->add_imu(t_us, s.specific_force_mps2, sk.last_rate_rad_s);
  if (sk.pipeline->has_state()) publish_estimate(sk, t_us);
  if (timed) {
    filter_step_seconds_sum_ += cpu_seconds() - t0;
    ++filter_steps_;
  }
}

void hub::advance_to(std::int64_t now_us) {
  if (now_us < now_us_) return;  // time only moves forward
  now_us_ = now_us;
  if (next_tick_us_ == 0) {
    next_tick_us_ = (now_us / tick_us + 1) * tick_us;
    next_status_us_ = (now_us / status_every_us + 1) * status_every_us;
    next_flush_us_ = now_us + 1'000'000;
    next_frame_us_ = (now_us / frame_every_us + 1) * frame_every_us;
  }
  while (next_tick_us_ <= now_us) {
    // Skaters without a phone (or whose phone went silent) are predicted to the present.
    for (auto& sk : skaters_) {
      if (!sk.pipeline->has_state()) continue;
      const auto last_imu = sk.pipeline->last_imu_us();
      if (last_imu && next_tick_us_ - *last_imu < phone_silent_us) continue;
      publish_estimate(sk, next_tick_us_);
    }
    next_tick_us_ += tick_us;
  }
  if (next_frame_us_ <= now_us) {
    if (out_.wants_frames()) publish_frame(next_frame_us_);
    while (next_frame_us_ <= now_us) next_frame_us_ += frame_every_us;
  }
  if (next_status_us_ <= now_us) {
    std::erase_if(unknown_devices_,
                  [&](const auto& kv) { return now_us - kv.second.last_seen_us > unknown_device_ttl_us; });
    std::erase_if(udp_, [&](const auto& kv) { return now_us - kv.second.last_seen_us > unknown_device_ttl_us; });
    publish_status(next_status_us_);
    while (next_status_us_ <= now_us) next_status_us_ += status_every_us;
  }
  release_overdue(now_us);
  if (live_) {
    for (auto& [source, ts] : tcp_)
      if (ts.kind == tcp_source::mode::p3 && ts.next_get_time_us && ts.next_get_time_us <= now_us)
        send_get_time(now_us, source, ts);
    retry_resends(now_us);
  }
  if (rec_ && next_flush_us_ <= now_us) {
    rec_->flush();
    next_flush_us_ = now_us + 1'000'000;
    next_frame_us_ = (now_us / frame_every_us + 1) * frame_every_us;
  }
}

void hub::replay(const recorded_event& e) {
  std::span<const std::uint8_t> b(reinterpret_cast<const std::uint8_t*>(e.bytes.data()), e.bytes.size());
  if (e.ev == "udp")
    on_udp(e.t_us, e.src, b);
  else if (e.ev == "open")
    on_tcp_open(e.t_us, e.src);
  else if (e.ev == "data")
    on_tcp_data(e.t_us, e.src, b);
  else if (e.ev == "close")
    on_tcp_close(e.t_us, e.src);
  else if (e.ev == "state") {
    std::string error;  // what the live hub restored at its start
    if (!restore_decoder_memory(e.t_us, e.bytes, error)) logger->warn("replay: decoder state not restored: {}", error);
  } else if (e.ev == "tx") {
    advance_to(e.t_us);
    // A GET_TIME request went out at this time: its reply is matched against it.
    p3::record r;
    auto it = tcp_.find(e.src);
    if (it != tcp_.end() && p3::decode(b, r) == errc::ok && r.tor == static_cast<std::uint16_t>(p3::tor::get_time)) {
      it->second.get_time_sent_us = e.t_us;
      if (!it->second.first_get_time_sent_us) it->second.first_get_time_sent_us = e.t_us;
    }
  }
}

bool hub::replay(const std::string& path, std::size_t& bad_lines) {
  return read_session(
      path, [&](const recorded_event& e) { replay(e); }, bad_lines);
}

}  // namespace rinknav::core
