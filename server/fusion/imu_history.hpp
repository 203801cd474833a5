#pragma once
/// The last seconds of one phone's samples, each with a sequence number that stays its own
/// while older samples are dropped (the EKF's snapshots name the sample they follow), and one
/// way to walk back from a sample over a time window. The samples carry what the filters made
/// of them, so that a late passing can replay them and the windows can be summed.
#include <algorithm>
#include <cstdint>
#include <optional>

#include <Eigen/Dense>

#include "server/fusion/ring_queue.hpp"
#include "server/fusion/skater_ekf.hpp"

namespace rinknav::fusion {

struct imu_entry {
  std::int64_t t_us;
  Eigen::Vector3d f, w;                  ///< calibrated, device frame (m/s², rad/s)
  Eigen::Vector3d level_accel{0, 0, 0};  ///< before the EKF: acceleration in the levelled frame
  sample_view view{};                    ///< after: the sample in the track frame of its time
  double station_m = 0;                  ///< EKF station after the sample (before: push distance)
  bool after_init = false;               ///< the EKF ran through this sample
  bool still_fix = false;                ///< the second up to here was still (decided on raw data)
};

class imu_history {
 public:
  /// Slots for the span at 100 Hz and 6 % more at first (a phone's rate, its clock's jitter
  /// and drift; a faster phone grows it).
  static std::size_t slots_for(std::int64_t span_us) noexcept {
    const auto at_100_hz = static_cast<std::size_t>(span_us / 10'000) + 1;
    return at_100_hz + at_100_hz / 16 + 8;
  }
  explicit imu_history(std::int64_t span_us)
      : span_us_(span_us), samples_(slots_for(span_us)), times_us_(slots_for(span_us)) {}

  /// Appends a sample and drops those more than the span older than it (keeping one at
  /// least). Returns its sequence number.
  std::uint64_t push(std::int64_t t_us, const Eigen::Vector3d& f, const Eigen::Vector3d& w);

  bool empty() const noexcept { return samples_.empty(); }
  std::size_t size() const noexcept { return samples_.size(); }
  std::size_t capacity() const noexcept { return samples_.capacity(); }
  std::uint64_t first_seq() const noexcept { return first_seq_; }
  std::uint64_t end_seq() const noexcept { return first_seq_ + samples_.size(); }  ///< the next sample's
  std::uint64_t newest_seq() const noexcept { return end_seq() - 1; }
  /// A sample held (first_seq() ≤ seq < end_seq()); valid until the next push.
  imu_entry& at(std::uint64_t seq) { return samples_[static_cast<std::size_t>(seq - first_seq_)]; }
  const imu_entry& at(std::uint64_t seq) const { return samples_[static_cast<std::size_t>(seq - first_seq_)]; }
  const imu_entry& oldest() const { return at(first_seq_); }
  const imu_entry& newest() const { return at(newest_seq()); }

  /// Walking back from `seq`: the oldest sample of the unbroken run up to it whose samples
  /// all satisfy `keep` (seq + 1 when `seq` itself does not: an empty window).
  template <class Keep>
  std::uint64_t run_back(std::uint64_t seq, Keep&& keep) const {
    std::uint64_t first = seq + 1;
    while (first > first_seq_ && keep(at(first - 1))) --first;
    return first;
  }
  /// The oldest sample of the window of `span_us` up to `seq` (later than t(seq) − span).
  std::uint64_t window_back(std::uint64_t seq, std::int64_t span_us) const {
    return later_back(seq, time_us(seq) - span_us);
  }
  /// The longest step between consecutive samples from `first` to `last` (0 for one): a window
  /// with a gap in it (Wi-Fi lost the phone) holds only part of what happened over it.
  std::int64_t longest_step_us(std::uint64_t first, std::uint64_t last) const {
    std::int64_t longest = 0;
    for (std::uint64_t i = first + 1; i <= last; ++i) longest = std::max(longest, time_us(i) - time_us(i - 1));
    return longest;
  }
  /// The newest sample at or before t, looking back from `seq`; none if all are later.
  std::optional<std::uint64_t> at_or_before(std::uint64_t seq, std::int64_t t_us) const {
    const std::uint64_t first = later_back(seq, t_us);
    if (first == first_seq_) return std::nullopt;
    return first - 1;
  }

 private:
  std::int64_t time_us(std::uint64_t seq) const { return times_us_[static_cast<std::size_t>(seq - first_seq_)]; }
  /// run_back by time alone, over the times: eight samples a cache line, not one.
  std::uint64_t later_back(std::uint64_t seq, std::int64_t after_us) const {
    std::uint64_t first = seq + 1;
    while (first > first_seq_ && time_us(first - 1) > after_us) --first;
    return first;
  }

  std::int64_t span_us_;
  ring_queue<imu_entry> samples_;  ///< the windows walk it at every sample
  /// Each sample's time again, in step with the samples: the windows find their start and the
  /// push its oldest by time, and a walk over the 280-byte samples for their times missed the
  /// cache at every one (a third of the stroke cycle's means at 500 phones).
  ring_queue<std::int64_t> times_us_;
  std::uint64_t first_seq_ = 0;  ///< the oldest sample held
};

}  // namespace rinknav::fusion
