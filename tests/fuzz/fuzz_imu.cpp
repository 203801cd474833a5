// libFuzzer target: SensorLog JSON/CSV and native IMU parsing of arbitrary datagrams.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "protocol/imu.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace rinknav::protocol;
  std::string_view text(reinterpret_cast<const char*>(data), size);
  std::string_view rest = text;
  while (!rest.empty()) {
    imu_sample s;
    errc st;
    auto n = parse_imu_json(rest, s, st);
    rest.remove_prefix(n > 0 ? n : 1);
  }
  sensorlog_csv_parser csv;
  rest = text;
  while (!rest.empty()) {
    imu_sample s;
    errc st;
    rest.remove_prefix(csv.parse(rest, s, st));
  }
  return 0;
}
