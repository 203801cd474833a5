#include "clients/sim/hub_driver.hpp"

#include <span>
#include <variant>

#include "protocol/p3.hpp"

namespace rinknav::sim {

hub_driver::hub_driver(core::hub& h, arena& a, const config::config& cfg, std::int64_t start_us, requests* sent)
    : hub_(&h), arena_(&a), cfg_(&cfg), sent_(sent), next_us_(start_us) {
  for (const auto& d : cfg.decoders) h.on_tcp_open(start_us, "decoder:" + d.id);
}

void hub_driver::step(std::int64_t t_us, std::vector<truth_sample>* truth) {
  events_.clear();
  arena_->run_until(t_us, events_, truth);
  for (const auto& e : events_) {
    if (e.type == event::kind::udp)
      hub_->on_udp(e.deliver_us, phone_source(e.index), e.bytes);
    else
      hub_->on_tcp_data(e.deliver_us, "decoder:" + cfg_->decoders[e.index].id, e.bytes);
  }
  for (auto it = replies_.begin(); it != replies_.end();) {
    if (it->at_us <= t_us) {
      hub_->on_tcp_data(it->at_us, "decoder:" + cfg_->decoders[it->decoder].id, it->bytes);
      it = replies_.erase(it);
    } else {
      ++it;
    }
  }
  hub_->advance_to(t_us);
  answer(t_us);
  next_us_ = t_us + 10'000;
}

void hub_driver::run_until(std::int64_t until_us, std::vector<truth_sample>* truth) {
  for (; next_us_ <= until_us;) step(next_us_, truth);
}

void hub_driver::answer(std::int64_t t_us) {
  if (!sent_) return;
  for (auto& [source, bytes] : *sent_) {
    std::size_t di = 0;
    while (di < cfg_->decoders.size() && "decoder:" + cfg_->decoders[di].id != source) ++di;
    if (di == cfg_->decoders.size()) continue;
    protocol::p3::stream_splitter split;
    protocol::errc st;
    for (std::span<const std::uint8_t> rest(bytes); !rest.empty();) {
      rest = rest.subspan(split.put(rest, st));
      if (st != protocol::errc::ok) continue;
      protocol::p3::record rec;
      if (protocol::p3::decode(split.record(), rec) != protocol::errc::ok) continue;
      if (std::holds_alternative<protocol::p3::get_time>(rec.body))
        replies_.push_back({t_us + 2000, di, arena_->get_time_reply(di, t_us + 1000)});
      else if (auto* r = std::get_if<protocol::p3::resend>(&rec.body))
        replies_.push_back(
            {t_us + 5000, di, arena_->resend(di, r->from_passing.value_or(0), r->until_passing.value_or(0))});
    }
  }
  sent_->clear();
}

}  // namespace rinknav::sim
