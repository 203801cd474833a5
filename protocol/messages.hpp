#pragma once
/// The rinknav JSON messages a server sends to dashboards (one WebSocket text frame each) and
/// the one a client sends (subscribe). Documented in README.md, one JSON Schema per message
/// in schemas/. Numbers are always finite: a non-finite value is a bug upstream, and the
/// writer emits 0 for it rather than invalid JSON.
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "protocol/errc.hpp"

namespace rinknav::protocol::msg {

inline constexpr int protocol_version = 1;

struct rink_info {
  std::string name;
  double straight_m = 0;
  double inner_radius_m = 0;
  double lane_width_m = 0;
  double lap_m = 0;
};
struct loop_info {
  std::string name;
  double s_m = 0;
};
struct skater_info {
  std::string id;
  std::string name;
};

struct hello {
  std::string server;
  rink_info rink;
  std::vector<loop_info> loops;
  std::vector<skater_info> skaters;
};

/// Where an estimate's information comes from.
enum class source : std::uint8_t { fused, loops, imu };
std::string_view source_name(source s) noexcept;

struct estimate {
  std::string skater;
  double t = 0;            ///< UTC epoch s of the state
  double x = 0, y = 0;     ///< m, rink frame
  double s = 0;            ///< station, m in [0, lap)
  std::int64_t lap = 0;    ///< completed laps
  double distance_m = 0;   ///< along the skater's own path since session start
  double speed = 0;        ///< m/s
  double vx = 0, vy = 0;   ///< m/s, rink frame
  double heading = 0;      ///< rad, rink frame, 0 = +x
  double sigma_pos = 0;    ///< m, 1σ
  double sigma_speed = 0;  ///< m/s, 1σ
  source src = source::loops;
  std::optional<double> stroke_rate_hz;
};

struct passing {
  std::optional<std::string> skater;  ///< null when no skater has the transponder
  std::uint32_t transponder = 0;
  std::string loop;
  std::string decoder;
  double t = 0;                   ///< UTC epoch s of the crossing (decoder clock aligned)
  std::uint64_t rtc_time_us = 0;  ///< decoder clock as sent
  std::optional<std::uint32_t> passing_number;
};

struct lap {
  std::string skater;
  std::int64_t lap = 0;
  double lap_time = 0;  ///< s, from decoder-time differences
  double t = 0;
};

struct split {
  std::string skater;
  std::string loop;       ///< loop reached
  std::string from_loop;  ///< previous loop
  double split_time = 0;  ///< s since the previous loop, decoder-time difference
  double t = 0;
  bool fused = false;  ///< between 100 m marks of the fused track, not loops
};

struct decoder_status {
  std::string id;
  bool connected = false;
  std::optional<double> clock_offset_s;  ///< decoder RTC − UTC
  std::optional<double> last_status;     ///< UTC epoch s of the last STATUS record
  std::string clock_source;              ///< "get_time" | "config" | "arrival" | "none"
};
struct device_status {
  std::string device;
  std::string skater;
  double rate_hz = 0;
  double first_seen = 0;  ///< UTC s (server time) of her phone's first sample: it streams from then
  double last_seen = 0;
  std::optional<double> clock_offset_s;  ///< server UTC − phone sensor clock
};
struct unknown_device {
  std::string device;
  double last_seen = 0;
  std::uint64_t datagrams = 0;
};
struct status {
  double t = 0;
  std::vector<decoder_status> decoders;
  std::vector<device_status> devices;
  std::vector<unknown_device> unknown_devices;
};

void write(std::string& out, const hello& m);
void write(std::string& out, const estimate& m);
void write(std::string& out, const passing& m);
void write(std::string& out, const lap& m);
void write(std::string& out, const split& m);
void write(std::string& out, const status& m);
/// `{"type":"estimates","t":T,"estimates":[E,...]}`: each E an estimate message as written
/// above (what a subscriber with "frames" gets, one frame per tick instead of one message per
/// estimate).
void write_estimates_frame(std::string& out, double t, std::span<const std::string_view> estimates);
/// The events (passing, lap, split, status messages as sent alone) a frame carries, as the end
/// of it: `,"events":[...]}`. A frame from write_estimates_frame without its last byte, then
/// this, is that frame with them: the frame is written once for every client, this per client.
void write_frame_events_tail(std::string& out, std::span<const std::shared_ptr<const std::string>> events);

/// Reading back what the server sends (watch, analyze, bench: one way to read a message).
/// bad_json for text that is not a JSON object; bad_value when "type" is another message's or
/// a field is missing or of the wrong type. Unknown fields are ignored (a newer server may add
/// some). Never throws.
errc parse(std::string_view text, estimate& out) noexcept;
errc parse(std::string_view text, passing& out) noexcept;
errc parse(std::string_view text, lap& out) noexcept;
errc parse(std::string_view text, status& out) noexcept;
/// An estimates frame: every estimate in it, or an error if any of them is unusable.
errc parse(std::string_view text, std::vector<estimate>& out) noexcept;

/// `{"type":"subscribe","skaters":"*"|["id",...],"rate_hz":N,"frames":true}`. Without frames:
/// one estimate message per skater at up to rate_hz (0 = every filter step). With frames: one
/// estimates message per tick at rate_hz (at most 25 Hz; 0 = 25), each skater's latest in it,
/// what a dashboard drawing many skaters wants.
struct subscribe {
  bool all_skaters = true;
  std::vector<std::string> skaters;  ///< at most max_skaters, each a config id (≤ 63 bytes)
  double rate_hz = 10;
  bool frames = false;
  static constexpr std::size_t max_skaters = 64;
};
/// Parses a client message; bad_json, or bad_value naming nothing more (it is logged).
errc parse_subscribe(std::string_view text, subscribe& out) noexcept;

/// Appends `s` as a JSON string literal (quotes and escapes).
void append_json_string(std::string& out, std::string_view s);
/// Appends a finite double in shortest round-trip form (0 if not finite).
void append_json_number(std::string& out, double v);
/// Appends a finite double rounded to `decimals`, trailing zeros dropped (0 if not finite).
void append_json_fixed(std::string& out, double v, int decimals);

}  // namespace rinknav::protocol::msg
