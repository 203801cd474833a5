// A lap on the smoothed track: its profile on the 1 m grid and the figures a coach reads.
#include <algorithm>
#include <cmath>

#include "server/analysis/session_review.hpp"

namespace rinknav::analysis {

namespace {
/// A lap start further than this from the smoothed track's finish line: the smoother and the
/// decoder disagree, and a profile would be a lap shifted along the track.
constexpr double max_finish_mismatch_m = 30;
constexpr double stretch_m = 50;
/// A passing pins the lap's time at its loop only if the smoothed track is this close to it
/// (further: another lap's crossing, or a read the filter did not believe either).
constexpr double max_anchor_offset_s = 0.5;
/// Loops this near the finish line are the lap's ends, which the lap's own crossings pin.
constexpr double min_anchor_gap_m = 2;
constexpr double split_m = 100;

/// Linear interpolation of values on the grid at m (the grid is increasing).
double on_grid(const std::vector<double>& grid, const std::vector<double>& values, double m) {
  if (m <= grid.front()) return values.front();
  if (m >= grid.back()) return values.back();
  const auto k = static_cast<std::size_t>(std::upper_bound(grid.begin(), grid.end(), m) - grid.begin());
  const double f = (m - grid[k - 1]) / (grid[k] - grid[k - 1]);
  return values[k - 1] + f * (values[k] - values[k - 1]);
}
}  // namespace

std::vector<double> lap_grid_m(double lap_m) {
  std::vector<double> grid;
  for (double m = 0; m < lap_m - 1e-6; m += 1) grid.push_back(m);
  grid.push_back(lap_m);
  return grid;
}

lap_review measure_lap(const fusion::track& track, double finish_s_m, const std::vector<track_sample>& samples,
                       const std::vector<passing_at>& passings, const lap_crossing& crossing) {
  lap_review r;
  r.lap = crossing.lap;
  r.end_t = crossing.t;
  r.lap_time_s = crossing.lap_time_s;
  r.start_t = crossing.t - crossing.lap_time_s;
  if (samples.size() < 2 || r.start_t < samples.front().t || r.start_t > samples.back().t) return r;
  // The station only goes forward (the smoother's may step back a centimetre at a standstill).
  std::vector<double> station(samples.size());
  station[0] = samples[0].station_m;
  for (std::size_t i = 1; i < samples.size(); ++i) station[i] = std::max(station[i - 1], samples[i].station_m);
  const auto start_k = static_cast<std::size_t>(
      std::lower_bound(samples.begin(), samples.end(), r.start_t, [](const auto& a, double t) { return a.t < t; }) -
      samples.begin());
  const double s_at_start = station[std::min(start_k, samples.size() - 1)];
  const double mismatch = track.circular_diff(finish_s_m, track.wrap(s_at_start));
  if (std::abs(mismatch) > max_finish_mismatch_m) return r;
  const double s0 = s_at_start + mismatch;  // the finish line, unwrapped, at this lap's start
  const auto grid = lap_grid_m(track.lap_m());
  if (s0 < station.front() || s0 + track.lap_m() > station.back()) return r;
  std::vector<double> t(grid.size());
  r.speed_mps.resize(grid.size());
  r.x_m.resize(grid.size());
  r.y_m.resize(grid.size());
  r.stroke_rate_hz.resize(grid.size());
  for (std::size_t i = 0; i < grid.size(); ++i) {
    const double target = s0 + grid[i];
    auto k = static_cast<std::size_t>(std::lower_bound(station.begin(), station.end(), target) - station.begin());
    k = std::clamp<std::size_t>(k, 1, samples.size() - 1);
    const double span = station[k] - station[k - 1];
    const double f = span > 0 ? std::clamp((target - station[k - 1]) / span, 0.0, 1.0) : 1.0;
    const auto& a = samples[k - 1];
    const auto& b = samples[k];
    t[i] = a.t + f * (b.t - a.t);
    r.speed_mps[i] = a.speed_mps + f * (b.speed_mps - a.speed_mps);
    const auto p = track.at(finish_s_m + grid[i], a.lateral_m + f * (b.lateral_m - a.lateral_m));
    r.x_m[i] = p.x_m;
    r.y_m[i] = p.y_m;
    r.stroke_rate_hz[i] = (f < 0.5 ? a : b).stroke_rate_hz;
  }
  // The loops pin the times: each passing in the lap (and the lap's two finish crossings) is
  // the time at its loop's line, within milliseconds; between them the smoothed track's shape
  // is kept (its time offset interpolated along the lap). So the splits add up to the decoder's
  // lap time, and a comparison ends on the decoders' difference.
  const double lap_m = track.lap_m();
  std::vector<std::pair<double, double>> anchors{{0, r.start_t - t.front()}, {lap_m, r.end_t - t.back()}};
  for (const auto& p : passings) {
    if (p.t <= r.start_t || p.t >= r.end_t) continue;
    const double d = track.wrap(p.s_m - finish_s_m);
    if (d < min_anchor_gap_m || d > lap_m - min_anchor_gap_m) continue;  // the finish loop: the lap's ends
    const double offset = p.t - on_grid(grid, t, d);
    if (std::abs(offset) > max_anchor_offset_s) continue;  // not where the track says: no anchor
    anchors.emplace_back(d, offset);
  }
  std::sort(anchors.begin(), anchors.end());
  std::size_t a = 0;
  for (std::size_t i = 0; i < grid.size(); ++i) {
    while (a + 2 < anchors.size() && anchors[a + 1].first <= grid[i]) ++a;
    const auto& [d0, o0] = anchors[a];
    const auto& [d1, o1] = anchors[a + 1];
    const double f = d1 > d0 ? std::clamp((grid[i] - d0) / (d1 - d0), 0.0, 1.0) : 0.0;
    t[i] += o0 + f * (o1 - o0);
    if (i > 0) t[i] = std::max(t[i], t[i - 1] + 1e-4);  // time only goes forward along the lap
  }
  r.elapsed_s.resize(grid.size());
  for (std::size_t i = 0; i < grid.size(); ++i) r.elapsed_s[i] = t[i] - t[0];
  for (double from = 0; from < lap_m - 1e-6; from += split_m) {
    const double to = std::min(lap_m, from + split_m);
    r.splits_100m.push_back({from, to, on_grid(grid, r.elapsed_s, to) - on_grid(grid, r.elapsed_s, from)});
  }
  // Curves that lie within the lap (the finish line is on a straight at every rink we know).
  for (const double curve_start : {track.straight_m(), 2 * track.straight_m() + track.curve_m()}) {
    const double from = track.wrap(curve_start - finish_s_m), to = from + track.curve_m();
    if (to > lap_m + 1e-6) continue;
    r.curves.push_back({from, to, on_grid(grid, r.speed_mps, from), on_grid(grid, r.speed_mps, to)});
  }
  std::sort(r.curves.begin(), r.curves.end(), [](const auto& a, const auto& b) { return a.from_m < b.from_m; });
  r.fastest_50m = {0, 0, 1e9};
  r.slowest_50m = {0, 0, -1};
  for (double from = 0; from + stretch_m <= lap_m + 1e-6; from += 1) {
    const stretch s{from, from + stretch_m,
                    on_grid(grid, r.elapsed_s, from + stretch_m) - on_grid(grid, r.elapsed_s, from)};
    if (s.time_s < r.fastest_50m.time_s) r.fastest_50m = s;
    if (s.time_s > r.slowest_50m.time_s) r.slowest_50m = s;
  }
  // Stroke rate per straight and per curve, weighted by time (a slow metre counts longer).
  double straight_w = 0, straight_sum = 0, curve_w = 0, curve_sum = 0;
  for (std::size_t i = 0; i + 1 < grid.size(); ++i) {
    if (!r.stroke_rate_hz[i]) continue;
    const double dt = r.elapsed_s[i + 1] - r.elapsed_s[i];
    const bool curve = track.segment_at(finish_s_m + 0.5 * (grid[i] + grid[i + 1])).curve;
    (curve ? curve_w : straight_w) += dt;
    (curve ? curve_sum : straight_sum) += dt * *r.stroke_rate_hz[i];
  }
  if (straight_w > 0) r.stroke_rate_straights_hz = straight_sum / straight_w;
  if (curve_w > 0) r.stroke_rate_curves_hz = curve_sum / curve_w;
  return r;
}

}  // namespace rinknav::analysis
