#pragma once
/// rinknav's one configuration file: loaded once, validated, defaults applied. Every error
/// names the JSON path and the reason (`config: skaters[1].transponder: expected an integer`);
/// unknown keys are errors so that typos do not pass silently.
#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "server/fusion/params.hpp"

namespace rinknav::config {

struct endpoint {
  std::string host;
  std::uint16_t port = 0;  ///< 0 = any free port (tests)
  std::string to_string() const { return host + ":" + std::to_string(port); }
};

/// "HOST:PORT" (also "[::1]:PORT"); nullopt if malformed.
std::optional<endpoint> parse_endpoint(std::string_view text);

/// A source network, "10.20.0.0/16", "fd00::/8" or one address; IPv4 is kept as its
/// IPv4-mapped IPv6 form, so one comparison serves both.
struct network {
  std::array<std::uint8_t, 16> address{};
  int prefix_bits = 128;
  bool contains(const std::array<std::uint8_t, 16>& v6_or_mapped) const noexcept;
};
/// "ADDRESS[/BITS]"; nullopt if malformed.
std::optional<network> parse_network(std::string_view text);

/// Who may send to a port: an empty list lets anyone (a trusted arena LAN).
struct allow_list {
  std::vector<network> networks;
  bool allows(const std::array<std::uint8_t, 16>& v6_or_mapped) const noexcept;
};

struct listen_config {
  endpoint http{"0.0.0.0", 8080};
  endpoint imu_udp{"0.0.0.0", 56204};
  endpoint bridge_tcp{"0.0.0.0", 5404};
  /// `listen.allow`: {"http": [...], "imu_udp": [...], "bridge_tcp": [...]}, each optional.
  allow_list allow_http, allow_imu_udp, allow_bridge_tcp;
  /// `listen.token`: when set, bridges (a hello line) and WebSocket subscribers (?token= or
  /// "Authorization: Bearer") must give it; pages, /healthz and /metrics stay open.
  std::optional<std::string> token;
};

/// A standard oval: two straights, two semicircles, two lanes (see README, "Rink frame").
struct rink_config {
  std::string name = "rink";
  double straight_m = 111.945;   ///< length of each straight (ISU standard track)
  double inner_radius_m = 26.0;  ///< radius of the inner edge of the inner lane
  double lane_width_m = 4.0;
};

/// A timing loop: a line across the whole track at station s_m, read by one decoder.
struct loop_config {
  std::string name;
  double s_m = 0;
  std::string decoder;  ///< decoders[].id
};

struct decoder_config {
  std::string id;
  std::optional<std::string> host;  ///< set when the server dials the decoder itself
  std::uint16_t port = 5403;
  std::optional<std::uint32_t> decoder_id;  ///< P3 0x81 value, identifies bridged records
  std::optional<double> clock_offset_s;     ///< decoder RTC − UTC when the operator knows it
  /// A dialed decoder silent this long is cut (cable pulled, switch down: no FIN) and
  /// redialed: decoders send STATUS about every 5 s, so three of them missed.
  double silence_s = 15.0;
};

/// Per-device accelerometer/gyro correction (study eq. 2.1–2.8), written by rinknav-calibrate.
/// Corrected = (raw − offset) · scale per axis, in the device frame after unit normalisation.
/// The gyro's scale is not measured by the six positions (they hold still): it is 1 unless
/// set from a known turn (a turntable, or whole turns against a table's edge).
struct imu_calibration {
  std::array<double, 3> acc_offset_mps2{0, 0, 0};
  std::array<double, 3> acc_scale{1, 1, 1};
  std::array<double, 3> gyro_offset_rad_s{0, 0, 0};
  std::array<double, 3> gyro_scale{1, 1, 1};
};

/// What the phone rides on. A skater leans 30° into the curves and bends 50–70° forward; a
/// box pushed on the ice (the study's set-up) or a sled stays level, so its tilt is the one
/// it had at the start.
enum class carrier { skater, box };

struct skater_config {
  std::string id;
  std::string name;
  std::optional<std::uint32_t> transponder;  ///< P3 0x03
  std::optional<std::string> imu_device;     ///< SensorLog deviceID, or "udp:IP:PORT"
  std::optional<imu_calibration> calibration;
  config::carrier carrier = config::carrier::skater;  ///< "carrier": "skater" (default) or "box"
};

/// Optional `mqtt`: the same JSON messages to a broker, for a central view of several rinks.
struct mqtt_config {
  std::string host;  ///< from `url`: mqtt://HOST[:PORT] (1883)
  std::uint16_t port = 1883;
  std::string topic;      ///< prefix; `{topic}/{skater}/estimate` etc. (default rinknav/{rink slug})
  double rate_hz = 5;     ///< estimates a skater a second (1–25), QoS 0; events QoS 1
  std::string client_id;  ///< default rinknavd-{rink slug}
};

struct config {
  listen_config listen;
  std::optional<mqtt_config> mqtt;
  rink_config rink;
  std::vector<loop_config> loops;
  std::vector<decoder_config> decoders;
  std::vector<skater_config> skaters;
  std::string record_dir = "sessions";
  /// Retention: the oldest session files are deleted while all of them together are over
  /// record_keep_gb (0: no limit), and any older than record_keep_days (0: kept). The file
  /// being written is never deleted.
  double record_keep_gb = 50;
  double record_keep_days = 0;
  /// The estimator's tuning (optional section `fusion`: `{"still": {"max_rate_rad_s": 0.1}}`,
  /// every name as in server/fusion/params.hpp); what is not given keeps its default.
  fusion::params fusion;
};

/// Parses and validates; on failure returns nullopt and sets `error` to one line
/// "config: PATH: reason".
std::optional<config> parse(std::string_view json_text, std::string& error);
/// Reads the file, then parse(); a file that cannot be read is reported the same way.
std::optional<config> load(const std::string& path, std::string& error);

/// The config as a recording keeps it (rinknavd writes it first in every session file, so a
/// session is reviewed with the rink, loops, skaters and tuning it was recorded with): the
/// JSON without `listen` and `mqtt` (addresses and the token are no part of a session). Nullopt
/// if the text is not a JSON object.
std::optional<std::string> for_recording(std::string_view json_text);

/// Lap length along the measurement line 0.5 m outside the inner edge.
double lap_length_m(const rink_config& r) noexcept;

}  // namespace rinknav::config
