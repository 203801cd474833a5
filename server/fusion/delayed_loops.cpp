#include "server/fusion/delayed_loops.hpp"

#include <algorithm>

namespace rinknav::fusion {

bool delayed_loops::insert(const passing_input& in) {
  auto pos = std::upper_bound(inputs_.begin(), inputs_.end(), in.t_us,
                              [](std::int64_t t, const passing_input& x) { return t < x.t_us; });
  const auto index = static_cast<std::size_t>(pos - inputs_.begin());
  filter_ = index == 0 ? track_filter(*track_, params_) : after_[index - 1];
  inputs_.insert(pos, in);
  after_.erase(after_.begin() + static_cast<std::ptrdiff_t>(index), after_.end());
  bool used = false;
  for (std::size_t i = index; i < inputs_.size(); ++i) {
    const auto& p = inputs_[i];
    bool ok;
    if (!filter_.initialized()) {
      filter_.init(p.t_us, p.s_m);
      ok = true;
    } else {
      ok = filter_.fuse_passing(p.t_us, p.s_m, p.sigma_m);
    }
    if (i == index) used = ok;
    after_.push_back(filter_);
  }
  // Keep every passing of the last history_us and the one before them: the state after it is
  // where a late passing within the history rewinds to (without it, passings 5-8 s apart left
  // one entry, and a late one restarted the filter from nothing).
  const std::int64_t newest = inputs_.back().t_us;
  while (inputs_.size() > 2 && inputs_[1].t_us < newest - history_us_) {
    inputs_.pop_front();
    after_.pop_front();
  }
  return used;
}

}  // namespace rinknav::fusion
