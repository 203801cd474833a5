#include "server/fusion/odometer.hpp"

#include <algorithm>

namespace rinknav::fusion {

double odometer::show(std::int64_t t_us, double speed_mps, double path_m) noexcept {
  if (!t_us_) {
    t_us_ = t_us;
    return shown_m_ = path_m;
  }
  // An estimate older than the last shown (the ticks and a phone's samples interleave): held;
  // a second or more older, a new clock: counted on from it.
  if (t_us < *t_us_ - 1'000'000) t_us_ = t_us;
  if (t_us <= *t_us_) return shown_m_;
  const double dt_s = static_cast<double>(t_us - *t_us_) * 1e-6;
  t_us_ = t_us;
  const double carried_m = shown_m_ + std::max(0.0, speed_mps) * dt_s;
  const double share = catch_up_s_ > dt_s ? dt_s / catch_up_s_ : 1.0;
  return shown_m_ = carried_m + share * (path_m - carried_m);
}

}  // namespace rinknav::fusion
