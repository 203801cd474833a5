#pragma once
/// rinknav-bench holdout: withhold a loop, see how well the rest predict it (see holdout.cpp).

#include <cstddef>
#include <optional>
#include <string>
#include <vector>

#include "config/config.hpp"
#include "server/core/recorder.hpp"

namespace rinknav::bench {

/// A recording and the config it is replayed with.
struct holdout_session {
  config::config cfg;
  std::vector<core::recorded_event> events;
  std::size_t bad_lines = 0;  ///< lines of the recording that could not be read (skipped)
};
/// Reads both; nullopt with `error` set (one line) if either cannot be read.
std::optional<holdout_session> load_holdout_session(const std::string& session, const std::string& config_path,
                                                    std::string& error);

/// A skater's along-track RMSE at the withheld loops (each live loop withheld in turn).
struct holdout_rmse {
  std::string skater;
  double rmse_m;
};
/// The figure for every skater with a phone scored at a withheld passing, in the config's
/// order (rinknav-bench sensitivity --holdout: the parameters judged on recordings we did not
/// generate).
std::vector<holdout_rmse> holdout_of_phones(const config::config& cfg, const std::vector<core::recorded_event>& events);

/// argv as rinknav-bench's (argv[1] is "holdout"); returns the exit code.
int holdout(int argc, char** argv);

}  // namespace rinknav::bench
