#include "clients/calibrate/six_position.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "protocol/imu.hpp"
#include "server/fusion/still_detector.hpp"

namespace rinknav::calibrate {

namespace {
constexpr double g = protocol::standard_gravity_mps2;
double norm(const std::array<double, 3>& v) { return std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]); }
}  // namespace

std::vector<reading> read_sensorlog(std::string_view text, std::size_t& skipped) {
  std::vector<reading> out;
  protocol::sensorlog_csv_parser csv;
  skipped = 0;
  while (!text.empty()) {
    const auto eol = text.find('\n');
    std::string_view line = text.substr(0, eol);
    text.remove_prefix(eol == std::string_view::npos ? text.size() : eol + 1);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    if (line.empty()) continue;
    protocol::imu_sample s;
    protocol::errc st;
    if (line.front() == '{' || line.front() == '[') {
      protocol::parse_imu_json(line, s, st);
    } else {
      st = csv.parse_line(line, s);
      if (st == protocol::errc::need_more) continue;  // the header
    }
    if (st != protocol::errc::ok || !s.has_acc || !s.has_gyro) {
      ++skipped;
      continue;
    }
    out.push_back({s.acc_time_s, s.specific_force_mps2, s.rate_rad_s});
  }
  return out;
}

std::vector<still_phase> still_phases(const std::vector<reading>& s) {
  std::vector<still_phase> out;
  std::size_t i = 0;
  while (i < s.size()) {
    std::size_t j = i;
    while (j + 1 < s.size()) {
      const auto& a = s[i].f_mps2;
      const auto& b = s[j + 1].f_mps2;
      const double df = std::hypot(b[0] - a[0], b[1] - a[1], b[2] - a[2]);
      if (df > 0.4 || norm(s[j + 1].w_rad_s) > 0.1) break;
      ++j;
    }
    const double dur = s[j].t_s - s[i].t_s;
    if (dur >= 2.0) {
      still_phase p;
      p.first = i;
      p.middle_first = i + (j - i) / 10;
      p.middle_last = j - (j - i) / 10;
      for (std::size_t k = p.middle_first; k <= p.middle_last; ++k) {  // the middle: no hand nearby
        for (int a = 0; a < 3; ++a) {
          p.f_mps2[a] += s[k].f_mps2[a];
          p.w_rad_s[a] += s[k].w_rad_s[a];
        }
      }
      const double n = static_cast<double>(p.n());
      for (int a = 0; a < 3; ++a) {
        p.f_mps2[a] /= n;
        p.w_rad_s[a] /= n;
      }
      p.seconds = dur;
      out.push_back(p);
    }
    i = j + 1;
  }
  return out;
}

rest_vibration rest_vibration_of(const std::vector<reading>& s, const still_phase& phase,
                                 const fusion::still_params& p) {
  fusion::still_detector still(p);
  rest_vibration highest;
  const auto vec = [](const std::array<double, 3>& v) { return Eigen::Vector3d(v[0], v[1], v[2]); };
  for (std::size_t k = phase.first; k <= phase.middle_last; ++k) {
    still.add(static_cast<std::int64_t>(std::llround(s[k].t_s * 1e6)), vec(s[k].f_mps2), vec(s[k].w_rad_s));
    if (k < phase.middle_first) continue;
    highest.force_mps2 = std::max(highest.force_mps2, still.vibration_mps2());
    highest.rate_rad_s = std::max(highest.rate_rad_s, still.gyro_vibration_rad_s());
  }
  return highest;
}

std::optional<config::imu_calibration> six_position(const std::vector<still_phase>& phases, std::string& error) {
  // Each of the six positions: the still phase with that axis closest to ±g (the longest wins).
  std::array<std::optional<still_phase>, 6> pos;  // +x −x +y −y +z −z
  for (const auto& p : phases) {
    for (int a = 0; a < 3; ++a) {
      if (std::abs(p.f_mps2[a]) < 0.8 * g) continue;
      const int k = 2 * a + (p.f_mps2[a] > 0 ? 0 : 1);
      if (!pos[k] || p.seconds > pos[k]->seconds) pos[k] = p;
    }
  }
  const char* names[] = {"+x up", "-x up", "+y up", "-y up", "+z up", "-z up"};
  error.clear();
  for (int k = 0; k < 6; ++k)
    if (!pos[k]) error += std::string(error.empty() ? "" : "; ") + "no still phase of at least 2 s with " + names[k];
  if (!error.empty()) {
    error += " (" + std::to_string(phases.size()) + " still phases found)";
    return std::nullopt;
  }
  config::imu_calibration cal;
  std::array<double, 3> w_sum{};
  std::size_t w_n = 0;
  for (int a = 0; a < 3; ++a) {
    const double up = pos[2 * a]->f_mps2[a], down = pos[2 * a + 1]->f_mps2[a];
    cal.acc_offset_mps2[a] = (up + down) / 2;  // eq. 2.1–2.2
    cal.acc_scale[a] = 2 * g / (up - down);    // eq. 2.3–2.4: corrected = (raw − offset)·scale
  }
  for (const auto& p : pos) {
    for (int a = 0; a < 3; ++a) w_sum[a] += p->w_rad_s[a] * static_cast<double>(p->n());
    w_n += p->n();
  }
  for (int a = 0; a < 3; ++a) cal.gyro_offset_rad_s[a] = w_sum[a] / static_cast<double>(w_n);  // eq. 2.7–2.8
  return cal;
}

}  // namespace rinknav::calibrate
