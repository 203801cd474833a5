#include "server/fusion/track.hpp"

#include <cmath>
#include <numbers>

namespace rinknav::fusion {

track::track(const config::rink_config& rink)
    : straight_m_(rink.straight_m),
      line_radius_m_(rink.inner_radius_m + 0.5),
      lap_m_(config::lap_length_m(rink)),
      curve_m_(std::numbers::pi * (rink.inner_radius_m + 0.5)) {}

double track::wrap(double s) const noexcept {
  double w = std::fmod(s, lap_m_);
  if (w < 0) w += lap_m_;
  return w;
}

double track::circular_diff(double a, double b) const noexcept {
  double d = wrap(a - b);
  if (d > lap_m_ / 2) d -= lap_m_;
  return d;
}

bool track::in_curve(double s, double margin_m) const noexcept {
  const double w = wrap(s);
  const double c1 = straight_m_, c2 = 2 * straight_m_ + curve_m_;
  return (w > c1 + margin_m && w < c1 + curve_m_ - margin_m) || (w > c2 + margin_m && w < c2 + curve_m_ - margin_m);
}

track::segment track::segment_at(double s) const noexcept {
  const double w = wrap(s);
  const double b1 = straight_m_, b2 = straight_m_ + curve_m_, b3 = 2 * straight_m_ + curve_m_;
  if (w < b1) return {0, 0, b1, false};
  if (w < b2) return {1, b1, b2, true};
  if (w < b3) return {2, b2, b3, false};
  return {3, b3, lap_m_, true};
}

track::boundary track::nearest_curve_boundary(bool curve_start, double s_m) const noexcept {
  const double w = wrap(s_m);
  const double marks[2] = {curve_start ? straight_m_ : straight_m_ + curve_m_,
                           curve_start ? 2 * straight_m_ + curve_m_ : 0.0};
  boundary best{marks[0], circular_diff(marks[0], w)};
  const double d = circular_diff(marks[1], w);
  if (std::abs(d) < std::abs(best.ahead_m)) best = {marks[1], d};
  return best;
}

double track::curve_angle_rad(double w) const noexcept {
  return w < straight_m_ + curve_m_ ? -std::numbers::pi / 2 + (w - straight_m_) / line_radius_m_
                                    : std::numbers::pi / 2 + (w - 2 * straight_m_ - curve_m_) / line_radius_m_;
}

double track::heading_at(double s) const noexcept {
  const double w = wrap(s);
  const bool top_straight = w >= straight_m_ + curve_m_ && w < 2 * straight_m_ + curve_m_;
  const double heading_rad = w < straight_m_ ? 0.0
                             : top_straight  ? std::numbers::pi
                                             : curve_angle_rad(w) + std::numbers::pi / 2;
  return std::remainder(heading_rad, 2 * std::numbers::pi);
}

track_point track::at(double s, double lateral_m) const noexcept {
  const double w = wrap(s);
  const double half = straight_m_ / 2;
  const double r = line_radius_m_ + lateral_m;
  track_point p;
  if (w < straight_m_) {  // bottom straight, +x, at y = −r
    p = {-half + w, -r, 0.0, false};
  } else if (w < straight_m_ + curve_m_) {  // right curve around (+half, 0), counter-clockwise
    const double phi = curve_angle_rad(w);
    p = {half + r * std::cos(phi), r * std::sin(phi), phi + std::numbers::pi / 2, true};
  } else if (w < 2 * straight_m_ + curve_m_) {  // top straight, −x, at y = +r
    p = {half - (w - straight_m_ - curve_m_), r, std::numbers::pi, false};
  } else {  // left curve around (−half, 0)
    const double phi = curve_angle_rad(w);
    p = {-half + r * std::cos(phi), r * std::sin(phi), phi + std::numbers::pi / 2, true};
  }
  p.heading_rad = std::remainder(p.heading_rad, 2 * std::numbers::pi);
  return p;
}

}  // namespace rinknav::fusion
