#pragma once
/// The simulated arena: skaters on the configured rink moved by their own physics (not the
/// estimator's model), the phones they carry with iPhone-grade errors speaking SensorLog
/// JSON over a lossy Wi-Fi, and one Mylaps decoder per loop speaking P3 with its own clock.
/// It produces the bytes that would reach the server, each with the server time it arrives,
/// plus the truth. No I/O: rinknav-sim puts the bytes on sockets, rinknav-bench feeds them
/// to the daemon's hub in simulated time.
#include <array>
#include <cstdint>
#include <deque>
#include <optional>
#include <queue>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Dense>

#include "config/config.hpp"
#include "server/fusion/track.hpp"

namespace rinknav::sim {

enum class pattern { training, race, box };
enum class mounting { back_pouch, armband, box_flat };

struct skater_spec {
  std::string id;  ///< config skaters[].id
  pattern kind = pattern::training;
  mounting mount = mounting::back_pouch;
  double cruise_mps = 12.5;       ///< speed along the path when skating steadily
  double stroke_hz = 1.5;         ///< pushes per second at cruise
  double start_s = 3.0;           ///< standing still until then
  double start_station_m = -3.0;  ///< where the skater stands (behind the start loop)
  bool phone = true;
  double phone_join_s = 0;  ///< the phone starts streaming at this time
  /// SensorLog CSV instead of JSON: one row a datagram, the header line before the first row
  /// and again every 5 s (a server started later learns the columns).
  bool csv = false;
};

struct scenario {
  std::uint64_t seed = 1;
  double duration_s = 120;
  std::vector<skater_spec> skaters;
  std::vector<std::string> dead_decoders;  ///< decoder ids whose loop detects nothing
  double missed_detection = 0.01;
  double udp_loss = 0.005;
  bool perfect_phones = false;  ///< no sensor errors (to separate model from sensor effects)
};

/// Parses "training", "race", "box" and mountings "back", "arm", "flat".
std::optional<pattern> parse_pattern(std::string_view s);
std::optional<mounting> parse_mounting(std::string_view s);
/// The demo's arena: four skaters on the config's skaters (race, training, box… one without phone).
scenario default_scenario(const config::config& cfg, std::uint64_t seed, double duration_s);

struct truth_sample {
  std::int64_t t_us = 0;
  std::size_t skater = 0;
  double station_m = 0;  ///< unwrapped, measurement line
  double lateral_m = 0;
  double x_m = 0, y_m = 0;
  double speed_mps = 0;  ///< along the path
  double path_m = 0;     ///< travelled since the session start
};

struct event {
  enum class kind { udp, p3 };
  std::int64_t deliver_us = 0;  ///< server time of arrival
  kind type = kind::udp;
  std::size_t index = 0;  ///< skater (udp) or decoder (p3)
  std::vector<std::uint8_t> bytes;
};

class arena {
 public:
  arena(const config::config& cfg, scenario sc, std::int64_t start_utc_us);

  /// Simulates up to server time t; appends the events delivered by then (in delivery order)
  /// and, if asked, the truth at 100 Hz.
  void run_until(std::int64_t t_us, std::vector<event>& out, std::vector<truth_sample>* truth);
  /// The decoder's reply to a GET_TIME received at server time t.
  std::vector<std::uint8_t> get_time_reply(std::size_t decoder, std::int64_t t_us) const;
  /// Passings of a decoder numbered from..until again (answer to RESEND), delivered now.
  std::vector<std::uint8_t> resend(std::size_t decoder, std::uint32_t from, std::uint32_t until) const;

  const scenario& spec() const noexcept { return sc_; }
  std::int64_t start_us() const noexcept { return start_us_; }
  /// Device id (SensorLog deviceID) of a skater, or empty without phone.
  const std::string& device(std::size_t skater) const { return skaters_[skater].device; }
  std::size_t skater_index(std::string_view id) const;
  /// The phone's hidden errors (measured = scale · true + bias, per device axis, in the
  /// specific force's sign and m/s², rad/s), for reports and tests.
  struct phone_errors {
    Eigen::Vector3d acc_bias, acc_scale, gyro_bias, gyro_scale;
  };
  phone_errors hidden_errors(std::size_t skater) const;
  std::string describe_phone(std::size_t skater) const;
  /// A SensorLog CSV recording (header and rows) of the skater's phone lying still on each
  /// side in turn, each axis up and then down, `seconds_each` each, turned by hand in between:
  /// the study's six positions, made at the rink before the session (what rinknav-calibrate
  /// reads). Its errors are the session's, moved a little by the minutes between: σ 0.005 m/s²
  /// of bias and 0.05 % of scale per axis. Its own random stream: the session's is unchanged.
  std::string calibration_recording(std::size_t skater, double seconds_each = 15) const;

 private:
  struct decoder_sim {
    const config::decoder_config* cfg = nullptr;
    std::optional<double> loop_s_m;
    bool dead = false;
    double rtc_offset_s = 0, rtc_drift_ppm = 0;
    std::uint32_t next_number = 1;
    std::int64_t next_status_us = 0;
    std::vector<std::pair<std::uint32_t, std::vector<std::uint8_t>>> sent;  ///< for RESEND
  };
  struct skater_sim {
    skater_spec spec;
    const config::skater_config* cfg = nullptr;
    std::string device;
    // kinematics
    double s = 0, l = 0, v = 0, path = 0, stroke_phase = 0, lean = 0, trunk_pitch_max = 1.0;
    int lane = 0;  ///< race: 0 inner, 1 outer
    int prev_segment = 0;
    double cross_from_m = 0.4;
    std::deque<Eigen::Vector2d> pos;  ///< last positions (100 Hz) for differences
    std::deque<Eigen::Matrix3d> att;  ///< last phone attitudes
    std::deque<std::int64_t> times;
    std::deque<double> sway_yaw;
    std::deque<std::array<double, 2>> station_lateral;
    Eigen::Matrix3d mount = Eigen::Matrix3d::Identity();
    // phone errors
    Eigen::Vector3d acc_bias, acc_scale, gyro_bias, gyro_scale, gyro_walk = Eigen::Vector3d::Zero();
    double boot_s = 0, clock_ppm = 0, wall_offset_s = 0;
    std::int64_t stall_until_us = 0;
    std::int64_t last_deliver_us = 0;
    std::int64_t csv_header_due_us = 0;
    std::vector<double> last_cross_s;  ///< per loop: last passing time (no double reads)
    double prev_ankle_s = 0;
  };
  void step(std::int64_t t_us, std::vector<truth_sample>* truth);
  void emit_imu(skater_sim& sk, std::size_t index, std::int64_t t_us, const Eigen::Vector3d& a_world,
                const Eigen::Matrix3d& R_wp, const Eigen::Vector3d& w_phone);
  void detect_passings(skater_sim& sk, std::int64_t t_us, double ankle_s);
  std::uint64_t rtc_us(const decoder_sim& d, std::int64_t utc_us) const;

  const config::config& cfg_;
  scenario sc_;
  fusion::track track_;
  std::mt19937_64 rng_;
  std::int64_t start_us_, now_us_;
  std::vector<skater_sim> skaters_;
  std::vector<decoder_sim> decoders_;
  struct later {
    bool operator()(const event& a, const event& b) const { return a.deliver_us > b.deliver_us; }
  };
  std::priority_queue<event, std::vector<event>, later> pending_;
};

}  // namespace rinknav::sim
