#include "server/fusion/clock_sync.hpp"

#include <algorithm>
#include <cmath>

namespace rinknav::fusion {

bool phone_clock::observe(double sensor_s, std::int64_t receive_us) noexcept {
  const double off = static_cast<double>(receive_us) / 1e6 - sensor_s;
  bool restarted = false;
  if (valid_) {
    // Delay only ever makes `off` larger (a stall of many seconds included), so only two
    // things mean a new clock epoch: sensor time jumping back (phone restart) or `off` far
    // below the envelope (the phone's clock stepped).
    const double expected = base_offset_s_ + slope_ * (sensor_s - base_sensor_s_);
    if (sensor_s < last_sensor_s_ - 1.0 || off < expected - 2.0) {
      bins_.clear();
      valid_ = false;
      restarted = true;
      last_sensor_s_ = sensor_s;
    }
  }
  last_sensor_s_ = std::max(last_sensor_s_, sensor_s);
  const auto second = static_cast<std::int64_t>(std::floor(sensor_s));
  // The fit depends on the bins only: refit when one changed (most samples of a second are
  // not its best, so most samples leave the fit as it is).
  bool changed = false;
  if (!bins_.empty() && bins_.back().second == second) {
    if (off < bins_.back().offset_s) bins_.back() = {second, sensor_s, off}, changed = true;
  } else if (bins_.empty() || second > bins_.back().second) {
    bins_.push_back({second, sensor_s, off});
    while (bins_.size() > window_bins) bins_.pop_front();
    changed = true;
  } else {
    // A late, reordered datagram from an earlier second: fold it into that bin.
    for (auto& b : bins_)
      if (b.second == second && off < b.offset_s) b = {second, sensor_s, off}, changed = true;
  }
  if (changed) refit();
  return restarted;
}

void phone_clock::refit() noexcept {
  if (bins_.empty()) return;
  valid_ = true;
  // Lower envelope: fit a line to the bins, then keep only those at or below it and refit,
  // so bins whose best datagram was still delayed do not pull the line up.
  auto fit = [&](auto&& use) {
    double n = 0, sx = 0, sy = 0, sxx = 0, sxy = 0;
    const double x0 = bins_.front().sensor_s;
    for (const auto& b : bins_) {
      if (!use(b)) continue;
      const double x = b.sensor_s - x0;
      n += 1;
      sx += x;
      sy += b.offset_s;
      sxx += x * x;
      sxy += x * b.offset_s;
    }
    if (n < 1) return false;
    const double den = n * sxx - sx * sx;
    slope_ = (n >= 10 && den > 1e-9) ? std::clamp((n * sxy - sx * sy) / den, -200e-6, 200e-6) : 0.0;
    base_sensor_s_ = x0 + sx / n;
    base_offset_s_ = sy / n;
    return true;
  };
  if (bins_.size() < 10) {
    // Too few seconds for a slope: the plain minimum.
    auto best = std::min_element(bins_.begin(), bins_.end(),
                                 [](const bin& a, const bin& b) { return a.offset_s < b.offset_s; });
    base_sensor_s_ = best->sensor_s;
    base_offset_s_ = best->offset_s;
    slope_ = 0;
    return;
  }
  fit([](const bin&) { return true; });
  for (int pass = 0; pass < 2; ++pass) {
    const double bs = base_sensor_s_, bo = base_offset_s_, sl = slope_;
    fit([&](const bin& b) { return b.offset_s <= bo + sl * (b.sensor_s - bs) + 1e-4; });
  }
  // The envelope touches the minima from below: shift the line down to the lowest residual.
  double min_res = 0;
  for (const auto& b : bins_)
    min_res = std::min(min_res, b.offset_s - (base_offset_s_ + slope_ * (b.sensor_s - base_sensor_s_)));
  base_offset_s_ += min_res;
}

std::optional<double> phone_clock::offset_s() const noexcept {
  if (!valid_) return std::nullopt;
  return base_offset_s_ + slope_ * (last_sensor_s_ - base_sensor_s_);
}

std::optional<std::int64_t> phone_clock::to_utc_us(double sensor_s) const noexcept {
  if (!valid_) return std::nullopt;
  const double off = base_offset_s_ + slope_ * (sensor_s - base_sensor_s_);
  return static_cast<std::int64_t>(std::llround((sensor_s + off) * 1e6));
}

decoder_clock::decoder_clock(std::optional<double> config_offset_s) noexcept : config_offset_s_(config_offset_s) {}

std::optional<double> decoder_clock::observe_get_time(std::int64_t sent_us, std::int64_t received_us,
                                                      std::uint64_t rtc_us) noexcept {
  if (received_us < sent_us) return std::nullopt;
  const std::int64_t mid = sent_us + (received_us - sent_us) / 2;
  const std::int64_t offset_us = static_cast<std::int64_t>(rtc_us) - mid;
  std::optional<double> step_s;
  // Round trips are milliseconds on a LAN, seconds at worst: beyond a second the clock moved.
  if (const auto now = offset_s();
      now && current_source() == source::get_time && std::abs(static_cast<double>(offset_us) / 1e6 - *now) > 1.0) {
    step_s = static_cast<double>(offset_us) / 1e6 - *now;
    get_time_.clear();
    arrival_.clear();
  }
  get_time_.push_back({offset_us, received_us - sent_us});
  while (get_time_.size() > get_time_window) get_time_.pop_front();
  return step_s;
}

void decoder_clock::observe_arrival(std::int64_t arrival_us, std::uint64_t rtc_us) noexcept {
  arrival_.push_back(arrival_us - static_cast<std::int64_t>(rtc_us));
  while (arrival_.size() > arrival_window) arrival_.pop_front();
}

decoder_clock::source decoder_clock::current_source() const noexcept {
  if (!get_time_.empty()) return source::get_time;
  if (config_offset_s_) return source::config;
  if (!arrival_.empty()) return source::arrival;
  return source::none;
}

std::optional<double> decoder_clock::offset_s() const noexcept {
  switch (current_source()) {
    case source::get_time: {
      auto best = std::min_element(get_time_.begin(), get_time_.end(),
                                   [](const sample& a, const sample& b) { return a.rtt_us < b.rtt_us; });
      return static_cast<double>(best->offset_us) / 1e6;
    }
    case source::config: return config_offset_s_;
    case source::arrival: {
      // arrival − rtc = delay − offset; its minimum is min_delay − offset. Delivery is at least
      // ~0.2 s late on real decoders, so take that off (documented, less certain).
      constexpr double min_delivery_delay_s = 0.2;
      const auto lowest = *std::min_element(arrival_.begin(), arrival_.end());
      return -(static_cast<double>(lowest) / 1e6 - min_delivery_delay_s);
    }
    case source::none: return std::nullopt;
  }
  return std::nullopt;
}

double decoder_clock::sigma_s() const noexcept {
  switch (current_source()) {
    case source::get_time: {
      auto best = std::min_element(get_time_.begin(), get_time_.end(),
                                   [](const sample& a, const sample& b) { return a.rtt_us < b.rtt_us; });
      return std::max(0.0005, static_cast<double>(best->rtt_us) / 2e6);
    }
    case source::config: return 0.01;
    case source::arrival: return 0.4;  // delivery spread 0.2–1.5 s
    case source::none: return 10;
  }
  return 10;
}

std::optional<std::int64_t> decoder_clock::to_utc_us(std::uint64_t rtc_us) const noexcept {
  auto off = offset_s();
  if (!off) return std::nullopt;
  return static_cast<std::int64_t>(rtc_us) - static_cast<std::int64_t>(std::llround(*off * 1e6));
}

}  // namespace rinknav::fusion
