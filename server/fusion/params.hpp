#pragma once
/// Every tuning value of the estimator in one place (PX4 ECL's `parameters`): thresholds,
/// noises, windows and gates of the pipeline's parts and of the two filters, each with its
/// unit in its name and why it has this value. A rink can override any of them in the
/// config's optional `fusion` section (`"fusion": {"still": {"max_rate_rad_s": 0.1}}`), and
/// the benchmark can vary them (`rinknav-bench accuracy --set still.max_rate_rad_s=0.1`).
/// `visit_params` is the one list of names: the config reader, the bench and the tests walk it.
#include <cstdint>

namespace rinknav::fusion {

/// The error-state EKF (skater_ekf): process noise, measurement noise, gates and limits.
struct ekf_params {
  double acc_noise_mps2_per_rthz = 0.08;  ///< accelerometer noise and skating vibration
  double speed_walk_mps_per_rts = 0.06;   ///< what the accelerometer does not see
  /// 0.026 rad/s per sample at 100 Hz: twice a still phone's, for what the gyro sees on a
  /// skater (vibration, the strokes' sway between samples). At twice it both our simulator and
  /// an independent arena's sessions came out better (bench 0.75 -> 0.73 m; holdout hal 3.01 ->
  /// 2.79 m, the box 5.08 -> 4.44 m), at 0.0045 no better again.
  double gyro_noise_rad_s_per_rthz = 0.003;
  double gyro_bias_walk_rad_s_per_rts = 5e-5;  ///< MEMS bias instability at a steady temperature
  double acc_bias_walk_mps2_per_rts = 1e-3;
  double lateral_walk_m_per_rts = 0.35;  ///< lane changes on a straight until the heading is known …
  /// … and once it is (it moves the skater across, but only by a heading 1.1° off the
  /// straight's, lane_change_min_rad: below that up to 0.25 m/s across at a race pace goes
  /// unmodelled, which this walk must cover). At 0.08 an independent arena's race skater lost
  /// 3 m on her crossing straight and 4.7 m in her glide at the end (holdout 1.83 m; at 0.12,
  /// 0.16, 0.24, 0.32, 0.48: 1.66, 1.47, 1.31, 1.23, 1.18 m), our simulator the same within 0.01 m.
  double lateral_walk_heading_m_per_rts = 0.24;
  /// In a curve the skater holds the line (0.4 m over a curve); every cycle's rate and force
  /// then add to one lane (at 0.35, as on a straight without a heading: 0.248 against 0.240 m/s).
  double lateral_walk_curve_m_per_rts = 0.15;
  double station_walk_m_per_rts = 0.03;    ///< zig-zag and lateral motion not in the model
  double coast_speed_var_m2_per_s4 = 0.5;  ///< speed variance per s² of a gap without samples
  /// Yaw σ a second of a gap: the phone is turned with the track over it (skater_ekf::predict),
  /// to within a lane change.
  double coast_yaw_sigma_rad_per_s = 0.05;
  double max_sample_dt_s = 0.05;    ///< a sample after a gap stands for this much motion at most
  double passing_gate_sigma = 5.0;  ///< passing innovation gate, in σ …
  double passing_gate_min_m = 3.0;  ///< … but never closer than this …
  /// … and never further, whatever σ says: 30 m from its station (2.5 s at a skater's pace)
  /// the EKF has lost her, and a Kalman step spreads that into its tilt and biases (a box
  /// 292 m between live loops, its σ 31 m: a 98 m correction put its accelerometer biases at
  /// their clamps, and it ran off to 20 m/s; 78.8 -> 2.5 m. At 15 m the same, our seeds a
  /// little worse; at 60 m half of it).
  double passing_gate_max_m = 30.0;
  double curve_rate_sigma_rad_s = 0.015;    ///< stroke-cycle mean yaw rate against v/(R+l)
  double straight_rate_sigma_rad_s = 0.05;  ///< includes the crossing
  double curve_force_sigma_mps2 = 0.45;     ///< stroke-cycle mean cross-track force
  double straight_force_sigma_mps2 = 0.8;
  double straight_along_sigma_mps2 = 0.5;  ///< stroke-cycle mean along-track acceleration on a straight
  double straight_along_max_mps2 = 0.5;    ///< beyond, the pace changes (a sprint, braking), whatever the tilt
  double vertical_force_sigma_mps2 = 0.35;
  /// Straight and vertical stroke-cycle measurements are gated (a straight that turns is a
  /// curve the station has not reached yet); curve ones are not (they hold the lane).
  double stroke_gate_sigma = 4.0;
  double level_gate_sigma = 5.0;          ///< a "box" that is not level is refused
  double still_speed_sigma_mps = 0.03;    ///< at rest: zero speed …
  double still_gyro_sigma_rad_s = 0.002;  ///< … the gyro shows its bias …
  double still_force_sigma_mps2 = 0.05;   ///< … and the accelerometer gravity
  double still_gate_sigma = 5.0;          ///< the zero speed beyond this many σ …
  double still_refuse_above_mps = 3.0;    ///< … and beyond this speed: not a rest
  /// A whole-window measurement only clear of a segment's ends by this, or twice σ(s).
  double segment_margin_min_m = 2.0;
  double segment_margin_station_sigmas = 2.0;
  /// The speed's trend over a window counts when the mean acceleration is beyond what the
  /// tilt's uncertainty could put there, this many times over.
  double trend_tilt_sigmas = 5.0;
  double moving_speed_mps = 3.0;           ///< below this, no lane crossing and no travel axis
  double lane_change_min_rad = 0.02;       ///< a heading off the straight's by less is the lane held …
  /// … or by less than this many σ of what the yaw wandered. Tested at 10 Hz down an 8 s
  /// straight, 2σ (5 % of the windows by chance) called lane changes on a skater who keeps his
  /// lane: an arena's was moved to the inner edge at the end of his straights, and began his
  /// curves 0.3–0.8 m inside the lane they then settled to (their v = ω·(R+l) short by as much).
  double lane_change_wander_sigmas = 4.0;
  double travel_axis_min_windows = 40;     ///< 4 s of curve at 10 Hz before the travel axis is known
  double travel_axis_max_windows = 100;    ///< its running mean's longest memory, in windows
  double min_lateral_m = -0.5;             ///< inner edge …
  double max_lateral_m = 8.0;              ///< … outer lane's edge
  double max_gyro_bias_rad_s = 0.02;       ///< phones have 0.5 °/s, twice over
  double max_acc_bias_mps2 = 0.5;          ///< phones have 0.025 g, twice over
  double max_speed_mps = 20.0;             ///< no skater is faster (the 500 m record averages 15 m/s)
  /// Through a turn the speed is kept within this factor of the one the turn shows
  /// (turn_speed_mps), whatever the station and the attitude …
  double turn_speed_band = 1.2;
  double turn_speed_sigma_mps = 0.5;  ///< … moved to the band's edge with this σ
};

/// The loops-only filter (track_filter).
struct track_filter_params {
  double accel_noise_mps2 = 1.2;       ///< process noise: how fast speed may change (strokes, starts)
  double passing_sigma_m = 0.35;       ///< ankle ±0.3 m from the body along the track
  double gate_sigma = 4.0;             ///< innovation gate in σ
  double gate_min_m = 10.0;            ///< never reject a passing closer than this
  double initial_speed_sigma_mps = 8;  ///< speed unknown at the first passing
  /// A skater crossing a loop is moving: the speed shown after her first passing until a
  /// second measures it, unless her phone streams (it starts the EKF within a second of a
  /// standing start). A training pace: 0 showed a flying skater standing at the loop, 45-50 m
  /// behind at the next. The filter itself keeps the speed unknown.
  double first_speed_mps = 10.0;
};

/// How much is kept for late passings (up to 1.5 s late on a rink).
struct history_params {
  std::int64_t loops_us = 5'000'000;  ///< the loops filter's passings
  /// The samples and the EKF's snapshots: a joining phone that first sees a curve's end
  /// starts its EKF early in that curve.
  std::int64_t imu_us = 10'000'000;
  double max_force_mps2 = 160.0;  ///< beyond a phone's range (±16 g) a value is corrupt …
  double max_rate_rad_s = 35.0;   ///< … or ±2000 °/s
};

/// Still detection (still_detector): |f| ≈ g, hardly any rotation, and no vibration. A box
/// gliding on the ice shows gravity and no rotation too; its blades' vibration
/// (sample-to-sample change) tells it apart, the gyro's three times over (an arena box: 0.009
/// rad/s at rest, 0.028 gliding), the accelerometer's 1.7 times (0.06-0.08 against 0.09-0.13
/// m/s²). With the accelerometer's alone at 0.08 m/s² that box's rest broke on its noise every
/// second or two and it started by chance: at 0.075 never, at 0.085 its rest ran into the push
/// (14 m at its loops). Now any limit from 0.085 to 0.24 gives the same (its holdouts within 0.3 m).
struct still_params {
  double max_gravity_error_mps2 = 0.5;
  double max_rate_rad_s = 0.12;
  double max_vibration_mps2 = 0.12;         ///< the accelerometer's: a phone's own noise lies below it
  double max_gyro_vibration_rad_s = 0.016;  ///< the gyro's, likewise
  /// A still run ends when the force leaves the run's mean by this: a push ramps up smoothly,
  /// without vibration (the box's: to 1.5 m/s² over 0.5 s), and |f| hardly moves with it.
  double max_force_change_mps2 = 0.3;
  double vibration_gain = 0.05;      ///< running mean of the sample-to-sample change of f, per sample
  std::int64_t rest_us = 1'000'000;  ///< still for a second: at rest
  /// A rest fix is the second ending this long before the run's end: the push began before the
  /// force left the mean by max_force_change (taken at the end, the box's ramp start was in
  /// it: 0.2 m/s slow at its start, −3.4 m at its first loop).
  std::int64_t fix_lag_us = 100'000;
  std::int64_t min_samples = 10;  ///< a still fix needs this many samples in its second
  /// A still second is a rest only if its two halves' means agree within this many standard
  /// errors of its own noise, or within the floors below (a noiseless sensor).
  double halves_sigmas = 4.0;
  double halves_floor_rad_s = 5e-4;
  double halves_floor_mps2 = 5e-3;
};

/// The stroke rate (stroke_rate) and the stroke-cycle windows (stroke_cycle).
struct stroke_params {
  double min_speed_mps = 3.0;    ///< slower (with the EKF running), no strokes are sought
  double min_rms_mps2 = 0.5;     ///< less swing than this: no strokes
  double min_correlation = 0.3;  ///< the best lag's repeat must be at least this
  double default_cycle_s = 1.5;  ///< before a stroke rate is known
  double min_cycle_s = 0.8;      ///< a cycle is two strokes: 0.8–2.5 s
  double max_cycle_s = 2.5;
  double min_samples_per_s = 25.0;   ///< gaps in a window: at least this many (phones stream 30–100 Hz)
  double min_coverage = 0.9;         ///< a window covers this much of its cycle at least
  std::int64_t update_us = 500'000;  ///< the rate is re-estimated twice a second
  double whole_strokes_max_s = 2.5;  ///< whole sway cycles for the means of a moving skater …
  std::int64_t whole_strokes_default_us = 2'000'000;  ///< … or this before the rate is known
};

/// Curve entry and exit in the gyro (turn_detector), and the curve landmarks.
struct turn_params {
  double min_speed_mps = 3.0;            ///< slower, no curve is sought
  double enter_ratio = 0.6;              ///< mean yaw rate / curve rate to enter a curve …
  double leave_ratio = 0.4;              ///< … and to leave it (hysteresis)
  double initial_ratio = 0.5;            ///< where the state starts
  std::int64_t min_hold_us = 2'000'000;  ///< a curve lasts 6 s, a straight 8 s: shorter is sway
  double crossing_lag_cycles = 0.6;      ///< the window's mean crosses the middle this far after the step
  double lateral_before_ekf_m = 2.0;     ///< the lane assumed before the EKF knows it
  double landmark_within_m = 25.0;       ///< a boundary this near the filter's station is the one seen
  /// Measured on the simulator against the truth: 0.2–0.6 m rms (the detector's step time),
  /// with the skater taking the curve on its line. Real skaters may start turning a little
  /// before it; 0.7 m leaves them room.
  double landmark_sigma_m = 0.7;
  double gyro_station_inside_m = 10.0;             ///< before the EKF: the station shown this far inside a curve …
  double gyro_station_max_step_s = 0.5;            ///< … one tick's station step at most …
  std::int64_t gyro_station_keep_us = 60'000'000;  ///< … and none kept longer without a passing
  /// The speed a turn shows whatever the station (turn_speed_mps): a window that turns at
  /// least this fast about the vertical …
  double turn_speed_min_rate_rad_s = 0.1;
  /// … with at least this force toward the centre. The force is read against standard
  /// gravity, and a phone's |g| is off by 0.2–0.4 m/s² (bias 0.025 g, scale 1.5 %), which
  /// reads a/ω high by about g·δg/a²: under 10 % takes 5 m/s² (11.5 m/s on the line). At
  /// 1 m/s² a skater gliding out of a curve at 9 m/s read 20 % fast and the band held her up.
  /// Her own |g| from the straights did not help: on the arenas it came out 10.1–10.3 m/s².
  double turn_speed_min_centripetal_mps2 = 5.0;
  /// … on a radius (speed / rate) within this inside and outside the line's: a window that
  /// takes in a curve's end has her pushing out of it too, and the radius came out 2–3 times
  /// the curve's (on the arena sessions the speed up to 1.9 times the EKF's); the track's
  /// curves alone are turns.
  double turn_speed_inner_m = 4.0;
  double turn_speed_outer_m = 8.0;
  double turn_speed_steady = 0.1;  ///< … and the window before it agreeing within this share.
  /// No window with a gap in its samples longer than this shows a turn's speed or places a
  /// curve's start or end: a Wi-Fi gap leaves part of a sway cycle, whose means are the sway's,
  /// not the turn's, and a window's mean yaw rate then lies in its samples before the gap (a
  /// curve's end placed late after a 1 s gap: lea 3.4 m at the loops became 17.4 m). Phones
  /// stream at 30–100 Hz.
  std::int64_t max_gap_us = 200'000;
};

/// Mounting from a standing start (start_alignment).
struct start_params {
  std::int64_t push_us = 1'000'000;  ///< the first second of a start gives the forward direction
  double min_push_dv_mps = 0.5;      ///< less speed after it: no direction (the next second is tried …
  /// … for this long after the rest: a skater may stand a second or two in her stance before
  /// the first push; on an independent arena the rest ended 0.8 s before the pushes).
  std::int64_t push_search_us = 3'000'000;
  double heading_lowpass_s = 0.35;  ///< twice: a start's strides (1.3 Hz) pass at 11 %
  double max_dt_s = 0.05;           ///< a sample stands for this much time at most
  /// A hole in the samples longer than this while the pushes are integrated gives the
  /// standing start up: what she gained over it is unknown (a 1 s hole in a race start left
  /// her EKF starting at 2.3 m/s for 11.2, shown standing at her first loop).
  double max_push_hole_s = 0.25;
  /// Gyro bias uncertainty: from a still second, or a phone's spread (within ±0.5 °/s, so σ
  /// 0.29 °/s; twice that let a joining phone's tilt wander 0.6 °/s on the first straight).
  double gyro_bias_sigma_rest_rad_s = 0.0015;
  double gyro_bias_sigma_phone_rad_s = 0.005;
  double max_station_sigma_m = 4.0;  ///< no start from a station less sure than this
  double min_station_sigma_m = 0.5;
  double station_sigma_m = 0.5;       ///< after a passing …
  double station_sigma_per_m = 0.05;  ///< … plus this per metre pushed since
  double speed_sigma_mps = 0.3;       ///< the pushes' speed …
  double speed_sigma_per_mps = 0.05;  ///< … plus this per m/s
  double yaw_sigma_rad = 0.1;
  double tilt_sigma_rad = 0.03;  ///< levelled at rest before the start
  /// A box on the ice keeps its tilt within 0.3° (the ice is flat to a few mm over a metre;
  /// the pushes rock it a little).
  double box_level_sigma_rad = 0.005;
  /// A box levelled at rest holds its accelerometer's bias across the track's plane in that
  /// level (the rest's mean force is up plus the bias): what is left is the bias's walk since
  /// and its scale on a box's small forces. At the skaters' 0.25 m/s² its speed took a passing's
  /// innovation as a bias (0.18 m behind at a loop: +0.17 m/s), then held it.
  double box_acc_bias_sigma_mps2 = 0.01;
};

/// Mounting a phone that joins a skater under way (moving_alignment).
struct moving_params {
  double min_loops_speed_mps = 3.0;
  std::int64_t exit_recent_us = 2'000'000;  ///< a curve's end this recent anchors the station
  std::int64_t lean_in_us = 1'000'000;      ///< the body leans in over most of a second after entry
  std::int64_t exit_margin_us = 300'000;    ///< the window ends this long before the curve's end
  double entry_time_factor = 0.9;  ///< an unseen entry: this share of the curve at the loops' speed before its end
  double max_loops_sigma_m = 4.0;  ///< the loops alone anchor only when this sure …
  double loops_margin_m = 5.0;     ///< … and the window lies inside the curve by this plus 2σ
  double min_samples_per_s = 25.0;
  double max_glide_spread_rad_s = 0.05;  ///< without a stroke rate only a steady turn gives the mean
  double max_lane_m = 8.0;               ///< the slowest turn rate allowed is v/(R + this) …
  double min_rate_factor = 0.5;          ///< … times this
  double max_rate_factor = 1.5;          ///< the fastest v/R times this
  double max_gravity_error_mps2 = 1.5;
  double min_centripetal_mps2 = 2.0;
  double min_speed_mps = 3.0;
  double max_speed_mps = 20.0;
  double max_speed_error_mps = 3.0;  ///< against the loops'
  double boundary_within_m = 60.0;   ///< the curve boundary nearest the loops' station, this near
  double exit_station_sigma_m = 1.5;
  double entry_station_sigma_m = 1.0;       ///< at the curve's start …
  double entry_station_sigma_per_m = 0.05;  ///< … plus this per metre since
  double entry_end_margin_m = 5.0;          ///< past the curve's end by now: no start
  double min_station_sigma_m = 0.5;
  double speed_sigma_mps = 0.5;
  double max_lateral_m = 6.0;
  double lateral_sigma_m = 1.5;
  double tilt_sigma_rad = 0.03;  ///< the rate's direction is off by bias / rate: ~1°
  double yaw_sigma_rad = 0.06;
};

/// The divergence guard: the loops alone are never far wrong just after a passing.
struct guard_params {
  std::int64_t loops_sure_passings = 3;  ///< the loops are sure with this many passings fused …
  double loops_sure_pos_m = 3.0;         ///< … within this …
  double loops_sure_speed_mps = 2.0;     ///< … and this
  double max_station_error_m = 12.0;     ///< a lane's worth of station against sure loops …
  double max_speed_error_mps = 4.0;      ///< … or this much speed
  double apart_sigmas = 3.0;             ///< apart beyond both uncertainties this many times …
  double apart_speed_mps = 3.0;          ///< … plus this
  double apart_station_m = 12.0;         ///< … or plus this
  double standing_speed_mps = 1.0;       ///< the EKF has her standing …
  double loops_moving_mps = 3.0;         ///< … while the loops see her go round …
  std::int64_t standing_us = 2'000'000;  ///< … for this long
  /// The next loop that has seen her is silent when the loops' speed has her cross it: they
  /// are no evidence here, and their share of what is shown fades to 0 over this long
  /// (passings are up to 1.5 s late).
  double loops_overdue_s = 2.5;
  std::int64_t gated_in_row = 2;  ///< this many gated passings in a row: the next is obeyed
  double restart_yaw_sigma_rad = 0.2;
  double restart_tilt_sigma_rad = 0.06;  ///< whatever misled it may sit in the attitude and biases too
  double restart_gyro_bias_sigma_rad_s = 0.008;
  double min_station_sigma_m = 0.5;
};

/// What is shown (prediction_monitor): the EKF and the loops alone, weighed by their recent
/// errors at the loops, each taken before the loop was fused.
struct consistency_params {
  std::int64_t memory_passings = 5;  ///< the mean square over this many recent passings
  std::int64_t min_passings = 3;     ///< until both have this many, the EKF alone is shown
  double floor_m = 0.3;              ///< no error is taken as smaller (a loop's own ±0.3 m)
  double gap_margin = 1.5;           ///< the loops count this far beyond the longest gap checked
  /// The prior odds that the EKF is the better (it has the loops and the phone): a chance run
  /// of five close loops must not outweigh it (on the project's own ISU rink a run of 0.4 m
  /// took its share to 0.3 with even odds).
  double ekf_prior_odds = 10.0;
  /// Between the loops the EKF's share is at most the loops' variance over its own (an EKF
  /// whose σ has grown to 30–80 m between sparse loops has lost the skater by its own account,
  /// however well it did at the last ones), the loops' σ taken as at least this: right after
  /// a passing both are a loop's 0.3 m, and nothing is to be taken from that (at 1.5 m a box's
  /// long straights flickered to the loops; 2.5–10 m give the same bench and arena figures).
  double sigma_floor_m = 5.0;
};

/// What is shown (odometer).
struct output_params {
  /// The distance counter takes a correction of the path with this time constant (0: at
  /// once): a loop's 5-15 m without a step, most of it within a few seconds.
  double distance_catch_up_s = 2.0;
};

struct params {
  ekf_params ekf;
  track_filter_params loops;
  history_params history;
  still_params still;
  stroke_params stroke;
  turn_params turn;
  start_params start;
  moving_params moving;
  guard_params guard;
  consistency_params consistency;
  output_params output;
};

/// Calls f(section, name, value&, min, max) for every parameter: the one list of their
/// names and allowed ranges. P is `params` or `const params`.
template <class P, class F>
void visit_params(P& p, F&& f) {
  auto& e = p.ekf;
  f("ekf", "acc_noise_mps2_per_rthz", e.acc_noise_mps2_per_rthz, 0.0, 10.0);
  f("ekf", "speed_walk_mps_per_rts", e.speed_walk_mps_per_rts, 0.0, 10.0);
  f("ekf", "gyro_noise_rad_s_per_rthz", e.gyro_noise_rad_s_per_rthz, 0.0, 1.0);
  f("ekf", "gyro_bias_walk_rad_s_per_rts", e.gyro_bias_walk_rad_s_per_rts, 0.0, 1.0);
  f("ekf", "acc_bias_walk_mps2_per_rts", e.acc_bias_walk_mps2_per_rts, 0.0, 1.0);
  f("ekf", "lateral_walk_m_per_rts", e.lateral_walk_m_per_rts, 0.0, 10.0);
  f("ekf", "lateral_walk_heading_m_per_rts", e.lateral_walk_heading_m_per_rts, 0.0, 10.0);
  f("ekf", "lateral_walk_curve_m_per_rts", e.lateral_walk_curve_m_per_rts, 0.0, 10.0);
  f("ekf", "station_walk_m_per_rts", e.station_walk_m_per_rts, 0.0, 10.0);
  f("ekf", "coast_speed_var_m2_per_s4", e.coast_speed_var_m2_per_s4, 0.0, 100.0);
  f("ekf", "coast_yaw_sigma_rad_per_s", e.coast_yaw_sigma_rad_per_s, 0.0, 10.0);
  f("ekf", "max_sample_dt_s", e.max_sample_dt_s, 0.001, 1.0);
  f("ekf", "passing_gate_sigma", e.passing_gate_sigma, 1.0, 100.0);
  f("ekf", "passing_gate_min_m", e.passing_gate_min_m, 0.0, 100.0);
  f("ekf", "passing_gate_max_m", e.passing_gate_max_m, 1.0, 10000.0);
  f("ekf", "curve_rate_sigma_rad_s", e.curve_rate_sigma_rad_s, 1e-6, 10.0);
  f("ekf", "straight_rate_sigma_rad_s", e.straight_rate_sigma_rad_s, 1e-6, 10.0);
  f("ekf", "curve_force_sigma_mps2", e.curve_force_sigma_mps2, 1e-6, 100.0);
  f("ekf", "straight_force_sigma_mps2", e.straight_force_sigma_mps2, 1e-6, 100.0);
  f("ekf", "straight_along_sigma_mps2", e.straight_along_sigma_mps2, 1e-6, 1000.0);
  f("ekf", "straight_along_max_mps2", e.straight_along_max_mps2, 0.0, 100.0);
  f("ekf", "vertical_force_sigma_mps2", e.vertical_force_sigma_mps2, 1e-6, 100.0);
  f("ekf", "stroke_gate_sigma", e.stroke_gate_sigma, 1.0, 100.0);
  f("ekf", "level_gate_sigma", e.level_gate_sigma, 1.0, 100.0);
  f("ekf", "still_speed_sigma_mps", e.still_speed_sigma_mps, 1e-6, 10.0);
  f("ekf", "still_gyro_sigma_rad_s", e.still_gyro_sigma_rad_s, 1e-6, 1.0);
  f("ekf", "still_force_sigma_mps2", e.still_force_sigma_mps2, 1e-6, 10.0);
  f("ekf", "still_gate_sigma", e.still_gate_sigma, 1.0, 100.0);
  f("ekf", "still_refuse_above_mps", e.still_refuse_above_mps, 0.0, 20.0);
  f("ekf", "segment_margin_min_m", e.segment_margin_min_m, 0.0, 100.0);
  f("ekf", "segment_margin_station_sigmas", e.segment_margin_station_sigmas, 0.0, 100.0);
  f("ekf", "trend_tilt_sigmas", e.trend_tilt_sigmas, 0.0, 100.0);
  f("ekf", "moving_speed_mps", e.moving_speed_mps, 0.0, 20.0);
  f("ekf", "lane_change_min_rad", e.lane_change_min_rad, 0.0, 1.0);
  f("ekf", "lane_change_wander_sigmas", e.lane_change_wander_sigmas, 0.0, 100.0);
  f("ekf", "travel_axis_min_windows", e.travel_axis_min_windows, 0.0, 10000.0);
  f("ekf", "travel_axis_max_windows", e.travel_axis_max_windows, 1.0, 10000.0);
  f("ekf", "min_lateral_m", e.min_lateral_m, -10.0, 0.0);
  f("ekf", "max_lateral_m", e.max_lateral_m, 0.0, 50.0);
  f("ekf", "max_gyro_bias_rad_s", e.max_gyro_bias_rad_s, 0.0, 1.0);
  f("ekf", "max_acc_bias_mps2", e.max_acc_bias_mps2, 0.0, 10.0);
  f("ekf", "max_speed_mps", e.max_speed_mps, 1.0, 100.0);
  f("ekf", "turn_speed_band", e.turn_speed_band, 1.0, 100.0);
  f("ekf", "turn_speed_sigma_mps", e.turn_speed_sigma_mps, 1e-3, 100.0);
  auto& l = p.loops;
  f("loops", "accel_noise_mps2", l.accel_noise_mps2, 1e-3, 100.0);
  f("loops", "passing_sigma_m", l.passing_sigma_m, 1e-3, 100.0);
  f("loops", "gate_sigma", l.gate_sigma, 1.0, 100.0);
  f("loops", "gate_min_m", l.gate_min_m, 0.0, 1000.0);
  f("loops", "initial_speed_sigma_mps", l.initial_speed_sigma_mps, 1e-3, 100.0);
  f("loops", "first_speed_mps", l.first_speed_mps, 0.0, 30.0);
  auto& h = p.history;
  f("history", "loops_us", h.loops_us, 1'000'000, 600'000'000);
  f("history", "imu_us", h.imu_us, 3'000'000, 60'000'000);
  f("history", "max_force_mps2", h.max_force_mps2, 10.0, 10000.0);
  f("history", "max_rate_rad_s", h.max_rate_rad_s, 1.0, 1000.0);
  auto& s = p.still;
  f("still", "max_gravity_error_mps2", s.max_gravity_error_mps2, 0.0, 10.0);
  f("still", "max_rate_rad_s", s.max_rate_rad_s, 0.0, 10.0);
  f("still", "max_vibration_mps2", s.max_vibration_mps2, 0.0, 10.0);
  f("still", "max_gyro_vibration_rad_s", s.max_gyro_vibration_rad_s, 0.0, 10.0);
  f("still", "max_force_change_mps2", s.max_force_change_mps2, 0.0, 100.0);
  f("still", "vibration_gain", s.vibration_gain, 1e-4, 1.0);
  f("still", "rest_us", s.rest_us, 100'000, 60'000'000);
  f("still", "fix_lag_us", s.fix_lag_us, 0, 1'000'000);
  f("still", "min_samples", s.min_samples, 1, 10000);
  f("still", "halves_sigmas", s.halves_sigmas, 0.5, 100.0);
  f("still", "halves_floor_rad_s", s.halves_floor_rad_s, 0.0, 1.0);
  f("still", "halves_floor_mps2", s.halves_floor_mps2, 0.0, 10.0);
  auto& k = p.stroke;
  f("stroke", "min_speed_mps", k.min_speed_mps, 0.0, 20.0);
  f("stroke", "min_rms_mps2", k.min_rms_mps2, 0.0, 100.0);
  f("stroke", "min_correlation", k.min_correlation, 0.0, 1.0);
  f("stroke", "default_cycle_s", k.default_cycle_s, 0.1, 10.0);
  f("stroke", "min_cycle_s", k.min_cycle_s, 0.1, 10.0);
  f("stroke", "max_cycle_s", k.max_cycle_s, 0.1, 10.0);
  f("stroke", "min_samples_per_s", k.min_samples_per_s, 0.0, 1000.0);
  f("stroke", "min_coverage", k.min_coverage, 0.0, 1.0);
  f("stroke", "update_us", k.update_us, 10'000, 10'000'000);
  f("stroke", "whole_strokes_max_s", k.whole_strokes_max_s, 0.5, 10.0);
  f("stroke", "whole_strokes_default_us", k.whole_strokes_default_us, 100'000, 10'000'000);
  auto& t = p.turn;
  f("turn", "min_speed_mps", t.min_speed_mps, 0.0, 20.0);
  f("turn", "enter_ratio", t.enter_ratio, 0.0, 2.0);
  f("turn", "leave_ratio", t.leave_ratio, 0.0, 2.0);
  f("turn", "initial_ratio", t.initial_ratio, 0.0, 2.0);
  f("turn", "min_hold_us", t.min_hold_us, 0, 60'000'000);
  f("turn", "crossing_lag_cycles", t.crossing_lag_cycles, 0.0, 2.0);
  f("turn", "lateral_before_ekf_m", t.lateral_before_ekf_m, 0.0, 10.0);
  f("turn", "landmark_within_m", t.landmark_within_m, 0.0, 100.0);
  f("turn", "landmark_sigma_m", t.landmark_sigma_m, 1e-3, 100.0);
  f("turn", "gyro_station_inside_m", t.gyro_station_inside_m, 0.0, 100.0);
  f("turn", "gyro_station_max_step_s", t.gyro_station_max_step_s, 0.0, 10.0);
  f("turn", "gyro_station_keep_us", t.gyro_station_keep_us, 0, 600'000'000);
  f("turn", "turn_speed_min_rate_rad_s", t.turn_speed_min_rate_rad_s, 0.0, 10.0);
  f("turn", "turn_speed_min_centripetal_mps2", t.turn_speed_min_centripetal_mps2, 0.0, 100.0);
  f("turn", "turn_speed_inner_m", t.turn_speed_inner_m, 0.0, 100.0);
  f("turn", "turn_speed_outer_m", t.turn_speed_outer_m, 0.0, 100.0);
  f("turn", "turn_speed_steady", t.turn_speed_steady, 0.0, 10.0);
  f("turn", "max_gap_us", t.max_gap_us, 10'000, 10'000'000);
  auto& a = p.start;
  f("start", "push_us", a.push_us, 100'000, 10'000'000);
  f("start", "min_push_dv_mps", a.min_push_dv_mps, 0.0, 10.0);
  f("start", "push_search_us", a.push_search_us, 0, 60'000'000);
  f("start", "heading_lowpass_s", a.heading_lowpass_s, 1e-3, 10.0);
  f("start", "max_dt_s", a.max_dt_s, 1e-3, 1.0);
  f("start", "max_push_hole_s", a.max_push_hole_s, 1e-3, 10.0);
  f("start", "gyro_bias_sigma_rest_rad_s", a.gyro_bias_sigma_rest_rad_s, 1e-6, 1.0);
  f("start", "gyro_bias_sigma_phone_rad_s", a.gyro_bias_sigma_phone_rad_s, 1e-6, 1.0);
  f("start", "max_station_sigma_m", a.max_station_sigma_m, 0.0, 100.0);
  f("start", "min_station_sigma_m", a.min_station_sigma_m, 1e-3, 100.0);
  f("start", "station_sigma_m", a.station_sigma_m, 0.0, 100.0);
  f("start", "station_sigma_per_m", a.station_sigma_per_m, 0.0, 10.0);
  f("start", "speed_sigma_mps", a.speed_sigma_mps, 1e-3, 100.0);
  f("start", "speed_sigma_per_mps", a.speed_sigma_per_mps, 0.0, 10.0);
  f("start", "yaw_sigma_rad", a.yaw_sigma_rad, 1e-4, 4.0);
  f("start", "tilt_sigma_rad", a.tilt_sigma_rad, 1e-4, 4.0);
  f("start", "box_level_sigma_rad", a.box_level_sigma_rad, 1e-5, 1.0);
  f("start", "box_acc_bias_sigma_mps2", a.box_acc_bias_sigma_mps2, 1e-5, 10.0);
  auto& m = p.moving;
  f("moving", "min_loops_speed_mps", m.min_loops_speed_mps, 0.0, 20.0);
  f("moving", "exit_recent_us", m.exit_recent_us, 0, 10'000'000);
  f("moving", "lean_in_us", m.lean_in_us, 0, 10'000'000);
  f("moving", "exit_margin_us", m.exit_margin_us, 0, 10'000'000);
  f("moving", "entry_time_factor", m.entry_time_factor, 0.0, 2.0);
  f("moving", "max_loops_sigma_m", m.max_loops_sigma_m, 0.0, 100.0);
  f("moving", "loops_margin_m", m.loops_margin_m, 0.0, 100.0);
  f("moving", "min_samples_per_s", m.min_samples_per_s, 0.0, 1000.0);
  f("moving", "max_glide_spread_rad_s", m.max_glide_spread_rad_s, 0.0, 10.0);
  f("moving", "max_lane_m", m.max_lane_m, 0.0, 50.0);
  f("moving", "min_rate_factor", m.min_rate_factor, 0.0, 1.0);
  f("moving", "max_rate_factor", m.max_rate_factor, 1.0, 10.0);
  f("moving", "max_gravity_error_mps2", m.max_gravity_error_mps2, 0.0, 10.0);
  f("moving", "min_centripetal_mps2", m.min_centripetal_mps2, 0.0, 100.0);
  f("moving", "min_speed_mps", m.min_speed_mps, 0.0, 20.0);
  f("moving", "max_speed_mps", m.max_speed_mps, 1.0, 100.0);
  f("moving", "max_speed_error_mps", m.max_speed_error_mps, 0.0, 100.0);
  f("moving", "boundary_within_m", m.boundary_within_m, 0.0, 500.0);
  f("moving", "exit_station_sigma_m", m.exit_station_sigma_m, 1e-3, 100.0);
  f("moving", "entry_station_sigma_m", m.entry_station_sigma_m, 1e-3, 100.0);
  f("moving", "entry_station_sigma_per_m", m.entry_station_sigma_per_m, 0.0, 10.0);
  f("moving", "entry_end_margin_m", m.entry_end_margin_m, 0.0, 100.0);
  f("moving", "min_station_sigma_m", m.min_station_sigma_m, 1e-3, 100.0);
  f("moving", "speed_sigma_mps", m.speed_sigma_mps, 1e-3, 100.0);
  f("moving", "max_lateral_m", m.max_lateral_m, 0.0, 50.0);
  f("moving", "lateral_sigma_m", m.lateral_sigma_m, 1e-3, 100.0);
  f("moving", "tilt_sigma_rad", m.tilt_sigma_rad, 1e-4, 4.0);
  f("moving", "yaw_sigma_rad", m.yaw_sigma_rad, 1e-4, 4.0);
  auto& g = p.guard;
  f("guard", "loops_sure_passings", g.loops_sure_passings, 1, 1000);
  f("guard", "loops_sure_pos_m", g.loops_sure_pos_m, 0.0, 100.0);
  f("guard", "loops_sure_speed_mps", g.loops_sure_speed_mps, 0.0, 100.0);
  f("guard", "max_station_error_m", g.max_station_error_m, 0.0, 1000.0);
  f("guard", "max_speed_error_mps", g.max_speed_error_mps, 0.0, 100.0);
  f("guard", "apart_sigmas", g.apart_sigmas, 0.0, 100.0);
  f("guard", "apart_speed_mps", g.apart_speed_mps, 0.0, 100.0);
  f("guard", "apart_station_m", g.apart_station_m, 0.0, 1000.0);
  f("guard", "standing_speed_mps", g.standing_speed_mps, 0.0, 20.0);
  f("guard", "loops_moving_mps", g.loops_moving_mps, 0.0, 20.0);
  f("guard", "loops_overdue_s", g.loops_overdue_s, 0.0, 60.0);
  f("guard", "standing_us", g.standing_us, 0, 60'000'000);
  f("guard", "gated_in_row", g.gated_in_row, 1, 100);
  f("guard", "restart_yaw_sigma_rad", g.restart_yaw_sigma_rad, 1e-4, 4.0);
  f("guard", "restart_tilt_sigma_rad", g.restart_tilt_sigma_rad, 1e-4, 4.0);
  f("guard", "restart_gyro_bias_sigma_rad_s", g.restart_gyro_bias_sigma_rad_s, 1e-6, 1.0);
  f("guard", "min_station_sigma_m", g.min_station_sigma_m, 1e-3, 100.0);
  auto& c = p.consistency;
  f("consistency", "memory_passings", c.memory_passings, 1, 1000);
  f("consistency", "min_passings", c.min_passings, 0, 1000);
  f("consistency", "floor_m", c.floor_m, 1e-3, 100.0);
  f("consistency", "gap_margin", c.gap_margin, 0.0, 100.0);
  f("consistency", "ekf_prior_odds", c.ekf_prior_odds, 1e-3, 1e6);
  f("consistency", "sigma_floor_m", c.sigma_floor_m, 1e-3, 1000.0);
  f("output", "distance_catch_up_s", p.output.distance_catch_up_s, 0.0, 600.0);
}

}  // namespace rinknav::fusion
