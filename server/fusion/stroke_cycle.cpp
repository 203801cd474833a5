#include "server/fusion/stroke_cycle.hpp"

#include "protocol/units.hpp"

namespace rinknav::fusion {

window_speed window_speed_terms(const imu_history& h, std::uint64_t first, std::uint64_t last) {
  // The swing: the speed now less the window's mean, from the strokes alone. The along-track
  // accelerations less their mean, integrated: a constant error (a tilt, a bias) drops out
  // with the mean, so what is left is the swing of ±0.25 m/s, which the current speed has and
  // the window's mean rate and force do not. The mean itself and the window's lag behind now
  // give the trend, which the EKF takes when the acceleration is real.
  window_speed w;
  if (last <= first) return w;
  const double n = static_cast<double>(last - first + 1);
  for (std::uint64_t i = first; i <= last; ++i) {
    w.mean_along_mps2 += h.at(i).view.along_mps2;
    w.lag_s += seconds(h.at(last).t_us - h.at(i).t_us);
  }
  w.mean_along_mps2 /= n;
  w.lag_s /= n;
  double u = 0, sum_u = 0;
  for (std::uint64_t i = first; i <= last; ++i) {
    if (i > first) u += (h.at(i).view.along_mps2 - w.mean_along_mps2) * seconds(h.at(i).t_us - h.at(i - 1).t_us);
    sum_u += u;
  }
  w.swing_now_mps = u - sum_u / n;
  return w;
}

std::optional<stroke_means> stroke_cycle_means(const imu_history& h, std::uint64_t seq, double cycle_s,
                                               const stroke_params& p) {
  const imu_entry& last = h.at(seq);
  const std::uint64_t first = h.window_back(seq, static_cast<std::int64_t>(cycle_s * 1e6));
  if (first > seq) return std::nullopt;
  stroke_means m;
  for (std::uint64_t i = seq + 1; i-- > first;) {  // newest first, as the sums have always been taken
    if (!h.at(i).after_init) return std::nullopt;  // the window must lie wholly in the EKF's frame
    m.add(h.at(i).view);
  }
  const std::size_t n = seq + 1 - first;
  const double covered_s = seconds(last.t_us - h.at(first).t_us) + 0.01;
  // Gaps in the window: at least min_samples_per_s samples a second.
  if (covered_s < p.min_coverage * cycle_s || static_cast<double>(n) < p.min_samples_per_s * cycle_s)
    return std::nullopt;
  m.scale(1.0 / static_cast<double>(n));
  m.station_start_m = h.at(first).station_m;
  m.speed = window_speed_terms(h, first, seq);
  return m;
}

}  // namespace rinknav::fusion
