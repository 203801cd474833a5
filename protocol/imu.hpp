#pragma once
/// Phone IMU input: SensorLog (JSON and CSV, iOS units and signs) and the rinknav native
/// format, normalised to one `imu_sample` (research/imu-formats.md; native format: README.md).
#include <array>
#include <cstdint>
#include <optional>
#include <string_view>
#include <vector>

#include "protocol/errc.hpp"
#include "protocol/units.hpp"

namespace rinknav::protocol {

using rinknav::standard_gravity_mps2;

/// A short identifier held inline (no heap per datagram). Longer ids are truncated.
class device_id {
 public:
  static constexpr std::size_t capacity = 63;
  device_id() = default;
  explicit device_id(std::string_view s) noexcept { assign(s); }
  void assign(std::string_view s) noexcept;
  std::string_view view() const noexcept { return {data_.data(), size_}; }
  bool empty() const noexcept { return size_ == 0; }
  friend bool operator==(const device_id& a, const device_id& b) noexcept { return a.view() == b.view(); }

 private:
  std::array<char, capacity + 1> data_{};
  std::uint8_t size_ = 0;
};

enum class imu_format : std::uint8_t { sensorlog_json, sensorlog_csv, native };

/// One IMU record, normalised. Sparse sources fill only the sensors that updated.
struct imu_sample {
  device_id device;  ///< SensorLog deviceID / native "device"; empty if absent
  imu_format format = imu_format::sensorlog_json;
  bool has_acc = false;
  double acc_time_s = 0;                        ///< sensor clock (phone monotonic, s since boot)
  std::array<double, 3> specific_force_mps2{};  ///< device frame; at rest screen up z ≈ +9.81
  bool has_gyro = false;
  double gyro_time_s = 0;                              ///< sensor clock of the rate sample
  std::array<double, 3> rate_rad_s{};                  ///< device frame, right-handed, iOS sign
  std::optional<std::int64_t> wall_time_us;            ///< loggingTime / native wall time, UTC µs
  std::optional<std::int64_t> sample_number;           ///< loggingSample / logSampleNr
  std::optional<std::array<double, 4>> attitude_xyzw;  ///< CoreMotion quaternion, if sent
  std::optional<std::array<double, 3>> gravity_mps2;   ///< CoreMotion gravity as specific force
  /// The sample's own time: the accelerometer's if present, else the gyro's.
  double sensor_time_s() const noexcept { return has_acc ? acc_time_s : gyro_time_s; }
};

/// Parses one JSON record (SensorLog, keys sparse, values strings or numbers; or the native
/// format) from the front of `text`. Returns bytes consumed; `status` is ok, need_more (only
/// blanks left), bad_json, missing_field (no complete accelerometer or gyro reading) or
/// bad_value. Loop over a datagram to read several newline-separated/concatenated records.
std::size_t parse_imu_json(std::string_view text, imu_sample& out, errc& status) noexcept;

/// SensorLog CSV: columns by header name (unit suffix dropped, case-insensitive), so it
/// needs the header first; holds the column map per stream (one per UDP source).
class sensorlog_csv_parser {
 public:
  /// Parses one line (without the newline). A header line returns errc::need_more and
  /// installs its columns. Without a header a line of a known column count (SensorLog's
  /// iPhone and Apple Watch layouts) is read by that layout and `layout_guessed()` is set;
  /// otherwise errc::no_header.
  errc parse_line(std::string_view line, imu_sample& out) noexcept;
  /// Splits a datagram into lines and parses the first one; returns bytes consumed.
  std::size_t parse(std::string_view text, imu_sample& out, errc& status) noexcept;
  bool has_header() const noexcept { return !columns_.empty(); }
  bool layout_guessed() const noexcept { return guessed_; }

 private:
  bool install_header(std::string_view line) noexcept;
  std::vector<std::uint8_t> columns_;  ///< field id per column (0 = ignored)
  bool guessed_ = false;
};

/// True if the line looks like a SensorLog CSV header (it names a known IMU column).
bool is_sensorlog_csv_header(std::string_view line) noexcept;

/// Drops repeated per-sensor timestamps (SensorLog repeats gyro/motion samples between
/// updates). Keep one per device. Returns false when nothing new is left in the sample.
class imu_dedup {
 public:
  bool accept(imu_sample& s) noexcept;
  void reset() noexcept {
    last_acc_time_s_.reset();
    last_gyro_time_s_.reset();
  }

 private:
  std::optional<double> last_acc_time_s_;
  std::optional<double> last_gyro_time_s_;
};

/// Which input a datagram is: decided on its first non-blank byte and, for text, its words.
enum class datagram_kind : std::uint8_t { json, csv, unknown };
datagram_kind classify_datagram(std::string_view text) noexcept;

}  // namespace rinknav::protocol
