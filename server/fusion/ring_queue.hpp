#pragma once
/// A first-in first-out queue in one array (PX4's RingBuffer, grown instead of sized once):
/// element i from the front in slot (head + i) mod the slots. The estimator keeps seconds of samples
/// and snapshots per skater and walks them at every sample; a std::deque allocates a block per
/// element once they pass 512 bytes (a snapshot of the EKF does) and pays its index arithmetic
/// on every walk. Grown by doubling, never shrunk: sized for what it is to hold, a skater's
/// history is never grown at a phone's rate. A popped element lives on until its slot is
/// reused (the elements here hold no resources).
#include <algorithm>
#include <cstddef>
#include <optional>
#include <type_traits>
#include <utility>
#include <vector>

namespace rinknav::fusion {

template <class T>
class ring_queue {
 public:
  /// The slots taken at the first push: what the queue is expected to hold, so that it is not
  /// grown through every size on the way (each growth leaves the smaller array behind in the
  /// heap, 0.2 MB a skater) nor rounded up to a power of two (2 KB a snapshot).
  explicit ring_queue(std::size_t first_capacity = 16) : first_capacity_(std::max<std::size_t>(first_capacity, 1)) {}

  bool empty() const noexcept { return count_ == 0; }
  std::size_t size() const noexcept { return count_; }
  /// The slots taken (the first capacity until the first push).
  std::size_t capacity() const noexcept { return slots_.empty() ? first_capacity_ : slots_.size(); }
  /// Element i from the front (i < size()); valid until the next push_back.
  T& operator[](std::size_t i) noexcept { return value(slots_[slot(i)]); }
  const T& operator[](std::size_t i) const noexcept { return value(slots_[slot(i)]); }
  T& front() noexcept { return (*this)[0]; }
  const T& front() const noexcept { return (*this)[0]; }
  T& back() noexcept { return (*this)[count_ - 1]; }
  const T& back() const noexcept { return (*this)[count_ - 1]; }

  /// Constructed in its slot (an EKF snapshot is 2 KB: copied once, not twice).
  template <class... Args>
  T& emplace_back(Args&&... args) {
    if (count_ == slots_.size()) grow();
    slot_type& added = slots_[slot(count_)];
    if constexpr (plain) {
      added = T(std::forward<Args>(args)...);
    } else {
      added.emplace(std::forward<Args>(args)...);
    }
    ++count_;
    return value(added);
  }
  void pop_front() noexcept {
    head_ = slot(1);
    --count_;
  }
  /// Keeps the first n (n ≤ size()).
  void truncate(std::size_t n) noexcept { count_ = n; }
  void clear() noexcept { head_ = count_ = 0; }

 private:
  void grow() {
    // Twice the slots, each element moved to its new one (from the front, so the head is 0).
    std::vector<slot_type> bigger(slots_.empty() ? first_capacity_ : 2 * slots_.size());
    for (std::size_t i = 0; i < count_; ++i) bigger[i] = std::move(slots_[slot(i)]);
    slots_ = std::move(bigger);
    head_ = 0;
  }

  /// Element i's slot (head < slots and i ≤ size ≤ slots, so one subtraction wraps it).
  std::size_t slot(std::size_t i) const noexcept {
    const std::size_t k = head_ + i;
    return k < slots_.size() ? k : k - slots_.size();
  }

  /// A slot holds a T itself when T is a plain value (eight sample times a cache line, not
  /// four), else an optional one (the EKF's snapshots have no default).
  static constexpr bool plain = std::is_trivially_default_constructible_v<T>;
  using slot_type = std::conditional_t<plain, T, std::optional<T>>;
  static T& value(slot_type& s) noexcept {
    if constexpr (plain) {
      return s;
    } else {
      return *s;
    }
  }
  static const T& value(const slot_type& s) noexcept {
    if constexpr (plain) {
      return s;
    } else {
      return *s;
    }
  }

  std::size_t first_capacity_;
  std::vector<slot_type> slots_;
  std::size_t head_ = 0;
  std::size_t count_ = 0;
};

}  // namespace rinknav::fusion
