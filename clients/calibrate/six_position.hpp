#pragma once
/// The study's 6-position calibration (eq. 2.1–2.4 for the accelerometer: per axis
/// offset = (a₊ + a₋)/2 and scale = 2g/(a₊ − a₋) from the readings with that axis up and
/// down; eq. 2.7–2.8 for the gyro: the mean rate at rest), from SensorLog recordings of a
/// phone lying still. No I/O: text in, calibration out (rinknav-calibrate and the benchmark's
/// calibrated phones share it).
#include <array>
#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "config/config.hpp"
#include "server/fusion/params.hpp"

namespace rinknav::calibrate {

struct reading {
  double t_s = 0;
  std::array<double, 3> f_mps2{}, w_rad_s{};  ///< specific force and rate, device frame
};

/// The complete IMU samples of a SensorLog recording (CSV with its header, or JSON lines);
/// `skipped` counts the lines that are not one.
std::vector<reading> read_sensorlog(std::string_view text, std::size_t& skipped);

struct still_phase {
  std::array<double, 3> f_mps2{}, w_rad_s{};  ///< means over the phase's middle
  double seconds = 0;
  std::size_t first = 0, middle_first = 0, middle_last = 0;                  ///< sample indices: its start, its middle
  std::size_t n() const noexcept { return middle_last - middle_first + 1; }  ///< samples in the means
};

/// Runs of samples whose force and rate stay within a small band of the run's start (a phone
/// lying on a table), at least 2 s long.
std::vector<still_phase> still_phases(const std::vector<reading>& samples);

/// The highest the daemon's still detector's vibrations (the running means of the
/// sample-to-sample change of f and of w) reach over a still phase's middle, run from the
/// phase's start: a phone whose own noise comes near `still.max_vibration_mps2` or
/// `still.max_gyro_vibration_rad_s` lying on a table has its rests unseen at the rink (no
/// standing start), and the detector has no other way to tell.
struct rest_vibration {
  double force_mps2 = 0;
  double rate_rad_s = 0;
};
rest_vibration rest_vibration_of(const std::vector<reading>& samples, const still_phase& phase,
                                 const fusion::still_params& p);

/// The calibration from the still phases with each axis up and down (the longest of each);
/// nullopt and `error` naming the positions not found.
std::optional<config::imu_calibration> six_position(const std::vector<still_phase>& phases, std::string& error);

}  // namespace rinknav::calibrate
