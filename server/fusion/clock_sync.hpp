#pragma once
/// Putting phone and decoder clocks on the server's UTC time base. Pure: driven only by the
/// times it is given.
#include <cstdint>
#include <deque>
#include <optional>

namespace rinknav::fusion {

/// Phone sensor clock (s since boot) → server UTC (µs), from receive times. Wi-Fi delay is
/// one-sided (2–300 ms, bursts after stalls), so the lower envelope of receive − sensor is the
/// offset; a line through the per-second minima over a sliding window follows clock drift.
class phone_clock {
 public:
  /// Feeds one sample's sensor time and its receive time. Returns true if the phone was seen
  /// to restart (sensor time jumped back) and the estimate was reset.
  bool observe(double sensor_time_s, std::int64_t receive_utc_us) noexcept;
  /// Server UTC µs of a sensor time; nullopt before the first observation.
  std::optional<std::int64_t> to_utc_us(double sensor_time_s) const noexcept;
  /// Current offset UTC − sensor clock, s.
  std::optional<double> offset_s() const noexcept;
  /// Drift of the phone clock against UTC, parts per million (0 until a window exists).
  double drift_ppm() const noexcept { return slope_ * 1e6; }

 private:
  struct bin {
    std::int64_t second;  ///< floor(sensor time)
    double sensor_s;      ///< sensor time of the minimum
    double offset_s;      ///< min(receive − sensor) in this second
  };
  void refit() noexcept;
  static constexpr std::size_t window_bins = 60;  ///< 60 s: long enough to see past a stall
  std::deque<bin> bins_;
  double last_sensor_s_ = -1;
  double base_sensor_s_ = 0, base_offset_s_ = 0, slope_ = 0;  ///< offset(t) = base + slope·(t − base_t)
  bool valid_ = false;
};

/// Decoder RTC (µs) → server UTC (µs). Best: GET_TIME round trips (offset = RTC − midpoint,
/// the replies with the smallest round trip win); next: an offset from the config; last: the
/// lower envelope of arrival − RTC over passings (late by ≥ 0.2 s, so less certain).
class decoder_clock {
 public:
  enum class source { none, arrival, get_time, config };
  explicit decoder_clock(std::optional<double> config_offset_s = std::nullopt) noexcept;
  /// A GET_TIME request sent at t_send, answered at t_recv with the decoder's RTC. A reply
  /// more than a second off the current offset is a clock step (a reboot, someone set it):
  /// the replies before it are dropped, and the step (s) returned.
  std::optional<double> observe_get_time(std::int64_t sent_utc_us, std::int64_t received_utc_us,
                                         std::uint64_t rtc_us) noexcept;
  /// A passing with its RTC arrived at arrival time (the fallback when nothing better exists).
  void observe_arrival(std::int64_t arrival_utc_us, std::uint64_t rtc_us) noexcept;
  std::optional<std::int64_t> to_utc_us(std::uint64_t rtc_us) const noexcept;
  /// Decoder RTC − UTC, s.
  std::optional<double> offset_s() const noexcept;
  source current_source() const noexcept;
  /// 1σ of the alignment, s: half the best round trip, or the delivery-delay spread.
  double sigma_s() const noexcept;

 private:
  struct sample {
    std::int64_t offset_us;
    std::int64_t rtt_us;
  };
  std::optional<double> config_offset_s_;
  std::deque<sample> get_time_;                       ///< last replies (sliding)
  std::deque<std::int64_t> arrival_;                  ///< arrival − RTC, last passings
  static constexpr std::size_t get_time_window = 30;  ///< 30 replies ≈ 5 min at one per 10 s
  static constexpr std::size_t arrival_window = 50;
};

}  // namespace rinknav::fusion
