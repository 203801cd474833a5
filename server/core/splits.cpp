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
      keep({kept_event::kind::lap, 0, 0, laps_, out.lap->lap_time, out.lap->t});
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
      keep({kept_event::kind::lap, 0, 0, laps_, out.lap->lap_time, out.lap->t});
    }
    if (!double_read && (!finish_rtc_us_ || rtc_us > *finish_rtc_us_)) {
      finish_rtc_us_ = rtc_us;
      finish_utc_us_ = utc_us;
    }
  }
  if (last_loop_ && last_loop_utc_us_ && *last_loop_ != loop && utc_us > *last_loop_utc_us_) {
    out.split = protocol::msg::split{skater_id_, (*loops_)[loop].name, (*loops_)[*last_loop_].name,
                                     seconds(utc_us - *last_loop_utc_us_), seconds(utc_us)};
    keep({kept_event::kind::loop_split, static_cast<std::int32_t>(loop), static_cast<std::int32_t>(*last_loop_), 0,
          out.split->split_time, out.split->t});
  }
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
    last_mark_m_.reset();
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
        const int mark_m = static_cast<int>(mark);
        if (last_mark_m_ && last_mark_cross_us_) {
          const auto& m =
              out.emplace_back(protocol::msg::split{skater_id_, mark_name(mark_m), mark_name(*last_mark_m_),
                                                    seconds(t_cross - *last_mark_cross_us_), seconds(t_cross), true});
          keep({kept_event::kind::mark_split, mark_m, *last_mark_m_, 0, m.split_time, m.t});
        }
        last_mark_m_ = mark_m;
        last_mark_cross_us_ = t_cross;
        last_mark_at_m_ = at;
      }
    }
  }
  last_station_m_ = st.station_m;
  last_state_t_us_ = st.t_us;
  return out;
}

std::string skater_splits::mark_name(int mark_m) { return std::to_string(mark_m) + " m"; }

void skater_splits::keep(const kept_event& e) {
  if (kept_.size() == events_kept) kept_.pop_front();
  kept_.emplace_back(e);
}

void skater_splits::write_kept(std::string& out) const {
  for (std::size_t i = 0; i < kept_.size(); ++i) {
    if (i) out += ',';
    const kept_event& e = kept_[i];
    switch (e.what) {
      case kept_event::kind::lap:
        protocol::msg::write(out, protocol::msg::lap{skater_id_, e.lap, e.time_s, e.t_s});
        break;
      case kept_event::kind::loop_split:
        protocol::msg::write(
            out, protocol::msg::split{skater_id_, (*loops_)[static_cast<std::size_t>(e.to)].name,
                                      (*loops_)[static_cast<std::size_t>(e.from)].name, e.time_s, e.t_s, false});
        break;
      case kept_event::kind::mark_split:
        protocol::msg::write(
            out, protocol::msg::split{skater_id_, mark_name(e.to), mark_name(e.from), e.time_s, e.t_s, true});
        break;
    }
  }
}

}  // namespace rinknav::core
