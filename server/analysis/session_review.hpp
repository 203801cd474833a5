#pragma once
/// After the session: a recording replayed through the hub (the same code as live), each
/// skater's track smoothed with the future (a fixed-interval Rauch–Tung–Striebel smoother over
/// station, speed and acceleration, the passings as lines across the track), and every lap
/// measured on a 1 m grid of metres after the finish line (loops[0]). Shared by
/// rinknav-analyze and the daemon's /review. No sockets, no clocks: a file in, values out.
#include <atomic>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "config/config.hpp"
#include "server/fusion/track.hpp"

namespace rinknav::analysis {

/// What the live pipeline published, as read back from its messages (times UTC seconds).
struct live_estimate {
  double t = 0, s_m = 0, x_m = 0, y_m = 0, speed_mps = 0, sigma_pos_m = 0, sigma_speed_mps = 0;
  long lap = 0;
  std::optional<double> stroke_rate_hz;
  bool from_loops = false;  ///< no phone: the loops' extrapolation, nothing of its own
};
struct passing_at {
  double t = 0, s_m = 0;  ///< decoder-aligned time, the loop's station
};
struct lap_crossing {
  double t = 0, lap_time_s = 0;  ///< decoder-exact: both reads at the finish loop
  long lap = 0;
};

/// One step of the smoothed track (10 Hz): the station unwrapped (counts laps), the lane
/// offset and stroke rate from the live estimate at that time.
struct track_sample {
  double t = 0, station_m = 0, speed_mps = 0, lateral_m = 0;
  std::optional<double> stroke_rate_hz;
};

/// The smoother: live estimates (thinned to 2 Hz, weighted by their own sigmas) and passings.
/// Empty when under a second or ten estimates. A skater without a phone ends at her last
/// passing (nothing is known after it).
std::vector<track_sample> smooth_track(const fusion::track& track, std::vector<live_estimate> estimates,
                                       std::vector<passing_at> passings);

/// A stretch of the lap: [from_m, to_m) in metres after the finish line.
struct stretch {
  double from_m = 0, to_m = 0, time_s = 0;
  double speed_mps() const noexcept { return time_s > 0 ? (to_m - from_m) / time_s : 0; }
};
struct curve_speeds {
  double from_m = 0, to_m = 0;  ///< curve entry and exit, metres after the finish line
  double entry_mps = 0, exit_mps = 0;
};

/// One lap, finish to finish. The profile (every vector) is on the review's grid; it is empty
/// when the smoothed track does not cover the whole lap (the table still has the lap time).
struct lap_review {
  long lap = 0;
  double start_t = 0, end_t = 0;
  double lap_time_s = 0;  ///< from the decoder, not from the smoothed track
  bool best = false;      ///< the fastest of the skater's laps
  std::vector<double> elapsed_s, speed_mps, x_m, y_m;
  std::vector<std::optional<double>> stroke_rate_hz;
  std::vector<stretch> splits_100m;  ///< 0–100, 100–200 … the last up to the lap's end
  std::vector<curve_speeds> curves;
  stretch fastest_50m, slowest_50m;
  std::optional<double> stroke_rate_straights_hz, stroke_rate_curves_hz;  ///< time-weighted means
  bool has_profile() const noexcept { return !elapsed_s.empty(); }
};

/// The grid of every lap profile: 0, 1, 2 … metres after the finish line, and the lap's end.
std::vector<double> lap_grid_m(double lap_m);

/// Measures the lap [start_t, end_t] on the smoothed track (the finish line at finish_s_m):
/// positions and speeds from the track, times pinned to her passings (each loop's line at the
/// decoder's time) with the track's shape between them.
lap_review measure_lap(const fusion::track& track, double finish_s_m, const std::vector<track_sample>& samples,
                       const std::vector<passing_at>& passings, const lap_crossing& crossing);

struct skater_review {
  std::string id, name;
  bool phone = false;  ///< any estimate from a phone (else the loops alone)
  std::size_t passings = 0;
  std::vector<track_sample> samples;
  std::vector<lap_review> laps;
};

struct session_review {
  std::string file;  ///< the recording's file name
  std::uint64_t bytes = 0;
  config::rink_config rink;
  double lap_m = 0, finish_s_m = 0;
  std::vector<config::loop_config> loops;
  double start_t = 0, end_t = 0;  ///< first and last recorded input, UTC seconds
  std::size_t bad_lines = 0;      ///< recorded lines that did not read (a crash mid-line)
  bool recorded_config = false;   ///< reviewed with the config in the file (else the one given)
  std::uint64_t unreadable = 0;   ///< published messages that did not read back (a bug)
  std::vector<skater_review> skaters;
};

/// Replays the session at path with the config it begins with (rinknavd records its own), else
/// with `given` (sessions of other recorders), and reviews it. Nullopt
/// with err set when the file cannot be read or holds no input, or when *cancel turns true
/// (checked between recorded inputs: a daemon shutting down does not wait for a long session).
std::optional<session_review> review_session(const config::config& given, const std::string& path, std::string& err,
                                             const std::atomic<bool>* cancel = nullptr);

/// The config a session file begins with (`"ev":"config"` in its first lines), if it has one
/// that parses.
std::optional<config::config> recorded_config(const std::string& path);

/// The review as JSON (`{"type":"review","version":…}`; protocol/README.md "Review").
std::string review_json(const session_review& review);
/// Bump when the review's figures or JSON change: cached reviews of an older version are redone.
inline constexpr int review_version = 2;

/// CSV: every skater's smoothed track at 10 Hz, and the laps table (laps, 100 m splits, curves).
std::string track_csv(const session_review& review, const skater_review& skater);
std::string laps_csv(const session_review& review);

}  // namespace rinknav::analysis
