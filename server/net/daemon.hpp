#pragma once
/// rinknavd's network shell around the hub: UDP ingest, decoder clients (dial + backoff),
/// the bridge server, the 100 ms tick, signals. All on one io_context thread.
#include <memory>
#include <string>

#include "config/config.hpp"

namespace rinknav::net {

struct daemon_options {
  std::string www_dir;
  std::string port_file;    ///< if set, the bound ports are written there as JSON (tests)
  std::string config_text;  ///< config::for_recording of the config file: first in every session file
};

/// Runs until SIGINT/SIGTERM; returns the process exit code.
int run_daemon(const config::config& cfg, const daemon_options& opt);

}  // namespace rinknav::net
