#include "server/core/splits.hpp"

#include <cmath>

#include "protocol/units.hpp"

namespace rinknav::core {

skater_splits::skater_splits(const fusion::track& track, const std::vector<config::loop_config>& loops,
                             std::string skater_id)
    : track_(&track), loops_(&loops), skater_id_(std::move(skater_id)) {}

skater_splits::passing_messages skater_splits::on_passing(std::size_t loop, std::uint64_t rtc_us, std::int64_t utc_us) {
  passing_messages out;
  if (loop == 0) {
    // A decoder clock that restarted (a reboot) reads lower for a later crossing: that one
    // lap is timed by UTC, the next ones by the new clock again.
    if (finish_rtc_us_ && rtc_us < *finish_rtc_us_ && finish_utc_us_ &&
        seconds(utc_us - *finish_utc_us_) >= min_lap_s) {
      ++laps_;
      out.lap = protocol::msg::lap{skater_id_, laps_, seconds(utc_us - *finish_utc_us_), seconds(utc_us)};
      finish_rtc_us_ = rtc_us;
      finish_utc_us_ = utc_us;
    }
    // A second read of the same crossing (within min_lap_s) is neither a lap nor the start of
    // the next: the lap runs from the first read.
    const bool double_read =
        finish_rtc_us_ && rtc_us > *finish_rtc_us_ && static_cast<double>(rtc_us - *finish_rtc_us_) / 1e6 < min_lap_s;
    if (finish_rtc_us_ && rtc_us > *finish_rtc_us_ && !double_read) {
      ++laps_;
      out.lap =
          protocol::msg::lap{skater_id_, laps_, static_cast<double>(rtc_us - *finish_rtc_us_) / 1e6, seconds(utc_us)};
    }
    if (!double_read && (!finish_rtc_us_ || rtc_us > *finish_rtc_us_)) {
      finish_rtc_us_ = rtc_us;
      finish_utc_us_ = utc_us;
    }
  }
  if (last_loop_ && last_loop_utc_us_ && *last_loop_ != loop && utc_us > *last_loop_utc_us_)
    out.split = protocol::msg::split{skater_id_, (*loops_)[loop].name, (*loops_)[*last_loop_].name,
                                     seconds(utc_us - *last_loop_utc_us_), seconds(utc_us)};
  const bool same_crossing_again = last_loop_ == loop && last_loop_utc_us_ && utc_us > *last_loop_utc_us_ &&
                                   seconds(utc_us - *last_loop_utc_us_) < min_lap_s;
  if (!same_crossing_again && (!last_loop_utc_us_ || utc_us > *last_loop_utc_us_)) {
    last_loop_ = loop;
    last_loop_utc_us_ = utc_us;
  }
  return out;
}

std::vector<protocol::msg::split> skater_splits::on_state(const fusion::skater_state& st) {
  std::vector<protocol::msg::split> out;
  if (!st.imu) {  // splits resume from the next mark after the EKF comes back
    last_station_m_.reset();
    last_mark_name_.reset();
    last_mark_cross_us_.reset();
    last_mark_at_m_.reset();
    return out;
  }
  if (last_station_m_ && st.station_m > *last_station_m_ && st.t_us > last_state_t_us_) {
    const double prev = *last_station_m_, lap = track_->lap_m();
    for (double k = std::floor(prev / lap); k <= std::floor(st.station_m / lap); k += 1) {
      for (double mark = 0; mark < lap; mark += fused_split_step_m) {
        const double at = k * lap + mark;
        // Each mark once: after the station was corrected backwards it is not crossed again.
        if (at <= prev || at > st.station_m || (last_mark_at_m_ && at <= *last_mark_at_m_)) continue;
        const double frac = (at - prev) / (st.station_m - prev);
        const auto t_cross =
            last_state_t_us_ + static_cast<std::int64_t>(frac * static_cast<double>(st.t_us - last_state_t_us_));
        const std::string name = std::to_string(static_cast<int>(mark)) + " m";
        if (last_mark_name_ && last_mark_cross_us_)
          out.push_back(protocol::msg::split{skater_id_, name, *last_mark_name_,
                                             seconds(t_cross - *last_mark_cross_us_), seconds(t_cross), true});
        last_mark_name_ = name;
        last_mark_cross_us_ = t_cross;
        last_mark_at_m_ = at;
      }
    }
  }
  last_station_m_ = st.station_m;
  last_state_t_us_ = st.t_us;
  return out;
}

}  // namespace rinknav::core
