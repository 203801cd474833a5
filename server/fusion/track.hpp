#pragma once
/// Rink geometry in the rink frame (README "Rink frame"): station along the measurement line
/// (0.5 m outside the inner edge) to position, heading and curvature.
#include "config/config.hpp"

namespace rinknav::fusion {

struct track_point {
  double x_m = 0, y_m = 0;
  double heading_rad = 0;  ///< direction of skating, rink frame, 0 = +x
  bool in_curve = false;
};

class track {
 public:
  explicit track(const config::rink_config& rink);
  double lap_m() const noexcept { return lap_m_; }
  double line_radius_m() const noexcept { return line_radius_m_; }
  double straight_m() const noexcept { return straight_m_; }
  /// Length of each curve along the measurement line.
  double curve_m() const noexcept { return curve_m_; }
  /// Wraps any station (unwrapped distance) into [0, lap).
  double wrap(double s_m) const noexcept;
  /// Point on the measurement line, moved `lateral_m` outward (toward the outer lane).
  track_point at(double s_m, double lateral_m = 0) const noexcept;
  /// at(s).heading_rad alone, the way to ask for the heading (the EKF asks it twice a
  /// sample; the point's cosine and sine in a curve are not needed there).
  double heading_at(double s_m) const noexcept;
  /// True if station s lies in a curve at least `margin_m` from either end of it.
  bool in_curve(double s_m, double margin_m = 0) const noexcept;
  /// Signed shortest difference a − b on the lap circle, in (−lap/2, lap/2].
  double circular_diff(double a_m, double b_m) const noexcept;
  /// The straight or curve that holds station s: [start_m, end_m) in wrapped stations.
  struct segment {
    int index;  ///< 0 bottom straight, 1 right curve, 2 top straight, 3 left curve
    double start_m, end_m;
    bool curve;
  };
  segment segment_at(double s_m) const noexcept;
  /// The curve start (or end) nearest to station s: its wrapped station, and how far it is
  /// ahead of s (signed, on the lap circle). Curves start at the straights' ends.
  struct boundary {
    double station_m;
    double ahead_m;
  };
  boundary nearest_curve_boundary(bool curve_start, double s_m) const noexcept;
  /// Curvature of the measurement line at s: 1/line_radius in curves, 0 on straights.
  double curvature(double s_m) const noexcept { return segment_at(s_m).curve ? 1.0 / line_radius_m_ : 0.0; }

 private:
  /// In a curve (w wrapped, within one): the angle of the point about that curve's centre,
  /// one expression for at() and heading_at() (their headings agree to the bit).
  double curve_angle_rad(double w) const noexcept;
  double straight_m_, line_radius_m_, lap_m_, curve_m_;
};

}  // namespace rinknav::fusion
