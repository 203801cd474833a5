#pragma once
/// The stroke-cycle measurements: over one cycle (two strokes) the swing of the strokes
/// cancels and what is left is what the track model predicts — the means of the samples as
/// the EKF saw them in the track frame of their own time, and the window's mean speed
/// against the current one.
#include <cstdint>
#include <optional>

#include "server/fusion/imu_history.hpp"
#include "server/fusion/params.hpp"

namespace rinknav::fusion {

/// The speed terms of the window [first, last] (sequence numbers, last newest).
window_speed window_speed_terms(const imu_history& h, std::uint64_t first, std::uint64_t last);

/// The means over the cycle up to sample `seq`, or none when the window is not wholly in the
/// EKF's frame or has gaps (lost datagrams, a stall).
std::optional<stroke_means> stroke_cycle_means(const imu_history& h, std::uint64_t seq, double cycle_s,
                                               const stroke_params& p);

}  // namespace rinknav::fusion
