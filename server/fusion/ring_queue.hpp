#pragma once
/// A first-in first-out queue in one array (PX4's RingBuffer, grown instead of sized once):
/// element i from the front in slot (head + i) & mask. The estimator keeps seconds of samples
/// and snapshots per skater and walks them at every sample; a std::deque allocates a block per
/// element once they pass 512 bytes (a snapshot of the EKF does) and pays its index arithmetic
/// on every walk. Grown by doubling, never shrunk: a skater's history reaches its size in the
/// first seconds and keeps it. A popped element lives on until its slot is reused (the
/// elements here hold no resources).
#include <algorithm>
#include <cstddef>
#include <optional>
#include <utility>
#include <vector>

namespace rinknav::fusion {

template <class T>
class ring_queue {
 public:
  bool empty() const noexcept { return count_ == 0; }
  std::size_t size() const noexcept { return count_; }
  /// Element i from the front (i < size()); valid until the next push_back.
  T& operator[](std::size_t i) noexcept { return *slots_[(head_ + i) & mask_]; }
  const T& operator[](std::size_t i) const noexcept { return *slots_[(head_ + i) & mask_]; }
  T& front() noexcept { return (*this)[0]; }
  const T& front() const noexcept { return (*this)[0]; }
  T& back() noexcept { return (*this)[count_ - 1]; }
  const T& back() const noexcept { return (*this)[count_ - 1]; }

  /// Constructed in its slot (an EKF snapshot is 2 KB: copied once, not twice).
  template <class... Args>
  T& emplace_back(Args&&... args) {
    if (count_ == slots_.size()) grow();
    T& added = slots_[(head_ + count_) & mask_].emplace(std::forward<Args>(args)...);
    ++count_;
    return added;
  }
  void pop_front() noexcept {
    head_ = (head_ + 1) & mask_;
    --count_;
  }
  /// Keeps the first n (n ≤ size()).
  void truncate(std::size_t n) noexcept { count_ = n; }
  void clear() noexcept { head_ = count_ = 0; }

 private:
  void grow() {
    // Twice the slots, each element moved to its new one (from the front, so the head is 0).
    std::vector<std::optional<T>> bigger(std::max<std::size_t>(16, 2 * slots_.size()));
    for (std::size_t i = 0; i < count_; ++i) bigger[i] = std::move(slots_[(head_ + i) & mask_]);
    slots_ = std::move(bigger);
    mask_ = slots_.size() - 1;
    head_ = 0;
  }

  std::vector<std::optional<T>> slots_;  // optional: the EKF's snapshots have no default
  std::size_t mask_ = 0;
  std::size_t head_ = 0;
  std::size_t count_ = 0;
};

}  // namespace rinknav::fusion
