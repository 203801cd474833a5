#pragma once
/// The stroke rate: strokes swing the force once per push, so the force repeats with the
/// stroke period. Estimated twice a second of sample time from the last 2.5 s, resampled in
/// time at 50 Hz whatever rate the phone streams at. It sets the stroke-cycle windows (a
/// cycle is two strokes: the body's sway repeats every second stroke).
#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>

#include "server/fusion/imu_history.hpp"
#include "server/fusion/params.hpp"

namespace rinknav::fusion {

class stroke_rate {
 public:
  explicit stroke_rate(const stroke_params& p) : params_(p) {}

  /// After each sample; re-estimates every update_us. `ekf_speed_mps` once the EKF runs
  /// (the along-track force is then used; before, the device-frame force as a vector).
  void add_sample(std::int64_t t_us, const imu_history& h, std::optional<double> ekf_speed_mps);

  std::optional<double> rate_hz() const noexcept { return rate_hz_; }
  /// One stroke cycle (two strokes), within its bounds, or the default before a rate is known.
  double cycle_s() const noexcept;
  /// A window of whole stroke cycles (the means of a moving skater), at most whole_strokes_max_s.
  std::int64_t whole_strokes_us() const noexcept;

  /// The grid: 2.5 s at 50 Hz (within the samples kept), lags 0.34–0.84 s (1.2–2.9
  /// strokes/s), and a 1 s moving mean taken off the device-frame force.
  static constexpr std::size_t grid_n = 125, max_lag = 43;

 private:
  std::optional<double> estimate(const imu_history& h, std::optional<double> ekf_speed_mps) const;
  /// The along-track force's autocorrelation at each lag (false: no strokes in it).
  bool along_track_correlation(const std::array<const imu_entry*, grid_n>& at,
                               std::array<double, max_lag + 2>& r) const;
  /// The rate of the best peak of the autocorrelation (none under min_correlation).
  std::optional<double> best_lag_rate(const std::array<double, max_lag + 2>& r) const;

  stroke_params params_;
  std::optional<double> rate_hz_;
  std::optional<std::int64_t> updated_us_;
};

}  // namespace rinknav::fusion
