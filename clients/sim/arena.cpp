#include "clients/sim/arena.hpp"

#include <algorithm>
#include <cmath>
#include <ctime>
#include <numbers>

#include "protocol/p3.hpp"
#include "protocol/units.hpp"

namespace rinknav::sim {

namespace {

constexpr double g_mps2 = standard_gravity_mps2;
constexpr std::int64_t step_us = 10'000;  // 100 Hz truth, the phones' sensor rate
constexpr double dt = 1e-2;
constexpr double pi = std::numbers::pi;

Eigen::Matrix3d rot_x(double a) { return Eigen::AngleAxisd(a, Eigen::Vector3d::UnitX()).toRotationMatrix(); }
Eigen::Matrix3d rot_y(double a) { return Eigen::AngleAxisd(a, Eigen::Vector3d::UnitY()).toRotationMatrix(); }
Eigen::Matrix3d rot_z(double a) { return Eigen::AngleAxisd(a, Eigen::Vector3d::UnitZ()).toRotationMatrix(); }

/// Phone axes in body axes (body: x forward, y left, z up along the trunk).
Eigen::Matrix3d mounting_matrix(mounting m) {
  Eigen::Matrix3d r;
  switch (m) {
    case mounting::back_pouch:  // lower back, screen backwards, top of the phone up the spine
      r.col(0) = Eigen::Vector3d(0, -1, 0);
      r.col(1) = Eigen::Vector3d(0, 0, 1);
      r.col(2) = Eigen::Vector3d(-1, 0, 0);
      break;
    case mounting::armband:  // upper arm, top of the phone down the arm, screen outwards
      r.col(0) = Eigen::Vector3d(1, 0, 0);
      r.col(1) = Eigen::Vector3d(0, 0, -1);
      r.col(2) = Eigen::Vector3d(0, 1, 0);
      break;
    case mounting::box_flat:  // flat on the pushed box, screen up, turned 90°
      r = rot_z(pi / 2);
      break;
  }
  return r;
}

std::string format_number(double v, int decimals) {
  char buf[48];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}

/// SensorLog's loggingTime: local time with its UTC offset (+01:00 here).
std::string logging_time(std::int64_t utc_us) {
  const std::int64_t local_us = utc_us + 3600LL * 1'000'000;
  const std::time_t secs = static_cast<std::time_t>(local_us / 1'000'000);
  std::tm tm{};
  gmtime_r(&secs, &tm);
  char buf[64];
  std::snprintf(buf, sizeof buf, "%04d-%02d-%02dT%02d:%02d:%02d.%03d+01:00", tm.tm_year + 1900, tm.tm_mon + 1,
                tm.tm_mday, tm.tm_hour, tm.tm_min, tm.tm_sec, static_cast<int>((local_us / 1000) % 1000));
  return buf;
}

double smoothstep(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * (3 - 2 * x);
}

}  // namespace

std::optional<pattern> parse_pattern(std::string_view s) {
  if (s == "training") return pattern::training;
  if (s == "race") return pattern::race;
  if (s == "box") return pattern::box;
  return std::nullopt;
}

std::optional<mounting> parse_mounting(std::string_view s) {
  if (s == "back") return mounting::back_pouch;
  if (s == "arm") return mounting::armband;
  if (s == "flat") return mounting::box_flat;
  return std::nullopt;
}

scenario default_scenario(const config::config& cfg, std::uint64_t seed, double duration_s) {
  scenario sc;
  sc.seed = seed;
  sc.duration_s = duration_s;
  const skater_spec patterns[] = {
      {"", pattern::race, mounting::back_pouch, 13.6, 1.4, 3.0, 0.2, true, 0},
      {"", pattern::training, mounting::armband, 11.8, 1.6, 6.0, 0.2, true, 0},
      {"", pattern::box, mounting::box_flat, 5.0, 1.0, 9.0, 0.2, true, 0},
      {"", pattern::training, mounting::back_pouch, 12.2, 1.5, 12.0, 0.2, false, 0},
  };
  // The rink's config says what carries each phone: a box is simulated as the box, and no
  // skater as one.
  const skater_spec on_box = patterns[2],
                    on_skater = {"", pattern::training, mounting::back_pouch, 12.0, 1.5, 9.0, 0.2, true, 0};
  for (std::size_t i = 0; i < cfg.skaters.size() && i < 4; ++i) {
    skater_spec s = patterns[i];
    if (cfg.skaters[i].carrier == config::carrier::box)
      s = on_box, s.start_s = patterns[i].start_s;
    else if (s.kind == pattern::box)
      s = on_skater;
    s.id = cfg.skaters[i].id;
    if (!cfg.skaters[i].imu_device) s.phone = false;
    sc.skaters.push_back(s);
  }
  return sc;
}

arena::arena(const config::config& cfg, scenario sc, std::int64_t start_utc_us)
    : cfg_(cfg), sc_(std::move(sc)), track_(cfg.rink), rng_(sc_.seed), start_us_(start_utc_us), now_us_(start_utc_us) {
  std::uniform_real_distribution<double> u(-1, 1);
  std::normal_distribution<double> n(0, 1);
  for (const auto& d : cfg_.decoders) {
    decoder_sim ds;
    ds.cfg = &d;
    for (const auto& l : cfg_.loops)
      if (l.decoder == d.id) ds.loop_s_m = l.s_m;
    ds.dead = std::find(sc_.dead_decoders.begin(), sc_.dead_decoders.end(), d.id) != sc_.dead_decoders.end();
    // Decoder RTCs: set to local time by hand (hours off UTC, seconds off the hour) or drifting.
    const double hours[] = {1, 2, -5, 1, 9};
    ds.rtc_offset_s = 3600.0 * hours[decoders_.size() % 5] + 2.0 * u(rng_);
    ds.rtc_drift_ppm = 3.0 * u(rng_);
    ds.next_status_us = start_us_ + static_cast<std::int64_t>(1e6 * (1 + std::abs(u(rng_))));
    decoders_.push_back(std::move(ds));
  }
  for (const auto& spec : sc_.skaters) {
    skater_sim sk;
    sk.spec = spec;
    for (const auto& c : cfg_.skaters)
      if (c.id == spec.id) sk.cfg = &c;
    if (sk.cfg && sk.cfg->imu_device && spec.phone) sk.device = *sk.cfg->imu_device;
    sk.s = spec.start_station_m;
    sk.lane = 0;
    sk.prev_segment = track_.segment_at(sk.s).index;
    sk.l = spec.kind == pattern::race ? 0.4 : spec.kind == pattern::box ? 1.5 : 0.8;
    sk.trunk_pitch_max = (55 + 10 * std::abs(u(rng_))) * pi / 180;
    const Eigen::Matrix3d extra =
        rot_z(3 * pi / 180 * n(rng_)) * rot_y(3 * pi / 180 * n(rng_)) * rot_x(3 * pi / 180 * n(rng_));
    sk.mount = mounting_matrix(spec.mount) * extra;
    // iPhone-grade errors: accelerometer bias up to 0.025 g and 1–2 % scale; gyro bias up to 0.5 °/s.
    for (int i = 0; i < 3; ++i) {
      sk.acc_bias(i) = 0.025 * g_mps2 * u(rng_);
      sk.acc_scale(i) = 1 + 0.015 * u(rng_);
      sk.gyro_bias(i) = 0.5 * pi / 180 * u(rng_);
      sk.gyro_scale(i) = 1 + 0.005 * u(rng_);
    }
    if (sc_.perfect_phones) {
      sk.acc_bias.setZero();
      sk.gyro_bias.setZero();
      sk.acc_scale.setOnes();
      sk.gyro_scale.setOnes();
    }
    sk.boot_s = 2000 + 50000 * std::abs(u(rng_));
    sk.clock_ppm = 30 * u(rng_);
    sk.wall_offset_s = 3 * u(rng_);
    sk.last_cross_s.assign(decoders_.size(), -1e9);
    sk.prev_ankle_s = sk.s;
    skaters_.push_back(std::move(sk));
  }
}

std::size_t arena::skater_index(std::string_view id) const {
  for (std::size_t i = 0; i < skaters_.size(); ++i)
    if (skaters_[i].spec.id == id) return i;
  return skaters_.size();
}

arena::phone_errors arena::hidden_errors(std::size_t i) const {
  const auto& k = skaters_.at(i);
  return {k.acc_bias, k.acc_scale, k.gyro_bias, k.gyro_scale};
}

std::string arena::describe_phone(std::size_t i) const {
  const auto& k = skaters_.at(i);
  char buf[300];
  std::snprintf(buf, sizeof buf,
                "acc bias (%.3f %.3f %.3f) m/s², scale (%.3f %.3f %.3f), gyro bias (%.4f %.4f %.4f) rad/s",
                k.acc_bias.x(), k.acc_bias.y(), k.acc_bias.z(), k.acc_scale.x(), k.acc_scale.y(), k.acc_scale.z(),
                k.gyro_bias.x(), k.gyro_bias.y(), k.gyro_bias.z());
  return buf;
}

std::string arena::calibration_recording(std::size_t skater, double seconds_each) const {
  const auto& k = skaters_.at(skater);
  std::mt19937_64 rng(sc_.seed * 1'000'003 + skater);
  std::normal_distribution<double> n01(0, 1);
  Eigen::Vector3d bias = k.acc_bias, scale = k.acc_scale;
  if (!sc_.perfect_phones)
    for (int i = 0; i < 3; ++i) {
      bias(i) += 0.005 * n01(rng);
      scale(i) *= 1 + 0.0005 * n01(rng);
    }
  const double noise_acc = sc_.perfect_phones ? 0.0 : 0.02, noise_gyro = sc_.perfect_phones ? 0.0 : 0.003;
  std::string out =
      "accelerometerTimestamp_sinceReboot(s),accelerometerAccelerationX(G),accelerometerAccelerationY(G),"
      "accelerometerAccelerationZ(G),gyroTimestamp_sinceReboot(s),gyroRotationX(rad/s),gyroRotationY(rad/"
      "s),gyroRotationZ(rad/s)\n";
  double t_s = k.boot_s - 10 * (seconds_each + 2);  // minutes before the session starts
  const auto sample = [&](const Eigen::Vector3d& f_true, const Eigen::Vector3d& w_true) {
    Eigen::Vector3d f, w;
    for (int i = 0; i < 3; ++i) {
      f(i) = scale(i) * f_true(i) + bias(i) + noise_acc * n01(rng);
      w(i) = k.gyro_scale(i) * w_true(i) + k.gyro_bias(i) + noise_gyro * n01(rng);
    }
    // SensorLog's iOS convention, as the phone streams it: acceleration in G, the negative of
    // the specific force.
    out += format_number(t_s, 6) + "," + format_number(-f(0) / g_mps2, 6) + "," + format_number(-f(1) / g_mps2, 6) +
           "," + format_number(-f(2) / g_mps2, 6) + "," + format_number(t_s + 0.0004, 6) + "," +
           format_number(w(0), 6) + "," + format_number(w(1), 6) + "," + format_number(w(2), 6) + "\n";
    t_s += dt;
  };
  for (int axis = 0; axis < 3; ++axis)
    for (const double sign : {1.0, -1.0}) {
      const Eigen::Vector3d up = sign * Eigen::Vector3d::Unit(axis);
      for (double s = 0; s < seconds_each; s += dt) sample(g_mps2 * up, Eigen::Vector3d::Zero());
      // Turned by hand to the next side: 1 s at 1.6 rad/s (a quarter or half turn).
      const Eigen::Vector3d turn_axis = Eigen::Vector3d::Unit((axis + 1) % 3);
      for (double s = 0; s < 1.0; s += dt)
        sample(g_mps2 * (Eigen::AngleAxisd(1.6 * s, turn_axis).toRotationMatrix().transpose() * up), 1.6 * turn_axis);
    }
  return out;
}

std::uint64_t arena::rtc_us(const decoder_sim& d, std::int64_t utc_us) const {
  const double since_start_s = static_cast<double>(utc_us - start_us_) / 1e6;
  return static_cast<std::uint64_t>(utc_us +
                                    std::llround((d.rtc_offset_s + d.rtc_drift_ppm * 1e-6 * since_start_s) * 1e6));
}

std::vector<std::uint8_t> arena::get_time_reply(std::size_t decoder, std::int64_t t_us) const {
  const auto& d = decoders_.at(decoder);
  return protocol::p3::encode_get_time_reply(rtc_us(d, t_us), d.cfg->decoder_id.value_or(0));
}

std::vector<std::uint8_t> arena::resend(std::size_t decoder, std::uint32_t from, std::uint32_t until) const {
  std::vector<std::uint8_t> out;
  for (const auto& [number, bytes] : decoders_.at(decoder).sent)
    if (number >= from && number <= until) out.insert(out.end(), bytes.begin(), bytes.end());
  return out;
}

void arena::run_until(std::int64_t t_us, std::vector<event>& out, std::vector<truth_sample>* truth) {
  while (now_us_ + step_us <= t_us) {
    now_us_ += step_us;
    step(now_us_, truth);
  }
  while (!pending_.empty() && pending_.top().deliver_us <= t_us) {
    out.push_back(pending_.top());
    pending_.pop();
  }
}

void arena::step(std::int64_t t_us, std::vector<truth_sample>* truth) {
  std::uniform_real_distribution<double> u01(0, 1);
  std::normal_distribution<double> n01(0, 1);
  const double tt = static_cast<double>(t_us - start_us_) / 1e6;

  for (auto& d : decoders_) {
    if (t_us < d.next_status_us) continue;
    d.next_status_us += 5'000'000;
    protocol::p3::status st;
    st.noise = static_cast<std::uint16_t>(20 + 10 * u01(rng_));
    st.temperature = 21;
    st.input_voltage_dv = 120;
    pending_.push({t_us + 1000, event::kind::p3, static_cast<std::size_t>(&d - decoders_.data()),
                   protocol::p3::encode_status(st, d.cfg->decoder_id.value_or(0))});
  }

  for (std::size_t i = 0; i < skaters_.size(); ++i) {
    skater_sim& sk = skaters_[i];
    const skater_spec& sp = sk.spec;
    const bool box = sp.kind == pattern::box;
    // Speed along the path: standing, a start, strokes, a slow wave, a glide at the end.
    double base = 0, f_stroke = sp.stroke_hz;
    if (tt >= sp.start_s) {
      const double since = tt - sp.start_s;
      base = sp.cruise_mps * (1 - std::exp(-since / (box ? 2.0 : 2.8)));
      base *= 1 + 0.03 * std::sin(2 * pi * tt / 47 + static_cast<double>(i));
      const double glide_from = sc_.duration_s - 8;
      if (tt > glide_from) base = std::max(2.5, base - 1.0 * (tt - glide_from));
      f_stroke = sp.stroke_hz + (2.6 - sp.stroke_hz) * std::exp(-since / 4);
    }
    if (base > 0) sk.stroke_phase += 2 * pi * f_stroke * dt;
    const double amp = base > 0 ? (box ? 0.1 : 0.25) * std::min(1.0, base / sp.cruise_mps) : 0.0;
    sk.v = std::max(0.0, base + amp * std::sin(sk.stroke_phase));

    // Lateral: inner lane (training), alternating lanes with the crossing (race), the box.
    const auto seg = track_.segment_at(sk.s);
    double l_base = box ? 1.5 : 0.8;
    if (sp.kind == pattern::race) {
      // Lanes swap on the crossing straight, once per lap: inner 0.4 m, outer 4.4 m off the line.
      const double lane_l[2] = {0.4, 4.4};
      if (seg.index == 2 && sk.prev_segment != 2) {
        sk.cross_from_m = lane_l[sk.lane];
        sk.lane = 1 - sk.lane;
      }
      if (seg.index == 2) {
        const double w = track_.wrap(sk.s);
        const double frac = smoothstep((w - seg.start_m - 25) / (seg.end_m - seg.start_m - 50));
        l_base = sk.cross_from_m + (lane_l[sk.lane] - sk.cross_from_m) * frac;
      } else {
        l_base = lane_l[sk.lane];
      }
    }
    sk.prev_segment = seg.index;
    const double zigzag = box || base == 0 ? 0.0 : 0.15 * std::min(1.0, base / 5) * std::sin(sk.stroke_phase / 2);
    sk.l = l_base + zigzag;
    // The station rate is R/(R+l) of the speed in a curve and the speed on a straight: a step
    // that crosses a curve's start or end is split there (one rate for the whole step put a
    // 2 cm kink into the outer lane's path, a ±16 g spike in the accelerometer).
    double path_left_m = sk.v * dt;
    for (int part = 0; part < 3 && path_left_m > 0; ++part) {
      const auto here = track_.segment_at(sk.s);
      const double k = here.curve ? track_.line_radius_m() / (track_.line_radius_m() + l_base) : 1.0;
      const double room_m = here.end_m - track_.wrap(sk.s);
      if (path_left_m * k <= room_m) {
        sk.s += path_left_m * k;
        break;
      }
      sk.s += room_m + 1e-9;
      path_left_m -= room_m / k;
    }

    const auto p = track_.at(sk.s, sk.l);
    sk.pos.emplace_back(p.x_m, p.y_m);
    sk.times.push_back(t_us);
    const double sway_amp = box || base == 0 ? 0.0 : 0.3 / (pi * f_stroke) * std::min(1.0, base / sp.cruise_mps);
    sk.sway_yaw.push_back(sway_amp * std::sin(sk.stroke_phase / 2));
    sk.station_lateral.push_back({sk.s, sk.l});

    // Passings: the transponder on the ankle, ±0.3 m along the track with each stroke.
    const double ankle = sk.s + (box ? 0.0 : 0.3 * std::min(1.0, base / 4) * std::sin(sk.stroke_phase));
    detect_passings(sk, t_us, ankle);

    // Attitude of the sample two steps back (its acceleration needs the next position).
    const std::size_t n = sk.pos.size();
    if (n >= 3) {
      const Eigen::Vector2d v2 = (sk.pos[n - 1] - sk.pos[n - 3]) / (2 * dt);
      const Eigen::Vector2d a2 = (sk.pos[n - 1] - 2 * sk.pos[n - 2] + sk.pos[n - 3]) / (dt * dt);
      const double speed = v2.norm();
      const double heading = speed > 0.05 ? std::atan2(v2.y(), v2.x()) : track_.heading_at(sk.s);
      const double a_left = -std::sin(heading) * a2.x() + std::cos(heading) * a2.y();
      // The body leans so that the resultant of gravity and centripetal force goes through the
      // blade; it takes a quarter second to lean in.
      const double lean_target = box ? 0.0 : std::atan2(a_left, g_mps2);
      sk.lean += (lean_target - sk.lean) * dt / 0.25;
      const double pitch = box ? 0.0 : sk.trunk_pitch_max * std::clamp(speed / 4, 0.1, 1.0);
      const double roll_sway = box ? 0.0 : 1.3 * sk.sway_yaw[n - 2];
      const Eigen::Matrix3d R_wb = rot_z(heading + sk.sway_yaw[n - 2]) * rot_x(-sk.lean + roll_sway) * rot_y(pitch);
      sk.att.push_back(R_wb * sk.mount);
      if (sk.att.size() >= 3) {
        // Sample at index n−3: rate from the attitudes either side, acceleration from positions.
        const std::size_t m = sk.att.size();
        const Eigen::Matrix3d& R_prev = sk.att[m - 3];
        const Eigen::Matrix3d& R_mid = sk.att[m - 2];
        const Eigen::Matrix3d& R_next = sk.att[m - 1];
        const Eigen::AngleAxisd d(R_prev.transpose() * R_next);
        const Eigen::Vector3d w_phone = d.axis() * d.angle() / (2 * dt);
        const Eigen::Vector2d a1 = (sk.pos[n - 2] - 2 * sk.pos[n - 3] + sk.pos[n - 4]) / (dt * dt);
        const Eigen::Vector3d a_world(a1.x(), a1.y(), 0);
        const std::int64_t t_sample = sk.times[n - 3];
        emit_imu(sk, i, t_sample, a_world, R_mid, w_phone);
        if (truth) {
          const Eigen::Vector2d vel = (sk.pos[n - 2] - sk.pos[n - 4]) / (2 * dt);
          sk.path += (sk.pos[n - 3] - sk.pos[n - 4]).norm();
          truth_sample ts;
          ts.t_us = t_sample;
          ts.skater = i;
          ts.station_m = sk.station_lateral[n - 3][0];
          ts.lateral_m = sk.station_lateral[n - 3][1];
          ts.x_m = sk.pos[n - 3].x();
          ts.y_m = sk.pos[n - 3].y();
          ts.speed_mps = vel.norm();
          ts.path_m = sk.path;
          truth->push_back(ts);
        }
      }
    }
    while (sk.pos.size() > 5) {
      sk.pos.pop_front();
      sk.times.pop_front();
      sk.sway_yaw.pop_front();
      sk.station_lateral.pop_front();
    }
    while (sk.att.size() > 3) sk.att.pop_front();
  }
}

void arena::emit_imu(skater_sim& sk, std::size_t index, std::int64_t t_us, const Eigen::Vector3d& a_world,
                     const Eigen::Matrix3d& R_wp, const Eigen::Vector3d& w_phone) {
  std::normal_distribution<double> n01(0, 1);
  std::uniform_real_distribution<double> u01(0, 1);
  const bool keep_noise = !sc_.perfect_phones;
  if (!sc_.perfect_phones)
    for (int i = 0; i < 3; ++i) sk.gyro_walk(i) += 5e-5 * std::sqrt(dt) * n01(rng_);  // gyro bias random walk, rad/s/√s
  const double tt = static_cast<double>(t_us - start_us_) / 1e6;
  if (sk.device.empty() || tt < sk.spec.phone_join_s) return;

  const Eigen::Vector3d f_true = R_wp.transpose() * (a_world + Eigen::Vector3d(0, 0, g_mps2));
  const double moving = std::min(1.0, sk.v / (sk.spec.kind == pattern::box ? 3.0 : 8.0));
  const double vib_acc = !keep_noise ? 0.0 : (sk.spec.kind == pattern::box ? 0.15 : 0.35) * moving;
  Eigen::Vector3d f, w;
  for (int i = 0; i < 3; ++i) {
    f(i) = sk.acc_scale(i) * f_true(i) + sk.acc_bias(i) + (keep_noise ? 0.02 + vib_acc : 0.0) * n01(rng_);
    w(i) = sk.gyro_scale(i) * w_phone(i) + sk.gyro_bias(i) + sk.gyro_walk(i) +
           (keep_noise ? 0.003 + 0.01 * moving : 0.0) * n01(rng_);
  }
  // Wi-Fi: a few ms of delay, stalls of 0.1–0.3 s with a burst after them, lost datagrams.
  if (t_us >= sk.stall_until_us && u01(rng_) < 0.1 * dt)
    sk.stall_until_us = t_us + static_cast<std::int64_t>(1e5 + 2e5 * u01(rng_));
  if (u01(rng_) < sc_.udp_loss) return;
  std::int64_t deliver =
      t_us + 2000 + static_cast<std::int64_t>(std::exponential_distribution<double>(1.0 / 3000)(rng_));
  if (t_us < sk.stall_until_us) deliver = sk.stall_until_us + 200;
  deliver = std::max(deliver, sk.last_deliver_us + 100);
  sk.last_deliver_us = deliver;

  // SensorLog's iOS convention: acceleration in G, the negative of the specific force.
  const double sensor_s = sk.boot_s + tt * (1 + sk.clock_ppm * 1e-6);
  const std::string stamp = logging_time(t_us + static_cast<std::int64_t>(sk.wall_offset_s * 1e6));
  std::string j;
  j.reserve(420);
  if (sk.spec.csv) {
    if (t_us >= sk.csv_header_due_us) {
      j += "loggingTime(txt),deviceID(txt),accelerometerTimestamp_sinceReboot(s),accelerometerAccelerationX(G),"
           "accelerometerAccelerationY(G),accelerometerAccelerationZ(G),gyroTimestamp_sinceReboot(s),"
           "gyroRotationX(rad/s),gyroRotationY(rad/s),gyroRotationZ(rad/s)\n";
      sk.csv_header_due_us = t_us + 5'000'000;
    }
    j += stamp + "," + sk.device + "," + format_number(sensor_s, 6) + "," + format_number(-f(0) / g_mps2, 6) + "," +
         format_number(-f(1) / g_mps2, 6) + "," + format_number(-f(2) / g_mps2, 6) + "," +
         format_number(sensor_s + 0.0004, 6) + "," + format_number(w(0), 6) + "," + format_number(w(1), 6) + "," +
         format_number(w(2), 6) + "\n";
  } else {
    j += "{\"loggingTime\":\"" + stamp + "\",";
    j += "\"deviceID\":\"" + sk.device + "\",";
    j += "\"accelerometerTimestamp_sinceReboot\":\"" + format_number(sensor_s, 6) + "\",";
    j += "\"accelerometerAccelerationX\":\"" + format_number(-f(0) / g_mps2, 6) + "\",";
    j += "\"accelerometerAccelerationY\":\"" + format_number(-f(1) / g_mps2, 6) + "\",";
    j += "\"accelerometerAccelerationZ\":\"" + format_number(-f(2) / g_mps2, 6) + "\",";
    j += "\"gyroTimestamp_sinceReboot\":\"" + format_number(sensor_s + 0.0004, 6) + "\",";
    j += "\"gyroRotationX\":\"" + format_number(w(0), 6) + "\",";
    j += "\"gyroRotationY\":\"" + format_number(w(1), 6) + "\",";
    j += "\"gyroRotationZ\":\"" + format_number(w(2), 6) + "\"}";
  }
  pending_.push({deliver, event::kind::udp, index, std::vector<std::uint8_t>(j.begin(), j.end())});
}

void arena::detect_passings(skater_sim& sk, std::int64_t t_us, double ankle_s) {
  std::uniform_real_distribution<double> u01(0, 1);
  std::normal_distribution<double> n01(0, 1);
  const double prev = sk.prev_ankle_s;
  sk.prev_ankle_s = ankle_s;
  if (!sk.cfg || !sk.cfg->transponder) return;
  const double tt = static_cast<double>(t_us - start_us_) / 1e6;
  for (std::size_t di = 0; di < decoders_.size(); ++di) {
    auto& d = decoders_[di];
    if (!d.loop_s_m || d.dead) continue;
    const double before = track_.circular_diff(prev, *d.loop_s_m), after = track_.circular_diff(ankle_s, *d.loop_s_m);
    if (!(before < 0 && after >= 0 && after - before < 5)) continue;
    if (tt - sk.last_cross_s[di] < 3.0) continue;  // one passing per transit of the loop
    sk.last_cross_s[di] = tt;
    if (u01(rng_) < sc_.missed_detection) continue;
    const double frac = after / (after - before);
    const std::int64_t t_cross =
        t_us - static_cast<std::int64_t>(frac * 1e4) + static_cast<std::int64_t>(3000 * n01(rng_));
    protocol::p3::passing p;
    p.passing_number = d.next_number++;
    p.transponder = *sk.cfg->transponder;
    p.rtc_time_us = rtc_us(d, t_cross);
    p.strength = static_cast<std::uint16_t>(90 + 30 * u01(rng_));
    p.hits = static_cast<std::uint16_t>(20 + 30 * u01(rng_));
    auto bytes = protocol::p3::encode_passing(p, d.cfg->decoder_id.value_or(0));
    d.sent.emplace_back(*p.passing_number, bytes);
    if (d.sent.size() > 10000) d.sent.erase(d.sent.begin());
    // Reported after the transponder has left the loop: 0.2–1.5 s late.
    const std::int64_t deliver = t_cross + static_cast<std::int64_t>(2e5 + 1.3e6 * u01(rng_));
    pending_.push({deliver, event::kind::p3, di, std::move(bytes)});
  }
}

}  // namespace rinknav::sim
