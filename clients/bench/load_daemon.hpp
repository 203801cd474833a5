#pragma once
#include <string>

namespace rinknav::bench {
/// `rinknav-bench load --daemon [--phones N] [--subscribers M] [--rate HZ] [--seconds S]
/// [--warmup S] [--csv-every K] [--per-estimate] [--json] [--rinknavd PATH] [--sim PATH]`:
/// the real daemon over real sockets (clients/bench/load_daemon.cpp).
int load_daemon(int argc, char** argv, const std::string& base_config_json);
}  // namespace rinknav::bench
