#pragma once
/// A latency histogram in Prometheus' text form (cumulative buckets, _sum, _count) plus the
/// largest value seen: fixed buckets, no allocation per observation, no clock of its own.
#include <algorithm>
#include <array>
#include <cstdint>
#include <string>

namespace rinknav::core {

class latency_histogram {
 public:
  /// Upper bounds in seconds: 50 µs to 1 s, about 2× apart (p99 of a bench run from the
  /// deltas of two scrapes lands within a factor 2).
  static constexpr std::array<double, 15> bounds_s{50e-6, 100e-6, 200e-6, 500e-6, 1e-3, 2e-3, 5e-3, 10e-3,
                                                   20e-3, 50e-3,  0.1,    0.2,    0.5,  1.0,  2.0};
  void observe(double seconds) noexcept {
    const auto it = std::lower_bound(bounds_s.begin(), bounds_s.end(), seconds);
    ++counts_[static_cast<std::size_t>(it - bounds_s.begin())];
    ++count_;
    sum_s_ += seconds;
    max_s_ = std::max(max_s_, seconds);
  }
  std::uint64_t count() const noexcept { return count_; }
  /// `name_bucket{le=…}`, `name_sum`, `name_count`, and `name_max` (a gauge: the largest yet).
  void append_text(std::string& out, const std::string& name, const std::string& help) const {
    out += "# HELP " + name + " " + help + "\n# TYPE " + name + " histogram\n";
    std::uint64_t cumulative = 0;
    for (std::size_t i = 0; i < bounds_s.size(); ++i) {
      cumulative += counts_[i];
      out += name + "_bucket{le=\"" + format(bounds_s[i]) + "\"} " + std::to_string(cumulative) + "\n";
    }
    out += name + "_bucket{le=\"+Inf\"} " + std::to_string(count_) + "\n";
    out += name + "_sum " + format(sum_s_) + "\n" + name + "_count " + std::to_string(count_) + "\n";
    out += "# HELP " + name + "_max The largest " + name + " observed since the start.\n# TYPE " + name +
           "_max gauge\n" + name + "_max " + format(max_s_) + "\n";
  }

 private:
  static std::string format(double v) {
    char b[32];
    std::snprintf(b, sizeof b, "%.6g", v);
    return b;
  }
  std::array<std::uint64_t, bounds_s.size() + 1> counts_{};  ///< the last: over the largest bound
  std::uint64_t count_ = 0;
  double sum_s_ = 0, max_s_ = 0;
};

}  // namespace rinknav::core
