#pragma once
/// The loops-only filter with its own rewind: every passing of the last history_us is kept
/// with the filter's state after it, so a late one is applied at its own time (the state
/// before it, then it and the later ones again).
#include <cstdint>
#include <deque>

#include "server/fusion/params.hpp"
#include "server/fusion/passing_input.hpp"
#include "server/fusion/track_filter.hpp"

namespace rinknav::fusion {

class delayed_loops {
 public:
  delayed_loops(const track& t, const track_filter_params& p, std::int64_t history_us)
      : track_(&t), params_(p), history_us_(history_us), filter_(t, p) {}

  /// In time order; true if the filter used it (the first passing starts the filter).
  bool insert(const passing_input& in);
  const track_filter& filter() const noexcept { return filter_; }
  bool initialized() const noexcept { return filter_.initialized(); }
  /// The passings kept, time-ordered.
  const std::deque<passing_input>& inputs() const noexcept { return inputs_; }

 private:
  const track* track_;
  track_filter_params params_;
  std::int64_t history_us_;
  track_filter filter_;
  std::deque<passing_input> inputs_;
  std::deque<track_filter> after_;  ///< the filter after each of inputs_
};

}  // namespace rinknav::fusion
