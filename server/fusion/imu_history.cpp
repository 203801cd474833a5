#include "server/fusion/imu_history.hpp"

namespace rinknav::fusion {

std::uint64_t imu_history::push(std::int64_t t_us, const Eigen::Vector3d& f, const Eigen::Vector3d& w) {
  const std::uint64_t seq = end_seq();
  // By time, and by count should anything before it let samples through denser than 1 kHz;
  // before the sample goes in, so that a ring sized for the span is not grown by the one
  // sample about to leave it (it grew every 100 Hz phone's to twice, 0.25 MB a skater).
  const std::size_t max_entries = static_cast<std::size_t>(span_us_ / 1000) + 64;
  while (!samples_.empty() && (times_us_.front() < t_us - span_us_ || samples_.size() >= max_entries)) {
    samples_.pop_front();
    times_us_.pop_front();
    ++first_seq_;
  }
  samples_.emplace_back(t_us, f, w);
  times_us_.emplace_back(t_us);
  return seq;
}

}  // namespace rinknav::fusion
