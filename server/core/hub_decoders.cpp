// The hub's decoder side: P3 and AMMC links, their clocks (GET_TIME), RESEND of missed
// passings, and each passing to its skater's pipeline, laps and splits.
#include "server/core/hub.hpp"

#include <spdlog/spdlog.h>

#include <cmath>
#include <nlohmann/json.hpp>

#include "protocol/ammc.hpp"
#include "protocol/messages.hpp"
#include "protocol/units.hpp"

namespace rinknav::core {

namespace p3 = protocol::p3;
using protocol::errc;
using protocol::errc_name;

namespace {
constexpr std::int64_t get_time_every_us = 10'000'000;
constexpr std::size_t max_ammc_line = 64 * 1024;
constexpr std::size_t recent_passings_kept = 4096;
/// A RESEND not answered in full within this long is sent again (for what is still missing),
/// twice as long each time, at most resend_tries times in all: a decoder answers in well
/// under a second, but a request can be lost with the link that carried it.
constexpr std::int64_t resend_retry_us = 3'000'000;
constexpr int resend_tries = 4;
/// Of those, kept across a restart: minutes of passings at a busy loop, what a bridge sends
/// again after the server was away (the file stays small enough to write every second).
constexpr std::size_t recent_passings_persisted = 1000;
/// A passing before its decoder's clock waits this long for the GET_TIME reply (~25 ms on a
/// LAN), and at most this many wait.
constexpr std::int64_t hold_passings_us = 2'000'000;
constexpr std::size_t max_held_passings = 10'000;
/// A RESEND asks for at most this many passings (a decoder keeps its memory's worth).
constexpr std::uint32_t max_resend_passings = 10'000;
}  // namespace

hub::decoder* hub::decoder_by_p3_id(std::uint32_t id) {
  for (auto& d : decoders_)
    if (d.cfg->decoder_id == id) return &d;
  return nullptr;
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
      ts.dialed->link_heard_us = now_us;
      ts.kind = tcp_source::mode::p3;
    }
    logger->info("decoder {} connected", source.substr(8));
  } else {
    ts.is_bridge = true;
    logger->info("bridge connected from {}", source.substr(7));
  }
  if (live_ && ts.kind == tcp_source::mode::p3) send_get_time(now_us, source, ts);
}

void hub::on_tcp_close(std::int64_t now_us, const std::string& source) {
  advance_to(now_us);
  record(now_us, "close", source, {});
  auto it = tcp_.find(source);
  if (it == tcp_.end()) return;
  if (it->second.splitter.in_record())
    count_rejected(it->second.is_bridge ? "bridge" : "decoder", errc_name(errc::truncated));
  for (auto& d : decoders_)  // what waited for this link's GET_TIME reply waits no more
    if (d.link == source) release_held(now_us, d);
  if (it->second.dialed) {
    it->second.dialed->connected = false;
    logger->warn("decoder {} lost", it->second.dialed->cfg->id);
  } else {
    bool carried = false;
    for (auto& d : decoders_)
      if (d.link == source) {
        d.connected = false;
        carried = true;
      }
    // A link that never carried a decoder is no loss (a port scan would fill the log).
    if (carried)
      logger->warn("bridge {} lost", source.substr(7));
    else
      logger->debug("bridge {} closed", source.substr(7));
  }
  tcp_.erase(it);
}

void hub::send_get_time(std::int64_t now_us, const std::string& source, tcp_source& ts) {
  auto bytes = p3::encode_get_time_request();
  record(now_us, "tx", source, bytes);
  ts.get_time_sent_us = now_us;
  if (!ts.first_get_time_sent_us) ts.first_get_time_sent_us = now_us;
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
    logger->info("{}: {} stream", source, ts.kind == tcp_source::mode::p3 ? "raw P3" : "AMMC JSON");
    if (live_ && ts.kind == tcp_source::mode::p3) send_get_time(now_us, source, ts);
  }
  if (ts.kind == tcp_source::mode::ammc) {
    for (auto b : bytes) {
      if (b == '\n') {
        ++ts.passing_records;  // as a bridge counts them: each line one
        if (!ts.skipping_line) handle_ammc_line(now_us, source, ts.line);
        ts.line.clear();
        ts.skipping_line = false;
      } else if (ts.line.size() < max_ammc_line) {
        if (!ts.skipping_line) ts.line.push_back(static_cast<char>(b));
      } else {
        count_rejected(port, errc_name(errc::too_long));
        ts.line.clear();
        ts.skipping_line = true;  // its tail is no line of its own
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
      logger->debug("{}: rejected P3 fragment: {}", source, errc_name(st));
      continue;
    }
    p3::record rec;
    const errc e = p3::decode(ts.splitter.record(), rec);
    if (e != errc::ok) {
      count_rejected(port, errc_name(e));
      logger->debug("{}: rejected P3 record: {}", source, errc_name(e));
      continue;
    }
    if (std::holds_alternative<p3::passing>(rec.body)) ++ts.passing_records;
    handle_p3(now_us, source, ts, rec);
  }
}

std::uint64_t hub::passings_taken(const std::string& source) const {
  const auto it = tcp_.find(source);
  if (it == tcp_.end()) return 0;
  std::uint64_t held = 0;
  for (const auto& d : decoders_)
    if (d.link == source) held += d.held.size();
  return it->second.passing_records - std::min(held, it->second.passing_records);
}

void hub::handle_p3(std::int64_t now_us, const std::string& source, tcp_source& ts, const p3::record& r) {
  decoder* d = ts.dialed;
  if (!d && r.decoder_id) d = decoder_by_p3_id(*r.decoder_id);
  if (std::holds_alternative<p3::unlock>(r.body) || std::holds_alternative<p3::other>(r.body)) return;
  if (!d) {
    count_rejected(ts.is_bridge ? "bridge" : "decoder", "unknown_decoder");
    return;
  }
  if (!carried_by(now_us, *d, source, ts.is_bridge)) return;
  if (auto* gt = std::get_if<p3::get_time>(&r.body)) {
    // One reply per decoder per request (a bridge carries several decoders' replies to one
    // request); a late or repeated one would skew the midpoint.
    if (gt->rtc_time_us && ts.get_time_sent_us && d->answered_request_us != ts.get_time_sent_us &&
        now_us - *ts.get_time_sent_us < 5'000'000) {
      if (const auto step_s = d->clock.observe_get_time(*ts.get_time_sent_us, now_us, *gt->rtc_time_us))
        logger->warn("decoder {}: clock stepped by {:.3f} s (rebooted or set); timing from the new clock", d->cfg->id,
                     *step_s);
      d->answered_request_us = ts.get_time_sent_us;
      ts.clock_answered.insert(d);
      release_held(now_us, *d);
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
    const bool passing = m.kind == protocol::ammc::message_kind::passing && m.transponder && m.rtc_time_us;
    decoder* d = m.decoder_id_value ? decoder_by_p3_id(*m.decoder_id_value) : nullptr;
    if (!d) {
      if (passing) count_rejected("bridge", "unknown_decoder");
      continue;
    }
    // A STATUS says its link still carries the decoder, as a passing does.
    if (!carried_by(now_us, *d, source, true) || !passing) continue;
    handle_passing(now_us, *d, m.passing_number, *m.transponder, static_cast<std::uint64_t>(*m.rtc_time_us), source);
  }
}

void hub::send_resend(std::int64_t now_us, decoder& d, std::uint32_t from, std::uint32_t until) {
  // Through a bridge, say which decoder: it passes the request to that one alone.
  const auto it = tcp_.find(d.link);
  const bool bridged = it != tcp_.end() && it->second.is_bridge;
  auto bytes = p3::encode_resend(from, until, bridged ? d.cfg->decoder_id : std::nullopt);
  record(now_us, "tx", d.link, bytes);
  out_.send_to(d.link, std::move(bytes));
}

void hub::retry_resends(std::int64_t now_us) {
  for (auto& d : decoders_) {
    for (auto& r : d.resend_pending) {
      if (now_us < r.next_try_us || !d.connected) continue;
      if (r.tries >= resend_tries) {
        logger->warn("decoder {}: passings {}..{} never came after {} RESEND requests", d.cfg->id, *r.missing.begin(),
                     *r.missing.rbegin(), r.tries);
        ++resend_outcomes_["abandoned"];
        r.missing.clear();
        continue;
      }
      send_resend(now_us, d, *r.missing.begin(), *r.missing.rbegin());
      ++resend_outcomes_["retried"];
      r.next_try_us = now_us + (resend_retry_us << r.tries);
      ++r.tries;
    }
    std::erase_if(d.resend_pending, [](const auto& r) { return r.missing.empty(); });
  }
}

bool hub::carried_by(std::int64_t now_us, decoder& d, const std::string& source, bool bridge) {
  if (d.link != source) {
    const std::int64_t silence_us = static_cast<std::int64_t>(d.cfg->silence_s * 1e6);
    if (d.connected && now_us - d.link_heard_us < silence_us) {
      count_rejected(bridge ? "bridge" : "decoder", "other_link");
      if (!d.warned_other_link)
        logger->warn("decoder {}: records from {} refused, {} carries it", d.cfg->id, source, d.link);
      d.warned_other_link = true;
      return false;
    }
    if (d.connected)
      logger->warn("decoder {}: {} silent, now carried by {}", d.cfg->id, d.link, source);
    else
      logger->info("decoder {} seen through {}", d.cfg->id, source);
    d.link = source;
    d.connected = true;
    d.warned_other_link = false;
  }
  d.link_heard_us = now_us;
  return true;
}

bool hub::first_delivery(std::int64_t now_us, decoder& d, std::uint32_t number, std::uint64_t rtc_us) {
  // Once per passing: RESEND and reconnects deliver some again, with the same time.
  const std::pair key{number, rtc_us};
  if (d.recent_set.count(key)) {
    ++passing_outcomes_["duplicate"];
    return false;
  }
  ++memory_version_;
  for (auto& r : d.resend_pending) r.missing.erase(number);
  resend_outcomes_["filled"] += std::erase_if(d.resend_pending, [](const auto& r) { return r.missing.empty(); });
  d.recent_set.insert(key);
  d.recent_numbers.push_back(key);
  if (d.recent_numbers.size() > recent_passings_kept) {
    d.recent_set.erase(d.recent_numbers.front());
    d.recent_numbers.pop_front();
  }
  const bool asked = std::any_of(d.resend_asked.begin(), d.resend_asked.end(),
                                 [&](const auto& r) { return number >= r.first && number <= r.second; });
  if (asked) return true;
  // Below the highest, new and not asked for: the decoder numbers from the start again (it
  // rebooted); count on from here.
  if (d.last_passing_number && number < *d.last_passing_number) {
    logger->warn("decoder {}: passing {} after {}: numbered from the start again (rebooted?)", d.cfg->id, number,
                 *d.last_passing_number);
    ++passing_outcomes_["renumbered"];
    d.last_passing_number = number;
    d.resend_asked.clear();
    d.resend_pending.clear();  // the old numbering's gaps will never be filled
    return true;
  }
  // Passing numbers are decoder-global and consecutive: a gap is passings we missed (the
  // newest max_resend_passings of a longer one). Noted in a replay too: its replies are no
  // renumbering.
  if (d.last_passing_number && number > *d.last_passing_number + 1) {
    const std::uint32_t until = number - 1;
    const std::uint32_t from =
        std::max(*d.last_passing_number + 1, number > max_resend_passings ? number - max_resend_passings : 1u);
    if (from > *d.last_passing_number + 1)
      logger->warn("decoder {}: passings {}..{} missed, too many to ask for", d.cfg->id, *d.last_passing_number + 1,
                   from - 1);
    d.resend_asked.emplace_back(from, until);
    if (d.resend_asked.size() > 64) d.resend_asked.erase(d.resend_asked.begin());
    if (live_) {
      logger->warn("decoder {}: passings {}..{} missed, asking RESEND", d.cfg->id, from, until);
      send_resend(now_us, d, from, until);
      ++resend_outcomes_["sent"];
      decoder::resend_request req{{}, now_us + resend_retry_us, 1};
      for (std::uint32_t n = from;; ++n) {
        req.missing.insert(n);
        if (n == until) break;
      }
      d.resend_pending.push_back(std::move(req));
      if (d.resend_pending.size() > 4) d.resend_pending.pop_front();  // up to 10 000 numbers each
    }
  }
  if (!d.last_passing_number || number > *d.last_passing_number) d.last_passing_number = number;
  return true;
}

bool hub::awaiting_clock(std::int64_t now_us, const decoder& d, const std::string& link) const {
  if (!d.held.empty()) return d.held.size() < max_held_passings;  // in order behind those held
  // An operator's fixed offset is the clock until GET_TIME has answered (then that wins).
  if (d.clock.current_source() == fusion::decoder_clock::source::config) return false;
  const auto it = tcp_.find(link);
  if (it == tcp_.end() || !it->second.first_get_time_sent_us || it->second.clock_answered.count(&d)) return false;
  return now_us - *it->second.first_get_time_sent_us < hold_passings_us;
}

void hub::release_held(std::int64_t now_us, decoder& d) {
  while (!d.held.empty()) {
    const auto p = d.held.front();
    d.held.pop_front();
    deliver_passing(now_us, d, p);
  }
}

void hub::release_overdue(std::int64_t now_us) {
  for (auto& d : decoders_)
    if (!d.held.empty() && now_us - d.held.front().arrival_us >= hold_passings_us) {
      logger->warn("decoder {}: no GET_TIME reply within {} s, {} passings timed by arrival", d.cfg->id,
                   seconds(hold_passings_us), d.held.size());
      release_held(now_us, d);
    }
}

void hub::handle_passing(std::int64_t now_us, decoder& d, std::optional<std::uint32_t> number,
                         std::uint32_t transponder, std::uint64_t rtc_us, const std::string& link) {
  if (number && !first_delivery(now_us, d, *number, rtc_us)) return;
  const decoder::held_passing p{now_us, number, transponder, rtc_us};
  if (awaiting_clock(now_us, d, link)) {
    d.held.push_back(p);
    return;
  }
  deliver_passing(now_us, d, p);
}

void hub::deliver_passing(std::int64_t now_us, decoder& d, const decoder::held_passing& held) {
  const auto [arrival_us, number, transponder, rtc_us] = held;
  ++passings_[d.cfg->id];
  if (d.clock.current_source() == fusion::decoder_clock::source::none ||
      d.clock.current_source() == fusion::decoder_clock::source::arrival)
    d.clock.observe_arrival(arrival_us, rtc_us);
  const auto utc_us = d.clock.to_utc_us(rtc_us).value_or(arrival_us);
  const std::string loop_name = d.loop ? cfg_.loops[*d.loop].name : std::string();

  auto sit = skater_by_transponder_.find(transponder);
  protocol::msg::passing pm{std::nullopt, transponder, loop_name, d.cfg->id, seconds(utc_us), rtc_us, number};
  if (sit != skater_by_transponder_.end()) pm.skater = skaters_[sit->second].cfg->id;
  scratch_.clear();
  protocol::msg::write(scratch_, pm);
  out_.publish(message_kind::passing, pm.skater.value_or(""), std::make_shared<const std::string>(scratch_));
  if (sit == skater_by_transponder_.end() || !d.loop) return;

  fuse_passing(now_us, skaters_[sit->second], d, rtc_us, utc_us);
}

void hub::fuse_passing(std::int64_t now_us, skater& sk, const decoder& d, std::uint64_t rtc_us, std::int64_t utc_us) {
  const std::size_t loop = *d.loop;
  if (withheld_loop_ != loop) to_pipeline(now_us, sk, d, utc_us);
  // Laps (decoder-time differences) and the split from her previous loop.
  const auto done = sk.splits.on_passing(loop, rtc_us, utc_us);
  if (done.lap) {
    scratch_.clear();
    protocol::msg::write(scratch_, *done.lap);
    out_.publish(message_kind::lap, sk.cfg->id, std::make_shared<const std::string>(scratch_));
  }
  if (done.split) publish_split(sk, *done.split);
}

void hub::to_pipeline(std::int64_t now_us, skater& sk, const decoder& d, std::int64_t utc_us) {
  const std::size_t loop = *d.loop;
  const std::string& loop_name = cfg_.loops[loop].name;
  sk.arrival_clock_only = d.clock.current_source() == fusion::decoder_clock::source::arrival;
  // Position: the loop is a line across the track; alignment uncertainty adds along-track error.
  const double speed_guess = sk.pipeline->has_state() ? sk.pipeline->state_at(now_us).speed_mps : 10.0;
  const double sigma_m = std::hypot(0.35, d.clock.sigma_s() * speed_guess);
  const auto result = sk.pipeline->add_passing(utc_us, cfg_.loops[loop].s_m, sigma_m);
  switch (result) {
    case fusion::skater_pipeline::passing_result::accepted: ++passing_outcomes_["accepted"]; break;
    case fusion::skater_pipeline::passing_result::initialised: ++passing_outcomes_["initialised"]; break;
    case fusion::skater_pipeline::passing_result::gated:
      ++passing_outcomes_["gated"];
      logger->warn("skater {}: passing at {} rejected by the gate (far from the estimate)", sk.cfg->id, loop_name);
      break;
    case fusion::skater_pipeline::passing_result::too_old:
      ++passing_outcomes_["too_old"];
      logger->warn("skater {}: passing at {} older than the {} s history, not fused", sk.cfg->id, loop_name,
                   seconds(sk.pipeline->loops_history_us()));
      break;
  }
  if (result == fusion::skater_pipeline::passing_result::initialised) sk.origin_distance_m = cfg_.loops[loop].s_m;
}

}  // namespace rinknav::core

namespace rinknav::core {

std::string hub::decoder_memory_json() const {
  nlohmann::json j;
  j["decoders"] = nlohmann::json::object();
  for (const auto& d : decoders_) {
    if (!d.last_passing_number) continue;
    nlohmann::json recent = nlohmann::json::array();
    const std::size_t skip =
        d.recent_numbers.size() > recent_passings_persisted ? d.recent_numbers.size() - recent_passings_persisted : 0;
    for (std::size_t i = skip; i < d.recent_numbers.size(); ++i)
      recent.push_back({d.recent_numbers[i].first, d.recent_numbers[i].second});
    j["decoders"][d.cfg->id] = {{"last_passing_number", *d.last_passing_number}, {"recent", std::move(recent)}};
  }
  return j.dump() + "\n";
}

bool hub::restore_decoder_memory(std::int64_t now_us, std::string_view text, std::string& error) {
  const auto j = nlohmann::json::parse(text.begin(), text.end(), nullptr, false);
  const auto bad = [&](std::string why) {
    error = std::move(why);
    return false;
  };
  if (j.is_discarded() || !j.is_object() || !j.contains("decoders") || !j["decoders"].is_object())
    return bad("not JSON with a \"decoders\" object");
  // Checked whole before anything is taken: a half-restored memory would be worse than none.
  for (const auto& [id, m] : j["decoders"].items()) {
    if (!m.is_object() || !m.contains("last_passing_number") || !m["last_passing_number"].is_number_unsigned() ||
        m["last_passing_number"].get<std::uint64_t>() > 0xffffffffu || !m.contains("recent") || !m["recent"].is_array())
      return bad("decoders." + id + ": expected last_passing_number and recent");
    for (const auto& r : m["recent"])
      if (!r.is_array() || r.size() != 2 || !r[0].is_number_unsigned() || r[0].get<std::uint64_t>() > 0xffffffffu ||
          !r[1].is_number_unsigned())
        return bad("decoders." + id + ".recent: expected [number, rtc_us] pairs");
  }
  advance_to(now_us);
  record(now_us, "state", "decoders", {reinterpret_cast<const std::uint8_t*>(text.data()), text.size()});
  for (auto& d : decoders_) {
    const auto it = j["decoders"].find(d.cfg->id);
    if (it == j["decoders"].end()) continue;
    d.last_passing_number = (*it)["last_passing_number"].get<std::uint32_t>();
    d.recent_numbers.clear();
    d.recent_set.clear();
    for (const auto& r : (*it)["recent"]) {
      const std::pair key{r[0].get<std::uint32_t>(), r[1].get<std::uint64_t>()};
      if (d.recent_set.insert(key).second) d.recent_numbers.push_back(key);
    }
    logger->info("decoder {}: last passing {} before the restart, {} recent kept", d.cfg->id, *d.last_passing_number,
                 d.recent_numbers.size());
  }
  return true;
}

}  // namespace rinknav::core
