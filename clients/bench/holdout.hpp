#pragma once
/// rinknav-bench holdout: withhold a loop, see how well the rest predict it (see holdout.cpp).

namespace rinknav::bench {

/// argv as rinknav-bench's (argv[1] is "holdout"); returns the exit code.
int holdout(int argc, char** argv);

}  // namespace rinknav::bench
