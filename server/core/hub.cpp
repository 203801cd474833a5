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
constexpr std::int64_t tick_us = 100'000;          ///< loops-only estimates at 10 Hz
constexpr std::int64_t status_every_us = 2'000'000;
constexpr std::int64_t get_time_every_us = 10'000'000;
constexpr std::int64_t unknown_device_ttl_us = 60'000'000;
constexpr std::size_t max_unknown_devices = 256;   ///< a scan of junk senders cannot grow memory
constexpr std::size_t max_csv_sources = 1024;      ///< same bound for per-sender CSV header state
constexpr const char* drop_reason_names[] = {"unknown_device", "unknown_device_cap", "duplicate", "incomplete"};
constexpr std::size_t max_ammc_line = 64 * 1024;
constexpr std::size_t recent_passings_kept = 4096;
constexpr std::int64_t phone_silent_us = 500'000;  ///< after this, ticks predict the skater
}  // namespace

hub::hub(const config::config& cfg, outputs& out, recorder* rec, bool live)
    : cfg_(cfg), out_(out), rec_(rec), live_(live), track_(cfg.rink) {
  skaters_.reserve(cfg_.skaters.size());
  for (const auto& s : cfg_.skaters) {
    if (s.imu_device) skater_by_device_[*s.imu_device] = skaters_.size();
    if (s.transponder) skater_by_transponder_[*s.transponder] = skaters_.size();
    skaters_.emplace_back(s, track_, cfg_.loops);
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

void hub::count_rejected(const std::string& port, std::string_view reason) {
  ++rejected_[{port, std::string(reason)}];
}

hub::decoder* hub::decoder_by_p3_id(std::uint32_t id) {
  for (auto& d : decoders_)
    if (d.cfg->decoder_id == id) return &d;
  return nullptr;
}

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
        spdlog::warn("{}: SensorLog CSV without a header; dropping lines until one arrives", source);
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
  auto it = skater_by_device_.find(key);
  if (it == skater_by_device_.end() && !s.device.empty()) it = skater_by_device_.find(source);
  if (it == skater_by_device_.end()) {
    ++imu_dropped_[drop_unknown_device];
    auto u = unknown_devices_.find(key);
    if (u == unknown_devices_.end()) {
      if (unknown_devices_.size() >= max_unknown_devices) {
        ++imu_dropped_[drop_unknown_device_cap];
        return;
      }
      spdlog::info("unknown IMU device \"{}\" from {} (assign it to a skater's imu_device)", key, source);
      u = unknown_devices_.emplace(std::string(key), unknown_device{}).first;
    }
    u->second.last_seen_us = now_us;
    ++u->second.datagrams;
    return;
  }
  skater& sk = skaters_[it->second];
  if (!sk.dedup.accept(s)) {
    ++imu_dropped_[drop_duplicate];
    return;
  }
  if (sk.last_seen_us == 0) spdlog::info("device \"{}\" seen: skater {} ({})", key, sk.cfg->id, sk.cfg->name);
  sk.last_seen_us = now_us;
  if (!sk.clock) sk.clock.emplace();
  if (sk.clock->observe(s.sensor_time_s(), now_us)) spdlog::warn("device \"{}\": sensor clock jumped back (phone restart?), clock re-estimated", key);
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
  const auto t_us = *sk.clock->to_utc_us(s.acc_time_s);
  ++sk.imu_samples;
  const double t0 = cpu_seconds ? cpu_seconds() : 0;
  sk.pipeline->add_imu(t_us, s.specific_force_mps2, sk.last_rate_rad_s);
  if (sk.pipeline->has_state()) publish_estimate(sk, t_us);
  if (cpu_seconds) {
    filter_step_seconds_sum_ += cpu_seconds() - t0;
    ++filter_steps_;
  }
}

// ---- decoders -------------------------------------------------------------------------------

void hub::on_tcp_open(std::int64_t now_us, const std::string& source) {
  advance_to(now_us);
  record(now_us, "open", source, {});
  auto& ts = tcp_[source];
  ts = tcp_source{};
  if (source.rfind("decoder:", 0) == 0) {
    for (auto& d : decoders_)
      if (source == "decoder:" + d.cfg->id) ts.dialed = &d;
    if (ts.dialed) {
      ts.dialed->connected = true;
      ts.dialed->link = source;
      ts.kind = tcp_source::mode::p3;
    }
    spdlog::info("decoder {} connected", source.substr(8));
  } else {
    ts.is_bridge = true;
    spdlog::info("bridge connected from {}", source.substr(7));
  }
  if (live_ && ts.kind == tcp_source::mode::p3) send_get_time(now_us, source, ts);
}

void hub::on_tcp_close(std::int64_t now_us, const std::string& source) {
  advance_to(now_us);
  record(now_us, "close", source, {});
  auto it = tcp_.find(source);
  if (it == tcp_.end()) return;
  if (it->second.splitter.in_record()) count_rejected(it->second.is_bridge ? "bridge" : "decoder", errc_name(errc::truncated));
  if (it->second.dialed) {
    it->second.dialed->connected = false;
    spdlog::warn("decoder {} lost", it->second.dialed->cfg->id);
  } else {
    for (auto& d : decoders_)
      if (d.link == source) d.connected = false;
    spdlog::warn("bridge {} lost", source.substr(7));
  }
  tcp_.erase(it);
}

void hub::send_get_time(std::int64_t now_us, const std::string& source, tcp_source& ts) {
  auto bytes = p3::encode_get_time_request();
  record(now_us, "tx", source, bytes);
  ts.get_time_sent_us = now_us;
  ts.next_get_time_us = now_us + get_time_every_us;
  out_.send_to(source, std::move(bytes));
}

void hub::on_tcp_data(std::int64_t now_us, const std::string& source, std::span<const std::uint8_t> bytes) {
  advance_to(now_us);
  record(now_us, "data", source, bytes);
  auto it = tcp_.find(source);
  if (it == tcp_.end()) it = tcp_.emplace(source, tcp_source{}).first;  // replay of a file cut at start
  tcp_source& ts = it->second;
  const std::string port = ts.is_bridge ? "bridge" : "decoder";
  if (ts.kind == tcp_source::mode::unknown && !bytes.empty()) {
    // A bridge relays raw P3 (first byte 0x8E) or AMMC JSON lines.
    const auto first = bytes[0];
    ts.kind = first == p3::start_of_record ? tcp_source::mode::p3 : tcp_source::mode::ammc;
    spdlog::info("{}: {} stream", source, ts.kind == tcp_source::mode::p3 ? "raw P3" : "AMMC JSON");
    if (live_ && ts.kind == tcp_source::mode::p3) send_get_time(now_us, source, ts);
  }
  if (ts.kind == tcp_source::mode::ammc) {
    for (auto b : bytes) {
      if (b == '\n') {
        handle_ammc_line(now_us, source, ts.line);
        ts.line.clear();
      } else if (ts.line.size() < max_ammc_line) {
        ts.line.push_back(static_cast<char>(b));
      } else {
        count_rejected(port, errc_name(errc::too_long));
        ts.line.clear();
      }
    }
    return;
  }
  while (!bytes.empty()) {
    errc st;
    bytes = bytes.subspan(ts.splitter.put(bytes, st));
    if (st == errc::need_more) break;
    if (st != errc::ok) {
      count_rejected(port, errc_name(st));
      spdlog::debug("{}: rejected P3 fragment: {}", source, errc_name(st));
      continue;
    }
    p3::record rec;
    const errc e = p3::decode(ts.splitter.record(), rec);
    if (e != errc::ok) {
      count_rejected(port, errc_name(e));
      spdlog::debug("{}: rejected P3 record: {}", source, errc_name(e));
      continue;
    }
    handle_p3(now_us, source, ts, rec);
  }
}

void hub::handle_p3(std::int64_t now_us, const std::string& source, tcp_source& ts, const p3::record& r) {
  decoder* d = ts.dialed;
  if (!d && r.decoder_id) d = decoder_by_p3_id(*r.decoder_id);
  if (std::holds_alternative<p3::unlock>(r.body) || std::holds_alternative<p3::other>(r.body)) return;
  if (!d) {
    count_rejected(ts.is_bridge ? "bridge" : "decoder", "unknown_decoder");
    return;
  }
  if (ts.is_bridge && !d->connected) {
    d->connected = true;
    spdlog::info("decoder {} seen through bridge {}", d->cfg->id, source.substr(7));
  }
  if (ts.is_bridge) d->link = source;
  if (auto* gt = std::get_if<p3::get_time>(&r.body)) {
    // One reply per decoder per request (a bridge carries several decoders' replies to one
    // request); a late or repeated one would skew the midpoint.
    if (gt->rtc_time_us && ts.get_time_sent_us && d->answered_request_us != ts.get_time_sent_us &&
        now_us - *ts.get_time_sent_us < 5'000'000) {
      d->clock.observe_get_time(*ts.get_time_sent_us, now_us, *gt->rtc_time_us);
      d->answered_request_us = ts.get_time_sent_us;
    }
    return;
  }
  if (std::holds_alternative<p3::status>(r.body)) {
    d->last_status_us = now_us;
    return;
  }
  if (auto* p = std::get_if<p3::passing>(&r.body)) {
    if (!p->transponder || !p->rtc_time_us) {
      count_rejected(ts.is_bridge ? "bridge" : "decoder", errc_name(errc::missing_field));
      return;
    }
    handle_passing(now_us, *d, p->passing_number, *p->transponder, *p->rtc_time_us, source);
  }
}

void hub::handle_ammc_line(std::int64_t now_us, const std::string& source, std::string_view line) {
  if (line.find_first_not_of(" \t\r") == std::string_view::npos) return;
  std::vector<protocol::ammc::message> msgs;
  const errc e = protocol::ammc::parse(line, msgs);
  if (e != errc::ok) count_rejected("bridge", errc_name(e));
  for (const auto& m : msgs) {
    if (m.kind != protocol::ammc::message_kind::passing || !m.transponder || !m.rtc_time_us) continue;
    decoder* d = m.decoder_id_value ? decoder_by_p3_id(*m.decoder_id_value) : nullptr;
    if (!d) {
      count_rejected("bridge", "unknown_decoder");
      continue;
    }
    if (!d->connected) spdlog::info("decoder {} seen through AMMC bridge {}", d->cfg->id, source.substr(7));
    d->connected = true;
    d->link = source;
    handle_passing(now_us, *d, m.passing_number, *m.transponder, static_cast<std::uint64_t>(*m.rtc_time_us), source);
  }
}

void hub::handle_passing(std::int64_t now_us, decoder& d, std::optional<std::uint32_t> number, std::uint32_t transponder,
                         std::uint64_t rtc_us, const std::string& link) {
  if (number) {
    // Once per passing: RESEND and reconnects deliver some again.
    if (d.recent_set.count(*number)) {
      ++passing_outcomes_["duplicate"];
      return;
    }
    d.recent_set.insert(*number);
    d.recent_numbers.push_back(*number);
    if (d.recent_numbers.size() > recent_passings_kept) {
      d.recent_set.erase(d.recent_numbers.front());
      d.recent_numbers.pop_front();
    }
    // Passing numbers are decoder-global and consecutive: a gap is passings we missed.
    if (d.last_passing_number && *number > *d.last_passing_number + 1 && *number - *d.last_passing_number < 10000 && live_) {
      const std::uint32_t from = *d.last_passing_number + 1, until = *number - 1;
      spdlog::warn("decoder {}: passings {}..{} missed, asking RESEND", d.cfg->id, from, until);
      auto bytes = p3::encode_resend(from, until);
      record(now_us, "tx", link, bytes);
      out_.send_to(link, std::move(bytes));
    }
    if (!d.last_passing_number || *number > *d.last_passing_number) d.last_passing_number = *number;
  }
  ++passings_[d.cfg->id];
  if (d.clock.current_source() == fusion::decoder_clock::source::none ||
      d.clock.current_source() == fusion::decoder_clock::source::arrival)
    d.clock.observe_arrival(now_us, rtc_us);
  const auto utc_us = d.clock.to_utc_us(rtc_us).value_or(now_us);
  const std::string loop_name = d.loop ? cfg_.loops[*d.loop].name : std::string();

  auto sit = skater_by_transponder_.find(transponder);
  protocol::msg::passing pm{std::nullopt, transponder, loop_name, d.cfg->id, seconds(utc_us), rtc_us, number};
  if (sit != skater_by_transponder_.end()) pm.skater = skaters_[sit->second].cfg->id;
  scratch_.clear();
  protocol::msg::write(scratch_, pm);
  out_.publish(message_kind::passing, "", std::make_shared<const std::string>(scratch_));
  if (sit == skater_by_transponder_.end() || !d.loop) return;

  skater& sk = skaters_[sit->second];
  const std::size_t loop = *d.loop;
  sk.arrival_clock_only = d.clock.current_source() == fusion::decoder_clock::source::arrival;
  // Position: the loop is a line across the track; alignment uncertainty adds along-track error.
  const double speed_guess = sk.pipeline->has_state() ? sk.pipeline->state_at(now_us).speed_mps : 10.0;
  const double sigma_m = std::hypot(0.35, d.clock.sigma_s() * speed_guess);
  const auto result = sk.pipeline->add_passing(utc_us, cfg_.loops[loop].s_m, sigma_m);
  switch (result) {
    case skater_pipeline::passing_result::accepted: ++passing_outcomes_["accepted"]; break;
    case skater_pipeline::passing_result::initialised: ++passing_outcomes_["initialised"]; break;
    case skater_pipeline::passing_result::gated:
      ++passing_outcomes_["gated"];
      spdlog::warn("skater {}: passing at {} rejected by the gate (far from the estimate)", sk.cfg->id, loop_name);
      break;
    case skater_pipeline::passing_result::too_old:
      ++passing_outcomes_["too_old"];
      spdlog::warn("skater {}: passing at {} older than the {} s history, not fused", sk.cfg->id, loop_name,
                   seconds(skater_pipeline::history_us));
      break;
  }
  if (result == skater_pipeline::passing_result::initialised) sk.origin_distance_m = cfg_.loops[loop].s_m;

  // Laps (decoder-time differences) and the split from her previous loop.
  const auto done = sk.splits.on_passing(loop, rtc_us, utc_us);
  if (done.lap) {
    scratch_.clear();
    protocol::msg::write(scratch_, *done.lap);
    out_.publish(message_kind::lap, "", std::make_shared<const std::string>(scratch_));
  }
  if (done.split) publish_split(*done.split);
}

// ---- outputs --------------------------------------------------------------------------------

void hub::publish_estimate(skater& sk, std::int64_t t_us) {
  const auto st = sk.pipeline->state_at(t_us);
  const auto pt = track_.at(st.station_m, st.lateral_m);
  protocol::msg::estimate e;
  e.skater = sk.cfg->id;
  e.t = seconds(st.t_us);
  e.x = pt.x_m;
  e.y = pt.y_m;
  e.s = track_.wrap(st.station_m);
  e.lap = sk.splits.laps();
  e.distance_m = std::max(0.0, st.path_m - sk.origin_distance_m);
  e.speed = st.speed_mps;
  e.heading = pt.heading_rad;
  e.vx = st.speed_mps * std::cos(pt.heading_rad);
  e.vy = st.speed_mps * std::sin(pt.heading_rad);
  e.sigma_pos = st.sigma_pos_m;
  e.sigma_speed = st.sigma_speed_mps;
  const bool recent_loop = sk.pipeline->last_passing_us() && st.t_us - *sk.pipeline->last_passing_us() < 60'000'000;
  e.src = st.imu ? (recent_loop ? protocol::msg::source::fused : protocol::msg::source::imu) : protocol::msg::source::loops;
  if (st.imu) e.stroke_rate_hz = sk.pipeline->stroke_rate_hz();
  if (sk.arrival_clock_only) e.sigma_pos = std::hypot(e.sigma_pos, 0.4 * st.speed_mps);  // clock from arrival times only
  scratch_.clear();
  protocol::msg::write(scratch_, e);
  out_.publish(message_kind::estimate, sk.cfg->id, std::make_shared<const std::string>(scratch_));
  for (const auto& split : sk.splits.on_state(st)) publish_split(split);
}

void hub::publish_split(const protocol::msg::split& m) {
  scratch_.clear();
  protocol::msg::write(scratch_, m);
  out_.publish(message_kind::split, "", std::make_shared<const std::string>(scratch_));
}

void hub::publish_status(std::int64_t now_us) {
  protocol::msg::status st;
  st.t = seconds(now_us);
  for (const auto& d : decoders_) {
    protocol::msg::decoder_status ds;
    ds.id = d.cfg->id;
    ds.connected = d.connected;
    ds.clock_offset_s = d.clock.offset_s();
    if (d.last_status_us) ds.last_status = seconds(*d.last_status_us);
    switch (d.clock.current_source()) {
      case fusion::decoder_clock::source::get_time: ds.clock_source = "get_time"; break;
      case fusion::decoder_clock::source::config: ds.clock_source = "config"; break;
      case fusion::decoder_clock::source::arrival: ds.clock_source = "arrival"; break;
      case fusion::decoder_clock::source::none: ds.clock_source = "none"; break;
    }
    st.decoders.push_back(std::move(ds));
  }
  for (const auto& sk : skaters_) {
    if (!sk.cfg->imu_device || sk.last_seen_us == 0) continue;
    const bool silent = now_us - sk.last_seen_us > 2'000'000;
    st.devices.push_back({*sk.cfg->imu_device, sk.cfg->id, silent ? 0.0 : sk.rate_hz, seconds(sk.last_seen_us),
                          sk.clock ? sk.clock->offset_s() : std::nullopt});
  }
  for (const auto& [name, u] : unknown_devices_) st.unknown_devices.push_back({name, seconds(u.last_seen_us), u.datagrams});
  scratch_.clear();
  protocol::msg::write(scratch_, st);
  out_.publish(message_kind::status, "", std::make_shared<const std::string>(scratch_));
}

void hub::advance_to(std::int64_t now_us) {
  if (now_us < now_us_) return;  // time only moves forward
  now_us_ = now_us;
  if (next_tick_us_ == 0) {
    next_tick_us_ = (now_us / tick_us + 1) * tick_us;
    next_status_us_ = (now_us / status_every_us + 1) * status_every_us;
    next_flush_us_ = now_us + 1'000'000;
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
  if (next_status_us_ <= now_us) {
    std::erase_if(unknown_devices_, [&](const auto& kv) { return now_us - kv.second.last_seen_us > unknown_device_ttl_us; });
    std::erase_if(udp_, [&](const auto& kv) { return now_us - kv.second.last_seen_us > unknown_device_ttl_us; });
    publish_status(next_status_us_);
    while (next_status_us_ <= now_us) next_status_us_ += status_every_us;
  }
  if (live_) {
    for (auto& [source, ts] : tcp_)
      if (ts.kind == tcp_source::mode::p3 && ts.next_get_time_us && ts.next_get_time_us <= now_us) send_get_time(now_us, source, ts);
  }
  if (rec_ && next_flush_us_ <= now_us) {
    rec_->flush();
    next_flush_us_ = now_us + 1'000'000;
  }
}

std::string hub::hello_json() const {
  protocol::msg::hello h;
  h.server = std::string("rinknavd ") + RINKNAV_VERSION;
  h.rink = {cfg_.rink.name, cfg_.rink.straight_m, cfg_.rink.inner_radius_m, cfg_.rink.lane_width_m, track_.lap_m()};
  for (const auto& l : cfg_.loops) h.loops.push_back({l.name, l.s_m});
  for (const auto& s : cfg_.skaters) h.skaters.push_back({s.id, s.name});
  std::string out;
  protocol::msg::write(out, h);
  return out;
}

std::string hub::metrics_text() const {
  std::string o;
  auto label = [](std::string_view v) {
    std::string s;
    for (char c : v) {
      if (c == '"' || c == '\\') s.push_back('\\');
      if (c == '\n') { s += "\\n"; continue; }
      s.push_back(c);
    }
    return s;
  };
  auto line = [&](const std::string& name_and_labels, double v) {
    o += name_and_labels;
    o.push_back(' ');
    protocol::msg::append_json_number(o, v);
    o.push_back('\n');
  };
  o += "# HELP rinknav_imu_samples_total IMU samples accepted into a pipeline.\n# TYPE rinknav_imu_samples_total counter\n";
  for (const auto& sk : skaters_)
    if (sk.cfg->imu_device) line("rinknav_imu_samples_total{device=\"" + label(*sk.cfg->imu_device) + "\"}", static_cast<double>(sk.imu_samples));
  o += "# HELP rinknav_imu_samples_dropped_total IMU samples not fused, by reason.\n# TYPE rinknav_imu_samples_dropped_total counter\n";
  static_assert(std::size(drop_reason_names) == drop_reason_count, "one name per drop_reason");
  for (std::size_t r = 0; r < drop_reason_count; ++r)
    line(std::string("rinknav_imu_samples_dropped_total{reason=\"") + drop_reason_names[r] + "\"}", static_cast<double>(imu_dropped_[r]));
  o += "# HELP rinknav_passings_total Passings received, by decoder.\n# TYPE rinknav_passings_total counter\n";
  for (const auto& d : decoders_) {
    auto it = passings_.find(d.cfg->id);
    line("rinknav_passings_total{decoder=\"" + label(d.cfg->id) + "\"}", it == passings_.end() ? 0.0 : static_cast<double>(it->second));
  }
  o += "# HELP rinknav_passing_outcomes_total What the filter did with passings.\n# TYPE rinknav_passing_outcomes_total counter\n";
  for (const auto& [r, n] : passing_outcomes_) line("rinknav_passing_outcomes_total{outcome=\"" + label(r) + "\"}", static_cast<double>(n));
  o += "# HELP rinknav_rejected_total Malformed input, counted and skipped.\n# TYPE rinknav_rejected_total counter\n";
  for (const auto& [k, n] : rejected_) line("rinknav_rejected_total{port=\"" + label(k.first) + "\",reason=\"" + label(k.second) + "\"}", static_cast<double>(n));
  o += "# HELP rinknav_decoder_connected 1 while the decoder's link is up.\n# TYPE rinknav_decoder_connected gauge\n";
  for (const auto& d : decoders_) line("rinknav_decoder_connected{decoder=\"" + label(d.cfg->id) + "\"}", d.connected ? 1 : 0);
  o += "# HELP rinknav_decoder_clock_offset_seconds Decoder RTC minus UTC.\n# TYPE rinknav_decoder_clock_offset_seconds gauge\n";
  for (const auto& d : decoders_)
    if (auto off = d.clock.offset_s()) line("rinknav_decoder_clock_offset_seconds{decoder=\"" + label(d.cfg->id) + "\"}", *off);
  o += "# HELP rinknav_unknown_devices IMU devices seen that no skater has.\n# TYPE rinknav_unknown_devices gauge\n";
  line("rinknav_unknown_devices", static_cast<double>(unknown_devices_.size()));
  o += "# HELP rinknav_websocket_clients Connected dashboard clients.\n# TYPE rinknav_websocket_clients gauge\n";
  line("rinknav_websocket_clients", static_cast<double>(ws_clients_));
  o += "# HELP rinknav_queue_drops_total Estimates dropped or replaced in slow clients' queues.\n# TYPE rinknav_queue_drops_total counter\n";
  line("rinknav_queue_drops_total", static_cast<double>(queue_drops_));
  o += "# HELP rinknav_filter_step_seconds Time spent in the per-skater filter per IMU sample.\n# TYPE rinknav_filter_step_seconds summary\n";
  line("rinknav_filter_step_seconds_sum", filter_step_seconds_sum_);
  line("rinknav_filter_step_seconds_count", static_cast<double>(filter_steps_));
  return o;
}

void hub::replay(const recorded_event& e) {
  std::span<const std::uint8_t> b(reinterpret_cast<const std::uint8_t*>(e.bytes.data()), e.bytes.size());
  if (e.ev == "udp") on_udp(e.t_us, e.src, b);
  else if (e.ev == "open") on_tcp_open(e.t_us, e.src);
  else if (e.ev == "data") on_tcp_data(e.t_us, e.src, b);
  else if (e.ev == "close") on_tcp_close(e.t_us, e.src);
  else if (e.ev == "tx") {
    advance_to(e.t_us);
    // A GET_TIME request went out at this time: its reply is matched against it.
    p3::record r;
    auto it = tcp_.find(e.src);
    if (it != tcp_.end() && p3::decode(b, r) == errc::ok && r.tor == static_cast<std::uint16_t>(p3::tor::get_time))
      it->second.get_time_sent_us = e.t_us;
  }
}

bool hub::replay(const std::string& path, std::size_t& bad_lines) {
  return read_session(path, [&](const recorded_event& e) { replay(e); }, bad_lines);
}

}  // namespace rinknav::core
