/// rinknavd: the live fusion daemon, or (--replay) the same pipeline over a recording.
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <csignal>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <optional>
#include <string>
#include <thread>

#include "config/config.hpp"
#include "server/core/hub.hpp"
#include "server/net/daemon.hpp"

namespace {

int usage(int code) {
  std::cerr
      << "usage: rinknavd --config FILE [--log-level trace|debug|info|warn|error] [--www DIR] [--port-file FILE]\n"
         "       rinknavd --config FILE --replay SESSION [--speed X]   (X = 0: as fast as possible)\n";
  return code;
}

/// Replay output: the same messages as JSON lines on stdout.
struct stdout_outputs final : rinknav::core::outputs {
  void publish(rinknav::core::message_kind, const std::string&, std::shared_ptr<const std::string> json) override {
    std::fwrite(json->data(), 1, json->size(), stdout);
    std::fputc('\n', stdout);
  }
  void send_to(const std::string&, std::vector<std::uint8_t>) override {}
};

}  // namespace

int main(int argc, char** argv) {
  // A file-size limit reached (or a full disk) is a failed write to count and report, not the
  // daemon's end.
  std::signal(SIGXFSZ, SIG_IGN);
  std::string config_path, replay, level = "info", port_file, www = RINKNAV_DASHBOARD_DIR;
  double speed = 0;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::exit(usage(2));
      }
      return argv[++i];
    };
    if (a == "--config")
      config_path = value();
    else if (a == "--replay")
      replay = value();
    else if (a == "--speed")
      speed = std::stod(value());
    else if (a == "--log-level")
      level = value();
    else if (a == "--www")
      www = value();
    else if (a == "--port-file")
      port_file = value();
    else if (a == "-h" || a == "--help")
      return usage(0);
    else
      return usage(2);
  }
  if (config_path.empty()) return usage(2);
  // Logs go to stderr: in replay, stdout carries the messages.
  auto logger = spdlog::stderr_color_mt("rinknavd");
  spdlog::set_default_logger(logger);
  spdlog::set_level(spdlog::level::from_str(level));
  std::string error;
  auto cfg = rinknav::config::load(config_path, error);
  if (!cfg) {
    std::cerr << error << "\n";
    return 2;
  }
  if (!replay.empty()) {
    stdout_outputs out;
    rinknav::core::hub h(*cfg, out, nullptr, false);
    std::size_t bad = 0;
    // Paced by the recorded times (X times as fast), or as fast as it goes.
    std::optional<std::int64_t> first_t_us;
    const auto wall_start = std::chrono::steady_clock::now();
    const bool read = rinknav::core::read_session(
        replay,
        [&](const rinknav::core::recorded_event& e) {
          if (speed > 0) {
            if (!first_t_us) first_t_us = e.t_us;
            std::this_thread::sleep_until(
                wall_start + std::chrono::microseconds(static_cast<std::int64_t>((e.t_us - *first_t_us) / speed)));
          }
          h.replay(e);
        },
        bad);
    if (!read) {
      std::cerr << "rinknavd: cannot read " << replay << "\n";
      return 1;
    }
    if (bad) spdlog::warn("{} malformed lines in {} skipped", bad, replay);
    std::fflush(stdout);
    return 0;
  }
  // The config goes into every session file, so that a review uses the rink it was recorded at.
  std::ifstream config_file(config_path, std::ios::binary);
  const std::string config_text((std::istreambuf_iterator<char>(config_file)), std::istreambuf_iterator<char>());
  return rinknav::net::run_daemon(*cfg, {www, port_file, rinknav::config::for_recording(config_text).value_or("")});
}
