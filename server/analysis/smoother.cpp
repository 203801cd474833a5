// The fixed-interval RTS smoother of a skater's track (moved here from rinknav-analyze).
#include <algorithm>
#include <cmath>

#include <Eigen/Dense>

#include "server/analysis/session_review.hpp"

namespace rinknav::analysis {

std::vector<track_sample> smooth_track(const fusion::track& track, std::vector<live_estimate> est,
                                       std::vector<passing_at> pass) {
  if (est.size() < 10) return {};
  std::sort(est.begin(), est.end(), [](auto& a, auto& b) { return a.t < b.t; });
  std::sort(pass.begin(), pass.end(), [](auto& a, auto& b) { return a.t < b.t; });
  // Unwrap the live station so that it counts laps.
  std::vector<double> s_unwrapped(est.size());
  s_unwrapped[0] = est[0].s_m;
  for (std::size_t i = 1; i < est.size(); ++i)
    s_unwrapped[i] = s_unwrapped[i - 1] + track.circular_diff(est[i].s_m, est[i - 1].s_m);
  // Without a phone nothing but the passings is known: the track ends at the last one.
  const bool loops_only = std::all_of(est.begin(), est.end(), [](const live_estimate& e) { return e.from_loops; });
  const double dt = 0.1, t0 = std::ceil(est.front().t * 10) / 10;
  const double t1 = loops_only && !pass.empty() ? std::min(est.back().t, pass.back().t) : est.back().t;
  if (t1 <= t0 + 1) return {};
  const std::size_t n = static_cast<std::size_t>((t1 - t0) / dt) + 1;
  using V3 = Eigen::Vector3d;
  using M3 = Eigen::Matrix3d;
  std::vector<V3> xf(n), xp(n);
  std::vector<M3> Pf(n), Pp(n);
  M3 F;
  F << 1, dt, 0.5 * dt * dt, 0, 1, dt, 0, 0, 1;
  const double jerk = 2.0;  // m/s³: strokes and the start
  M3 Q;
  Q << std::pow(dt, 5) / 20, std::pow(dt, 4) / 8, std::pow(dt, 3) / 6, std::pow(dt, 4) / 8, std::pow(dt, 3) / 3,
      dt * dt / 2, std::pow(dt, 3) / 6, dt * dt / 2, dt;
  Q *= jerk * jerk;
  V3 x(s_unwrapped[0], est[0].speed_mps, 0);
  M3 P = M3::Identity();
  P.diagonal() << 4, 25, 4;  // the speed is unknown until the second passing for a skater without phone
  std::size_t ei = 0, pi = 0;
  auto update = [&](double y, const Eigen::RowVector3d& h, double r) {
    const double S = (h * P * h.transpose())(0, 0) + r;
    const V3 K = P * h.transpose() / S;
    x += K * y;
    P = (M3::Identity() - K * h) * P;
  };
  for (std::size_t k = 0; k < n; ++k) {
    const double t = t0 + static_cast<double>(k) * dt;
    if (k > 0) {
      x = F * x;
      P = F * P * F.transpose() + Q;
    }
    xp[k] = x;
    Pp[k] = P;
    // Live estimates within this step, thinned to 2 Hz (they are correlated in time).
    while (ei < est.size() && est[ei].t <= t + dt / 2) {
      // Loops-only estimates are extrapolated passings: nothing of their own, not used.
      const double weight = 2.0;
      if (!est[ei].from_loops && static_cast<long>(est[ei].t * 2) != static_cast<long>((ei ? est[ei - 1].t : -1) * 2)) {
        const double lag = t - est[ei].t;
        update(s_unwrapped[ei] + est[ei].speed_mps * lag - x(0), Eigen::RowVector3d(1, 0, 0),
               std::pow(weight * est[ei].sigma_pos_m, 2) + 0.25);
        update(est[ei].speed_mps - x(1), Eigen::RowVector3d(0, 1, 0),
               std::pow(0.75 * weight * est[ei].sigma_speed_mps, 2) + 0.01);
      }
      ++ei;
    }
    // Passings: the loop's line at the crossing time (mapped to this step with the speed).
    while (pi < pass.size() && pass[pi].t <= t + dt / 2) {
      const double at = x(0) + x(1) * (pass[pi].t - t);
      const double y = track.circular_diff(pass[pi].s_m, track.wrap(at));
      // Gated only when the track is certain (a phone's track); a passing is the truth otherwise.
      if (std::abs(y) < std::max(15.0, 5 * std::sqrt(P(0, 0))))
        update(y, Eigen::RowVector3d(1, pass[pi].t - t, 0), 0.35 * 0.35);
      ++pi;
    }
    xf[k] = x;
    Pf[k] = P;
  }
  // Backward pass.
  std::vector<track_sample> out(n);
  V3 xs = xf[n - 1];
  out[n - 1] = {t0 + static_cast<double>(n - 1) * dt, xs(0), std::max(0.0, xs(1)), 0, std::nullopt};
  for (std::size_t k = n - 1; k-- > 0;) {
    const M3 C = Pf[k] * F.transpose() * Pp[k + 1].inverse();
    xs = xf[k] + C * (xs - xp[k + 1]);
    out[k] = {t0 + static_cast<double>(k) * dt, xs(0), std::max(0.0, xs(1)), 0, std::nullopt};
  }
  // The lane (the live estimate's offset from the measurement line) and the stroke rate from
  // the live estimate at or before each step; the station is the smoothed one.
  std::size_t j = 0;
  for (auto& p : out) {
    while (j + 1 < est.size() && est[j + 1].t <= p.t) ++j;
    const auto on_line = track.at(est[j].s_m);
    const double lateral = (est[j].x_m - on_line.x_m) * std::sin(on_line.heading_rad) -
                           (est[j].y_m - on_line.y_m) * std::cos(on_line.heading_rad);
    p.lateral_m = std::clamp(lateral, -0.5, 8.0);
    p.stroke_rate_hz = est[j].stroke_rate_hz;
  }
  return out;
}

}  // namespace rinknav::analysis
