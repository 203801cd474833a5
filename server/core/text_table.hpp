#pragma once
/// Strings to values for a set built once and looked up by every datagram (the skaters'
/// device ids): one array probed linearly from the key's hash, at most half full, each slot
/// holding its key's hash. An unordered_map there touched a node a key (each datagram is
/// another skater's, so a cache miss), and for a key not first in its bucket rehashed the
/// next node's key (libstdc++ keeps no hash for a custom hasher): 3–4 % of the daemon at
/// 500 phones.
#include <cstddef>
#include <functional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace rinknav::core {

template <class T>
class text_table {
 public:
  /// Sets the key's value (replacing one it had).
  void assign(std::string_view key, T value) {
    if (2 * (count_ + 1) > slots_.size()) grow();
    const std::size_t h = hash(key);
    slot& s = slots_[probe(slots_, key, h)];
    if (!s.used) {
      s.used = true;
      s.hash = h;
      s.key = std::string(key);
      ++count_;
    }
    s.value = std::move(value);
  }
  /// The key's value, or null.
  const T* find(std::string_view key) const noexcept {
    if (slots_.empty()) return nullptr;
    const slot& s = slots_[probe(slots_, key, hash(key))];
    return s.used ? &s.value : nullptr;
  }
  std::size_t size() const noexcept { return count_; }

 private:
  struct slot {
    bool used = false;
    std::size_t hash = 0;
    std::string key;
    T value{};
  };
  static std::size_t hash(std::string_view key) noexcept { return std::hash<std::string_view>{}(key); }
  /// The key's slot, or the free one where it would go (there is always one: at most half full).
  static std::size_t probe(const std::vector<slot>& slots, std::string_view key, std::size_t h) noexcept {
    const std::size_t mask = slots.size() - 1;
    for (std::size_t i = h & mask;; i = (i + 1) & mask) {
      const slot& s = slots[i];
      if (!s.used || (s.hash == h && s.key == key)) return i;
    }
  }
  void grow() {
    std::vector<slot> old = std::move(slots_);
    slots_.assign(old.empty() ? 16 : 2 * old.size(), slot{});
    for (slot& s : old)
      if (s.used) slots_[probe(slots_, s.key, s.hash)] = std::move(s);
  }

  std::vector<slot> slots_;  ///< a power of two
  std::size_t count_ = 0;
};

}  // namespace rinknav::core
