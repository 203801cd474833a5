#include "protocol/imu.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>

#include "protocol/flat_json.hpp"
#include "protocol/time_parse.hpp"

namespace rinknav::protocol {

void device_id::assign(std::string_view s) noexcept {
  size_ = static_cast<std::uint8_t>(std::min(s.size(), capacity));
  if (size_) std::memcpy(data_.data(), s.data(), size_);  // an empty view may have a null data()
  data_[size_] = '\0';
}

namespace {

/// Every input field the ingest reads; the numbering is internal.
enum field : std::uint8_t {
  f_none = 0,
  f_acc_t,
  f_acc_x,
  f_acc_y,
  f_acc_z,
  f_gyro_t,
  f_gyro_x,
  f_gyro_y,
  f_gyro_z,
  f_motion_t,
  f_motion_rx,
  f_motion_ry,
  f_motion_rz,
  f_quat_x,
  f_quat_y,
  f_quat_z,
  f_quat_w,
  f_grav_x,
  f_grav_y,
  f_grav_z,
  f_logging_time,
  f_logging_sample,
  f_device,
  f_native_t,
  f_native_acc,
  f_native_gyro,
  f_native_wall,
  f_count
};

struct named_field {
  std::string_view lower_name;
  field id;
};

/// Sorted by name (lower case) for binary search; SensorLog spellings plus the native keys.
constexpr named_field field_table[] = {
    {"acc", f_native_acc},
    {"accelerometeraccelerationx", f_acc_x},
    {"accelerometeraccelerationy", f_acc_y},
    {"accelerometeraccelerationz", f_acc_z},
    {"accelerometertimestamp_sincereboot", f_acc_t},
    {"device", f_device},
    {"deviceid", f_device},
    {"gyro", f_native_gyro},
    {"gyrorotationx", f_gyro_x},
    {"gyrorotationy", f_gyro_y},
    {"gyrorotationz", f_gyro_z},
    {"gyrotimestamp_sincereboot", f_gyro_t},
    {"loggingsample", f_logging_sample},
    {"loggingtime", f_logging_time},
    {"logsamplenr", f_logging_sample},
    {"motiongravityx", f_grav_x},
    {"motiongravityy", f_grav_y},
    {"motiongravityz", f_grav_z},
    {"motionquaternionw", f_quat_w},
    {"motionquaternionx", f_quat_x},
    {"motionquaterniony", f_quat_y},
    {"motionquaternionz", f_quat_z},
    {"motionrotationratex", f_motion_rx},
    {"motionrotationratey", f_motion_ry},
    {"motionrotationratez", f_motion_rz},
    {"motiontimestamp_sincereboot", f_motion_t},
    {"t", f_native_t},
    {"wall_time", f_native_wall},
};

/// Field id of a key or CSV column name: unit suffix "(G)" dropped, case-insensitive.
field lookup(std::string_view name) noexcept {
  if (auto p = name.find('('); p != std::string_view::npos) name = name.substr(0, p);
  while (!name.empty() && name.back() == ' ') name.remove_suffix(1);
  while (!name.empty() && (name.front() == ' ' || name.front() == '"')) name.remove_prefix(1);
  if (name.empty() || name.size() > 48) return f_none;
  // Every name in the table begins with a letter; a CSV data line's values (numbers, times)
  // mostly do not, and every data line is first asked whether it is a header.
  if (const char c0 = static_cast<char>(name.front() | 0x20); c0 < 'a' || c0 > 'z') return f_none;
  char buf[48];
  for (std::size_t i = 0; i < name.size(); ++i) {  // ASCII only (std::tolower is a libc call per byte)
    const char c = name[i];
    buf[i] = c >= 'A' && c <= 'Z' ? static_cast<char>(c - 'A' + 'a') : c;
  }
  const std::string_view lower(buf, name.size());
  const auto* end = std::end(field_table);
  const auto* it = std::lower_bound(std::begin(field_table), end, lower,
                                    [](const named_field& f, std::string_view k) { return f.lower_name < k; });
  return (it != end && it->lower_name == lower) ? it->id : f_none;
}

/// Missing-value markers of SensorLog: empty, `null`, `-9999` (none of the fields read here
/// can be negative-only, so `-1` stays a value: an acceleration of −1 G is real).
bool is_missing(std::string_view s) noexcept {
  while (!s.empty() && s.front() == ' ') s.remove_prefix(1);
  while (!s.empty() && s.back() == ' ') s.remove_suffix(1);
  return s.empty() || s == "null" || s == "NULL" || s == "-9999" || s == "-9999.0";
}

/// Collects the fields of one record before it is turned into a sample.
struct record_fields {
  std::array<double, f_count> value{};
  std::array<bool, f_count> present{};
  std::array<double, 3> native_acc{};
  std::array<double, 3> native_gyro{};
  bool bad = false;
  std::string_view device;
  std::string_view logging_time;

  bool has(field f) const noexcept { return present[f]; }
  bool all(std::initializer_list<field> fs) const noexcept {
    for (auto f : fs)
      if (!present[f]) return false;
    return true;
  }

  void set_text(field f, std::string_view text) noexcept {
    if (f == f_none) return;
    if (f == f_device) {
      device = text;
      present[f] = !text.empty();
      return;
    }
    if (f == f_logging_time) {
      logging_time = text;
      present[f] = !is_missing(text);
      return;
    }
    if (is_missing(text)) return;
    double d;
    if (!json::to_double(text, d) || !std::isfinite(d)) {
      bad = true;
      return;
    }
    value[f] = d;
    present[f] = true;
  }

  void set_array(field f, const json::value& v) noexcept {
    if ((f != f_native_acc && f != f_native_gyro)) return;
    if (v.count != 3) {
      bad = true;
      return;
    }
    auto& dst = f == f_native_acc ? native_acc : native_gyro;
    for (int i = 0; i < 3; ++i) {
      if (!std::isfinite(v.numbers[i])) {
        bad = true;
        return;
      }
      dst[i] = v.numbers[i];
    }
    present[f] = true;
  }

  /// Turns the collected fields into a sample; the status says why not.
  errc finish(imu_sample& out, imu_format format) const noexcept {
    if (bad) return errc::bad_value;
    out = imu_sample{};
    out.format = format;
    out.device.assign(device);
    const bool native = has(f_native_acc) || has(f_native_gyro);
    if (native) {
      out.format = imu_format::native;
      if (!has(f_native_t) || value[f_native_t] < 0) return errc::missing_field;
      out.has_acc = has(f_native_acc);
      out.acc_time_s = value[f_native_t];
      out.specific_force_mps2 = native_acc;
      out.has_gyro = has(f_native_gyro);
      out.gyro_time_s = value[f_native_t];
      out.rate_rad_s = native_gyro;
      if (has(f_native_wall)) out.wall_time_us = static_cast<std::int64_t>(std::llround(value[f_native_wall] * 1e6));
    } else {
      if (all({f_acc_t, f_acc_x, f_acc_y, f_acc_z}) && value[f_acc_t] >= 0) {
        out.has_acc = true;
        out.acc_time_s = value[f_acc_t];
        // iOS reports −(specific force) in G; the estimator wants specific force in m/s².
        for (int i = 0; i < 3; ++i) out.specific_force_mps2[i] = -standard_gravity_mps2 * value[f_acc_x + i];
      }
      if (all({f_gyro_t, f_gyro_x, f_gyro_y, f_gyro_z}) && value[f_gyro_t] >= 0) {
        out.has_gyro = true;
        out.gyro_time_s = value[f_gyro_t];
        for (int i = 0; i < 3; ++i) out.rate_rad_s[i] = value[f_gyro_x + i];
      } else if (all({f_motion_t, f_motion_rx, f_motion_ry, f_motion_rz}) && value[f_motion_t] >= 0) {
        // Apple Watch files have no raw gyro: CoreMotion's (bias-corrected) rate stands in.
        out.has_gyro = true;
        out.gyro_time_s = value[f_motion_t];
        for (int i = 0; i < 3; ++i) out.rate_rad_s[i] = value[f_motion_rx + i];
      }
      if (all({f_quat_x, f_quat_y, f_quat_z, f_quat_w}))
        out.attitude_xyzw = std::array<double, 4>{value[f_quat_x], value[f_quat_y], value[f_quat_z], value[f_quat_w]};
      if (all({f_grav_x, f_grav_y, f_grav_z}))
        out.gravity_mps2 =
            std::array<double, 3>{-standard_gravity_mps2 * value[f_grav_x], -standard_gravity_mps2 * value[f_grav_y],
                                  -standard_gravity_mps2 * value[f_grav_z]};
      if (has(f_logging_time)) {
        if (auto us = parse_datetime_us(logging_time)) out.wall_time_us = *us;
      }
    }
    if (has(f_logging_sample)) out.sample_number = static_cast<std::int64_t>(value[f_logging_sample]);
    if (!out.has_acc && !out.has_gyro) return errc::missing_field;
    return errc::ok;
  }
};

/// SensorLog CSV layouts seen in real files, used when a stream's header was missed.
/// iPhone (SensorLog v5, 82 columns) and Apple Watch (58 columns); see research/imu-formats.md §1.2.
constexpr std::string_view known_layouts[] = {
    "loggingTime(txt),loggingSample(N),locationTimestamp_since1970(s),locationLatitude(WGS84),"
    "locationLongitude(WGS84),locationAltitude(m),locationSpeed(m/s),locationSpeedAccuracy(m/s),"
    "locationCourse(°),locationCourseAccuracy(°),locationVerticalAccuracy(m),locationHorizontalAccuracy(m),"
    "locationFloor(Z),locationHeadingTimestamp_since1970(s),locationHeadingX(µT),locationHeadingY(µT),"
    "locationHeadingZ(µT),locationTrueHeading(°),locationMagneticHeading(°),locationHeadingAccuracy(°),"
    "accelerometerTimestamp_sinceReboot(s),accelerometerAccelerationX(G),accelerometerAccelerationY(G),"
    "accelerometerAccelerationZ(G),gyroTimestamp_sinceReboot(s),gyroRotationX(rad/s),gyroRotationY(rad/s),"
    "gyroRotationZ(rad/s),magnetometerTimestamp_sinceReboot(s),magnetometerX(µT),magnetometerY(µT),"
    "magnetometerZ(µT),motionTimestamp_sinceReboot(s),motionYaw(rad),motionRoll(rad),motionPitch(rad),"
    "motionRotationRateX(rad/s),motionRotationRateY(rad/s),motionRotationRateZ(rad/s),"
    "motionUserAccelerationX(G),motionUserAccelerationY(G),motionUserAccelerationZ(G),"
    "motionAttitudeReferenceFrame(txt),motionQuaternionX(R),motionQuaternionY(R),motionQuaternionZ(R),"
    "motionQuaternionW(R),motionGravityX(G),motionGravityY(G),motionGravityZ(G),motionMagneticFieldX(µT),"
    "motionMagneticFieldY(µT),motionMagneticFieldZ(µT),motionHeading(°),"
    "motionMagneticFieldCalibrationAccuracy(Z),activityTimestamp_sinceReboot(s),activity(txt),"
    "activityActivityConfidence(Z),activityActivityStartDate(txt),pedometerStartDate(txt),"
    "pedometerNumberofSteps(N),pedometerAverageActivePace(s/m),pedometerCurrentPace(s/m),"
    "pedometerCurrentCadence(steps/s),pedometerDistance(m),pedometerFloorAscended(N),"
    "pedometerFloorDescended(N),pedometerEndDate(txt),altimeterTimestamp_sinceReboot(s),altimeterReset(bool),"
    "altimeterRelativeAltitude(m),altimeterPressure(kPa),IP_Timestamp_since1970(s),IP_en0(txt),"
    "IP_pdp_ip0(txt),deviceID(txt),deviceOrientationTimeStamp_since1970(s),deviceOrientation(Z),"
    "batteryTimeStamp_since1970(s),batteryState(R),batteryLevel(Z),label(N)",
    "loggingTime(txt),locationTimestamp_since1970(s),locationLatitude(WGS84),locationLongitude(WGS84),"
    "locationAltitude(m),locationSpeed(m/s),locationSpeedAccuracy(m/s),locationCourse(°),"
    "locationCourseAccuracy(°),locationVerticalAccuracy(m),locationHorizontalAccuracy(m),locationFloor(Z),"
    "accelerometerTimestamp_sinceReboot(s),accelerometerAccelerationX(G),accelerometerAccelerationY(G),"
    "accelerometerAccelerationZ(G),motionTimestamp_sinceReboot(s),motionYaw(rad),motionRoll(rad),"
    "motionPitch(rad),motionRotationRateX(rad/s),motionRotationRateY(rad/s),motionRotationRateZ(rad/s),"
    "motionUserAccelerationX(G),motionUserAccelerationY(G),motionUserAccelerationZ(G),"
    "motionAttitudeReferenceFrame(txt),motionQuaternionX(R),motionQuaternionY(R),motionQuaternionZ(R),"
    "motionQuaternionW(R),motionGravityX(G),motionGravityY(G),motionGravityZ(G),motionMagneticFieldX(µT),"
    "motionMagneticFieldY(µT),motionMagneticFieldZ(µT),motionHeading(°),"
    "motionMagneticFieldCalibrationAccuracy(Z),activityTimestamp_sinceReboot(s),activity(txt),"
    "activityActivityConfidence(Z),activityActivityStartDate(txt),pedometerStartDate(txt),"
    "pedometerNumberofSteps(N),pedometerAverageActivePace(s/m),pedometerCurrentPace(s/m),"
    "pedometerCurrentCadence(steps/s),pedometerDistance(m),pedometerFloorAscended(N),"
    "pedometerFloorDescended(N),pedometerEndDate(txt),altimeterTimestamp_sinceReboot(s),altimeterReset(bool),"
    "altimeterRelativeAltitude(m),altimeterPressure(kPa),batteryState(N),batteryLevel(R)",
};

std::size_t count_columns(std::string_view line) noexcept {
  return static_cast<std::size_t>(std::count(line.begin(), line.end(), ',')) + 1;
}

/// Calls f(index, field_text) for each comma-separated field.
template <typename F>
void for_each_column(std::string_view line, F&& f) {
  std::size_t col = 0;
  for (;;) {
    const auto comma = line.find(',');
    std::string_view item = line.substr(0, comma);
    if (item.size() >= 2 && item.front() == '"' && item.back() == '"') item = item.substr(1, item.size() - 2);
    f(col++, item);
    if (comma == std::string_view::npos) break;
    line.remove_prefix(comma + 1);
  }
}

}  // namespace

std::size_t parse_imu_json(std::string_view text, imu_sample& out, errc& status) noexcept {
  record_fields fields;
  std::size_t consumed = 0;
  status = json::scan_object(text, consumed, [&](std::string_view key, const json::value& v) {
    const field f = lookup(key);
    if (f == f_none) return;
    switch (v.type) {
      case json::kind::string:
      case json::kind::number: fields.set_text(f, v.text); break;
      case json::kind::number_array: fields.set_array(f, v); break;
      case json::kind::null: break;
      default:
        if (f == f_native_acc || f == f_native_gyro) fields.bad = true;
        break;
    }
  });
  if (status == errc::ok) status = fields.finish(out, imu_format::sensorlog_json);
  return consumed;
}

bool is_sensorlog_csv_header(std::string_view line) noexcept {
  int known = 0;
  for_each_column(line, [&](std::size_t, std::string_view item) {
    const field f = lookup(item);
    if (f != f_none && f < f_native_t) ++known;
  });
  return known >= 2;
}

bool sensorlog_csv_parser::install_header(std::string_view line) noexcept {
  try {
    columns_.assign(count_columns(line), f_none);
  } catch (...) {
    return false;
  }
  for_each_column(line, [&](std::size_t i, std::string_view item) {
    const field f = lookup(item);
    columns_[i] = (f < f_native_t) ? f : f_none;  // native keys are not CSV columns
  });
  return true;
}

errc sensorlog_csv_parser::parse_line(std::string_view line, imu_sample& out) noexcept {
  while (!line.empty() && (line.back() == '\r' || line.back() == ' ')) line.remove_suffix(1);
  if (line.empty()) return errc::need_more;
  if (is_sensorlog_csv_header(line)) {
    guessed_ = false;
    return install_header(line) ? errc::need_more : errc::bad_csv;
  }
  const std::size_t n = count_columns(line);
  if (columns_.empty()) {
    for (auto layout : known_layouts) {
      if (count_columns(layout) == n) {
        install_header(layout);
        guessed_ = true;
        break;
      }
    }
    if (columns_.empty()) return errc::no_header;
  }
  if (n != columns_.size()) return errc::bad_csv;
  record_fields fields;
  for_each_column(
      line, [&](std::size_t i, std::string_view item) { fields.set_text(static_cast<field>(columns_[i]), item); });
  return fields.finish(out, imu_format::sensorlog_csv);
}

std::size_t sensorlog_csv_parser::parse(std::string_view text, imu_sample& out, errc& status) noexcept {
  std::size_t start = 0;
  while (start < text.size() && (text[start] == '\n' || text[start] == '\r')) ++start;
  if (start == text.size()) {
    status = errc::need_more;
    return text.size();
  }
  auto nl = text.find('\n', start);
  const std::size_t end = nl == std::string_view::npos ? text.size() : nl;
  status = parse_line(text.substr(start, end - start), out);
  return nl == std::string_view::npos ? text.size() : nl + 1;
}

bool imu_dedup::accept(imu_sample& s) noexcept {
  if (s.has_acc) {
    if (last_acc_time_s_ && *last_acc_time_s_ == s.acc_time_s)
      s.has_acc = false;
    else
      last_acc_time_s_ = s.acc_time_s;
  }
  if (s.has_gyro) {
    if (last_gyro_time_s_ && *last_gyro_time_s_ == s.gyro_time_s)
      s.has_gyro = false;
    else
      last_gyro_time_s_ = s.gyro_time_s;
  }
  return s.has_acc || s.has_gyro;
}

datagram_kind classify_datagram(std::string_view text) noexcept {
  std::size_t i = 0;
  while (i < text.size() && std::isspace(static_cast<unsigned char>(text[i]))) ++i;
  if (i == text.size()) return datagram_kind::unknown;
  if (text[i] == '{' || text[i] == '[') return datagram_kind::json;
  if (text.find(',') != std::string_view::npos) return datagram_kind::csv;
  return datagram_kind::unknown;
}

}  // namespace rinknav::protocol
