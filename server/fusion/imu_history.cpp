#include "server/fusion/imu_history.hpp"

#include <algorithm>

namespace rinknav::fusion {

std::uint64_t imu_history::push(std::int64_t t_us, const Eigen::Vector3d& f, const Eigen::Vector3d& w) {
  const std::uint64_t seq = end_seq();
  if (count_ == ring_.size()) {  // full: twice the slots, each sample moved to its new one
    std::vector<imu_entry> bigger(std::max<std::size_t>(256, 2 * ring_.size()));
    const std::size_t bigger_mask = bigger.size() - 1;
    for (std::uint64_t s = first_seq_; s < seq; ++s) bigger[static_cast<std::size_t>(s) & bigger_mask] = at(s);
    ring_ = std::move(bigger);
    mask_ = bigger_mask;
  }
  at(seq) = imu_entry{t_us, f, w};
  ++count_;
  // By time, and by count should anything before it let samples through denser than 1 kHz.
  const std::size_t max_entries = static_cast<std::size_t>(span_us_ / 1000) + 64;
  while (count_ > 1 && (oldest().t_us < t_us - span_us_ || count_ > max_entries)) {
    ++first_seq_;
    --count_;
  }
  return seq;
}

}  // namespace rinknav::fusion
