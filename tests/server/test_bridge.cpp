// rinknav-bridge on loopback: a simulated decoder on the "timing network", the real bridge
// and the real rinknavd; the server is restarted while passings keep coming.
#include <catch2/catch.hpp>

#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>

#include <spawn.h>
#include <sys/wait.h>
#include <atomic>
#include <csignal>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <thread>

#include "server/daemon_harness.hpp"

using namespace rinknav::test;
using namespace std::chrono_literals;

extern char** environ;

namespace {

/// A loopback port that refuses connections for as long as this lives: bound by the kernel's
/// choice (port 0, read back) and never listening, so nothing else can take it meanwhile.
struct refusing_port {
  asio::io_context io;
  tcp::socket socket{io};
  refusing_port() {
    socket.open(tcp::v4());
    socket.bind(tcp::endpoint(asio::ip::make_address("127.0.0.1"), 0));
  }
  int port() const { return socket.local_endpoint().port(); }
};

/// A long-running child (the bridge), stopped with SIGTERM at the end of the test.
struct child {
  explicit child(const std::vector<std::string>& argv) {
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    REQUIRE(posix_spawn(&pid, args[0], nullptr, nullptr, args.data(), environ) == 0);
  }
  ~child() {
    kill(pid, SIGTERM);
    int status = 0;
    waitpid(pid, &status, 0);
  }
  pid_t pid = -1;
};

/// One bridged decoder (d1, decoder_id 786641 = 0xC00D1) at the finish, and Ada's transponder.
json one_decoder_config() {
  return json::parse(R"({
    "listen": {"http": "127.0.0.1:0", "imu_udp": "127.0.0.1:0", "bridge_tcp": "127.0.0.1:0"},
    "rink": {"name": "Test Arena", "straight_m": 110.43, "inner_radius_m": 26.0, "lane_width_m": 4.0},
    "loops": [{"name": "finish", "s_m": 0.79, "decoder": "d1"}],
    "decoders": [{"id": "d1", "decoder_id": 786641}],
    "skaters": [{"id": "s1", "name": "Ada", "transponder": 1234}]
  })");
}

/// rinknavd that can be stopped and started again as a real one is: its recordings and its
/// decoders' memory in one folder across restarts, and its bridge port (the kernel's choice at
/// the first start, read back) bound again by every later start.
class restartable_daemon {
 public:
  restartable_daemon(json config, const std::string& name)
      : cfg_(std::move(config)),
        record_dir_(std::filesystem::temp_directory_path() / ("rinknav-" + name + "-" + std::to_string(utc_now_us()))) {
    cfg_["record_dir"] = record_dir_.string();
    start();
    bridge_port_ = process_->bridge_port();
    cfg_["listen"]["bridge_tcp"] = "127.0.0.1:" + std::to_string(bridge_port_);
  }
  ~restartable_daemon() {
    process_.reset();
    std::filesystem::remove_all(record_dir_);
  }
  void start() { process_ = std::make_unique<daemon_process>(cfg_); }
  void stop() { process_.reset(); }
  daemon_process* operator->() const { return process_.get(); }
  int bridge_port() const { return bridge_port_; }
  std::string bridge_address() const { return "127.0.0.1:" + std::to_string(bridge_port_); }
  /// A hung host: the server stops without closing its links (the kernel still takes the
  /// bytes, the bridge sees nothing wrong) while `passing(n)` makes passings 3 to 8 over 12 s;
  /// only then it dies, and it comes back.
  void hang_then_restart(const std::function<void(std::uint32_t)>& passing) {
    kill(process_->pid(), SIGSTOP);
    for (std::uint32_t n = 3; n <= 8; ++n) {
      passing(n);
      std::this_thread::sleep_for(2s);
    }
    kill(process_->pid(), SIGKILL);
    stop();
    start();
  }

 private:
  json cfg_;
  std::filesystem::path record_dir_;
  std::unique_ptr<daemon_process> process_;
  int bridge_port_ = 0;
};

/// An AMM Converter's WebSocket feed (`ammc-amb -w PORT`) on loopback: one client (the bridge),
/// each send() one text message.
class fake_ammc {
 public:
  fake_ammc() {
    acceptor_.non_blocking(true);
    thread_ = std::thread([this] {
      while (!stopping_) {
        tcp::socket s(io_);
        boost::system::error_code ec;
        acceptor_.accept(s, ec);
        if (ec == asio::error::would_block || ec == asio::error::try_again) {
          std::this_thread::sleep_for(10ms);
          continue;
        }
        if (ec) return;
        s.non_blocking(false);
        auto ws = std::make_unique<boost::beast::websocket::stream<tcp::socket>>(std::move(s));
        ws->accept(ec);
        if (ec) continue;
        ws->text(true);
        std::lock_guard lock(mu_);
        ws_ = std::move(ws);
        return;
      }
    });
  }
  ~fake_ammc() {
    stopping_ = true;
    thread_.join();
    std::lock_guard lock(mu_);
    if (ws_) {
      boost::system::error_code ec;
      ws_->next_layer().close(ec);
    }
  }
  int port() const { return acceptor_.local_endpoint().port(); }
  bool connected() {
    std::lock_guard lock(mu_);
    return ws_ != nullptr;
  }
  void send(const std::string& text) {
    std::lock_guard lock(mu_);
    ws_->write(asio::buffer(text));
  }
  /// A PASSING as AMMC writes it, timed now (its rtc_time in UTC).
  void send_passing(std::uint32_t decoder_id, std::uint32_t number, std::uint32_t transponder) {
    const auto now_us = utc_now_us();
    const std::time_t secs = static_cast<std::time_t>(now_us / 1'000'000);
    std::tm tm{};
    gmtime_r(&secs, &tm);
    char when[64];
    std::strftime(when, sizeof when, "%Y-%m-%d %H:%M:%S", &tm);
    char msg[256];
    std::snprintf(msg, sizeof msg,
                  R"({"msg":"PASSING","decoder_id":"%X","passing_number":%u,"transponder":%u,)"
                  R"("rtc_time":"%s.%06d +00:00"})",
                  decoder_id, number, transponder, when, static_cast<int>(now_us % 1'000'000));
    send(msg);
  }

 private:
  asio::io_context io_;
  tcp::acceptor acceptor_{io_, tcp::endpoint(asio::ip::make_address("127.0.0.1"), 0)};
  std::mutex mu_;
  std::unique_ptr<boost::beast::websocket::stream<tcp::socket>> ws_;
  std::atomic<bool> stopping_{false};
  std::thread thread_;
};

}  // namespace

TEST_CASE("rinknav-bridge: relays both ways and loses no passing across a server restart", "[bridge]") {
  // GIVEN a decoder that only the bridge can reach, and rinknavd expecting it through a bridge
  // that gives the token the server asks for (listen.token)
  fake_decoder dec(7200LL * 1'000'000, 786641);
  json cfg = one_decoder_config();
  cfg["listen"]["token"] = "arena-token-0123456789";
  restartable_daemon server(cfg, "bridge-sessions");
  ws_client ws(server->http_port(), "", "/ws?token=arena-token-0123456789");
  const auto spool_dir =
      std::filesystem::temp_directory_path() / ("rinknav-bridge-spool-" + std::to_string(utc_now_us()));
  std::filesystem::create_directories(spool_dir);
  std::ofstream(spool_dir / "token") << "arena-token-0123456789\n";
  const std::vector<std::string> bridge_argv{std::string(RINKNAV_BIN_DIR) + "/rinknav-bridge",
                                             "--server",
                                             server.bridge_address(),
                                             "--decoder",
                                             "d1=127.0.0.1:" + std::to_string(dec.port()),
                                             "--spool",
                                             spool_dir.string(),
                                             "--token-file",
                                             (spool_dir / "token").string()};
  auto bridge = std::make_unique<child>(bridge_argv);

  // WHEN the decoder reports two passings
  REQUIRE(wait_until([&] { return dec.connections.load() == 1; }, 10s));
  dec.send_passing(1, 1234, dec.rtc_now_us());
  dec.send_passing(2, 1234, dec.rtc_now_us());
  // THEN they reach the server and its dashboards, and the server's GET_TIME reaches the
  // decoder through the bridge (its clock is then known: 2 h ahead)
  CHECK(
      ws.wait_for([](const json& m) { return m.value("passing_number", 0) == 2 && m.value("skater", "") == "s1"; }, 10s)
          .is_object());
  CHECK(wait_until([&] { return dec.get_time_requests.load() >= 1; }, 10s));
  CHECK(wait_until(
      [&] {
        return std::abs(metric(server->http_port(), "rinknav_decoder_clock_offset_seconds{decoder=\"d1\"}") - 7200) <
               0.5;
      },
      10s));

  std::this_thread::sleep_for(1500ms);  // acknowledged (each second, once its memory is on disk)

  // WHEN the server goes away, two more passings happen, and the server comes back
  REQUIRE(server->terminate(5s) == 0);
  server.stop();
  dec.send_passing(3, 1234, dec.rtc_now_us());
  dec.send_passing(4, 1234, dec.rtc_now_us());
  const auto spooled_passings = [&] {
    std::ifstream spool(spool_dir / "passings.spool");
    int lines = 0;
    for (std::string line; std::getline(spool, line);)
      lines += line.find(R"("ev":"p3")") != std::string::npos && line.find(R"("hex":"8e)") != std::string::npos;
    return lines;
  };
  // The bridge has them (in its spool) while nobody listens.
  REQUIRE(wait_until([&] { return spooled_passings() == 4; }, 5s));
  server.start();
  // THEN the new server gets 3 and 4 from the spool, and not 1 and 2 again (acknowledged)
  CHECK(wait_until([&] { return metric(server->http_port(), "rinknav_passings_total{decoder=\"d1\"}") == 2; }, 20s));
  std::this_thread::sleep_for(500ms);
  CHECK(metric(server->http_port(), "rinknav_passing_outcomes_total{outcome=\"duplicate\"}") <= 0);  // -1: none
  CHECK(spooled_passings() == 4);
  // WHEN the bridge restarts too: it offers its spool's last hour, all four
  bridge.reset();
  bridge = std::make_unique<child>(bridge_argv);
  // THEN each is a duplicate: 3 and 4 this server published, 1 and 2 it knows from before its
  // restart (record_dir/decoders.state.json)
  CHECK(wait_until(
      [&] { return metric(server->http_port(), "rinknav_passing_outcomes_total{outcome=\"duplicate\"}") == 4; }, 20s));
  CHECK(metric(server->http_port(), "rinknav_passings_total{decoder=\"d1\"}") == 2);
  // AND a passing after it is published as usual
  ws_client ws2(server->http_port(), "", "/ws?token=arena-token-0123456789");
  dec.send_passing(5, 1234, dec.rtc_now_us());
  CHECK(ws2.wait_for([](const json& m) { return m.value("passing_number", 0) == 5; }, 10s).is_object());
  server.stop();
  std::filesystem::remove_all(spool_dir);
}

TEST_CASE("rinknav-bridge: a server link dead long before the bridge notices loses no passing", "[bridge]") {
  // GIVEN two bridged decoders, rinknavd, and the bridge between them
  fake_decoder dec(0, 786641), other(0, 786642);
  json cfg = one_decoder_config();
  cfg["loops"].push_back({{"name", "curve"}, {"s_m", 152.06}, {"decoder", "d2"}});
  cfg["decoders"].push_back({{"id", "d2"}, {"decoder_id", 786642}});
  restartable_daemon server(cfg, "bridge-late");
  child bridge({std::string(RINKNAV_BIN_DIR) + "/rinknav-bridge", "--server", server.bridge_address(), "--decoder",
                "d1=127.0.0.1:" + std::to_string(dec.port()), "--decoder",
                "d2=127.0.0.1:" + std::to_string(other.port())});
  REQUIRE(wait_until([&] { return dec.connections.load() == 1 && other.connections.load() == 1; }, 10s));
  dec.send_passing(1, 1234, dec.rtc_now_us());
  dec.send_passing(2, 1234, dec.rtc_now_us());
  REQUIRE(wait_until([&] { return metric(server->http_port(), "rinknav_passings_total{decoder=\"d1\"}") == 2; }, 10s));
  std::this_thread::sleep_for(1500ms);  // its memory on disk (written each second)
  // WHEN the server hangs while 6 passings come, then dies, and comes back
  server.hang_then_restart([&](std::uint32_t n) { dec.send_passing(n, 1234, dec.rtc_now_us()); });
  // THEN the bridge sends again everything after what the server acknowledged (1 and 2): all
  // six are published, once, without asking the decoder (a RESEND is for passings the bridge
  // never had)
  CHECK(wait_until([&] { return metric(server->http_port(), "rinknav_passings_total{decoder=\"d1\"}") == 6; }, 15s));
  std::this_thread::sleep_for(1500ms);
  CHECK(metric(server->http_port(), "rinknav_passings_total{decoder=\"d1\"}") == 6);
  CHECK(dec.resend_requests.load() == 0);
  CHECK(other.resend_requests.load() == 0);
}

TEST_CASE("rinknav-bridge: an AMMC feed loses no passing when the server link is dead long before it is noticed",
          "[bridge]") {
  // GIVEN an AMM Converter feed for decoder 0xC00D1 (no RESEND: only the bridge can resend),
  // rinknavd, and the bridge between them
  restartable_daemon server(one_decoder_config(), "bridge-ammc");
  fake_ammc feed;
  child bridge({std::string(RINKNAV_BIN_DIR) + "/rinknav-bridge", "--server", server.bridge_address(), "--ammc",
                "ws://127.0.0.1:" + std::to_string(feed.port())});
  REQUIRE(wait_until([&] { return feed.connected(); }, 10s));
  feed.send_passing(786641, 1, 1234);
  feed.send_passing(786641, 2, 1234);
  REQUIRE(wait_until([&] { return metric(server->http_port(), "rinknav_passings_total{decoder=\"d1\"}") == 2; }, 10s));
  std::this_thread::sleep_for(1500ms);  // acknowledged (each second, once its memory is on disk)
  // WHEN the server hangs while 6 passings come, then dies, and comes back
  server.hang_then_restart([&](std::uint32_t n) { feed.send_passing(786641, n, 1234); });
  // THEN every passing after the acknowledged ones is published, once, with its number: from
  // 10 s before the link was noticed dead, 3 would be lost
  CHECK(wait_until([&] { return metric(server->http_port(), "rinknav_passings_total{decoder=\"d1\"}") == 6; }, 15s));
  std::this_thread::sleep_for(1500ms);
  CHECK(metric(server->http_port(), "rinknav_passings_total{decoder=\"d1\"}") == 6);
  CHECK(metric(server->http_port(), "rinknav_passing_outcomes_total{outcome=\"duplicate\"}") <= 0);  // -1: none yet
}

TEST_CASE("rinknav-bridge: refuses what it cannot do, saying why, before it connects anywhere", "[bridge]") {
  const std::string bridge = std::string(RINKNAV_BIN_DIR) + "/rinknav-bridge";
  std::string out, err;
  // GIVEN decoders and an AMMC feed for one server link (rinknavd reads a link as one kind)
  // (port 9 of localhost: nothing is reached; a bridge that took it would retry for ever,
  // so it gets 5 s: 124 then)
  // THEN it exits with 2 and says to run two bridges
  CHECK(run_program({"/usr/bin/timeout", "5", bridge, "--server", "127.0.0.1:9", "--decoder", "d1=127.0.0.1:9",
                     "--ammc", "ws://127.0.0.1:9"},
                    out, err) == 2);
  CHECK_THAT(err, Catch::Contains("--decoder and --ammc") && Catch::Contains("another"));
  // AND a decoder without its name, and no decoder at all, are refused the same way
  CHECK(run_program({"/usr/bin/timeout", "5", bridge, "--server", "127.0.0.1:9", "--decoder", "127.0.0.1:9"}, out,
                    err) == 2);
  CHECK_THAT(err, Catch::Contains("expected NAME=HOST:PORT"));
  CHECK(run_program({"/usr/bin/timeout", "5", bridge, "--server", "127.0.0.1:9"}, out, err) == 2);
  CHECK_THAT(err, Catch::Contains("usage: rinknav-bridge"));
  // AND one kind alone is not refused: it runs (and is stopped here)
  child decoders_only({bridge, "--server", "127.0.0.1:9", "--decoder", "d1=127.0.0.1:9"});
  std::this_thread::sleep_for(500ms);
  CHECK(waitpid(decoders_only.pid, nullptr, WNOHANG) == 0);
}

TEST_CASE("rinknav-bridge: a day-old spool is kept for the record, a new one starts with the last hour", "[bridge]") {
  // GIVEN a spool left by a bridge that ran for more than a day: passings from 25 h, 2 h and
  // 10 min ago
  const auto spool_dir =
      std::filesystem::temp_directory_path() / ("rinknav-bridge-rotate-" + std::to_string(utc_now_us()));
  std::filesystem::create_directories(spool_dir);
  const std::int64_t now_us = utc_now_us(), hour_us = 3'600'000'000LL;
  const std::int64_t recent_us = now_us - 600'000'000LL;
  {
    std::ofstream old(spool_dir / "passings.spool");
    for (const std::int64_t t : {now_us - 25 * hour_us, now_us - 2 * hour_us, recent_us})
      old << R"({"t_us":)" << t << R"(,"ev":"p3","src":"decoder:d1","hex":"8e0211"})"
          << "\n";
  }
  // WHEN the bridge starts on it (no server, no decoder reachable)
  {
    const refusing_port no_server, no_decoder;
    child bridge({std::string(RINKNAV_BIN_DIR) + "/rinknav-bridge", "--server",
                  "127.0.0.1:" + std::to_string(no_server.port()), "--decoder",
                  "d1=127.0.0.1:" + std::to_string(no_decoder.port()), "--spool", spool_dir.string()});
    // (the new spool is in place once it holds the last hour's passing)
    REQUIRE(wait_until(
        [&] {
          std::ifstream fresh(spool_dir / "passings.spool");
          std::string line;
          return std::getline(fresh, line) && line.find(std::to_string(recent_us)) != std::string::npos;
        },
        10s));
  }
  // THEN the old file is kept whole under a dated name, and the new spool holds only the
  // passing of the last hour (what a restart offers the server)
  const auto lines_of = [](const std::filesystem::path& f) {
    std::ifstream in(f);
    std::vector<std::string> out;
    for (std::string line; std::getline(in, line);) out.push_back(line);
    return out;
  };
  std::vector<std::string> kept;
  for (const auto& f : std::filesystem::directory_iterator(spool_dir))
    if (f.path().filename().string().rfind("passings-", 0) == 0) kept = lines_of(f.path());
  CHECK(kept.size() == 3);
  const auto fresh = lines_of(spool_dir / "passings.spool");
  REQUIRE(fresh.size() == 1);
  CHECK(fresh[0].find(R"("t_us":)" + std::to_string(recent_us)) != std::string::npos);
  std::filesystem::remove_all(spool_dir);
}

TEST_CASE("rinknav-watch: JSON lines and the table, filtered by skater", "[watch]") {
  fake_decoder dec(0, 786641);
  json cfg = json::parse(R"({
    "listen": {"http": "127.0.0.1:0", "imu_udp": "127.0.0.1:0", "bridge_tcp": "127.0.0.1:0"},
    "rink": {"name": "Test Arena", "straight_m": 110.43, "inner_radius_m": 26.0, "lane_width_m": 4.0},
    "loops": [{"name": "finish", "s_m": 0.79, "decoder": "d1"}],
    "decoders": [{"id": "d1", "host": "127.0.0.1", "port": 1, "decoder_id": 786641}],
    "skaters": [{"id": "s1", "name": "Ada", "transponder": 1234}, {"id": "s2", "name": "Bo", "transponder": 99},
                {"id": "s3", "name": "Cy", "transponder": 77}]
  })");
  cfg["decoders"][0]["port"] = dec.port();
  daemon_process server(cfg);
  REQUIRE(wait_until([&] { return dec.connections.load() == 1; }, 10s));
  const std::string url = "ws://127.0.0.1:" + std::to_string(server.http_port()) + "/ws";
  // The passings are sent once the watch is subscribed (it is the server's one client).
  const auto watch_connected = [&] { return metric(server.http_port(), "rinknav_websocket_clients") == 1; };
  std::thread passings([&] {
    if (!wait_until(watch_connected, 3s)) return;
    for (std::uint32_t n = 1; n <= 3; ++n) dec.send_passing(n, n == 2 ? 99 : 1234, dec.rtc_now_us());
  });
  std::string out, err;
  // GIVEN the watch in JSON mode for skater s1 — THEN hello, status and only s1's passings
  run_program(
      {"/usr/bin/timeout", "4", std::string(RINKNAV_BIN_DIR) + "/rinknav-watch", url, "--skater", "s1", "--json"}, out,
      err);
  passings.join();
  std::istringstream lines(out);
  std::string line;
  int hello = 0, status = 0, s1 = 0, s2 = 0;
  while (std::getline(lines, line)) {
    const auto m = json::parse(line);  // every line is one JSON object
    const std::string type = m.value("type", "");
    hello += type == "hello";
    status += type == "status";
    if (type == "passing") (m["skater"] == "s1" ? s1 : s2) += 1;
  }
  CHECK(hello == 1);
  CHECK(status >= 1);
  CHECK(s1 == 2);
  CHECK(s2 == 0);
  // AND in table mode (not a terminal: plain lines) the skater is listed by name, the
  // estimates that follow Cy's passings fill the row (their source, from the loops), and
  // his lap once the watch takes frames (from a finish passing 6 s before on the decoder's
  // clock, sent before it started) comes in a frame's events
  REQUIRE(wait_until([&] { return metric(server.http_port(), "rinknav_websocket_clients") == 0; },
                     3s));  // the first watch has gone
  const auto rtc_us = dec.rtc_now_us();
  dec.send_passing(4, 77, rtc_us - 12'000'000);
  dec.send_passing(5, 77, rtc_us - 6'000'000);  // a lap of 6.00 s before the watch
  REQUIRE(wait_until([&] { return metric(server.http_port(), "rinknav_passings_total{decoder=\"d1\"}") == 5; }, 3s));
  std::atomic<bool> sent{false};
  std::thread cy_passing([&] {
    // Its subscribe has taken effect: the lap can only come in a frame.
    if (!wait_until([&] { return metric(server.http_port(), "rinknav_websocket_frame_clients") == 1; }, 4s)) return;
    dec.send_passing(6, 77, dec.rtc_now_us());
    sent = true;
  });
  run_program({"/usr/bin/timeout", "4", std::string(RINKNAV_BIN_DIR) + "/rinknav-watch", url, "--skater", "s3"}, out,
              err);
  cy_passing.join();
  INFO(out);
  CHECK(out.find("Cy lap=") != std::string::npos);
  CHECK(out.find("source=loops") != std::string::npos);
  REQUIRE(sent);
  const auto last_lap_at = out.rfind("last_lap_s=");
  REQUIRE(last_lap_at != std::string::npos);
  const std::string last_lap = out.substr(last_lap_at, out.find('\n', last_lap_at) - last_lap_at);
  CHECK(std::stod(last_lap.substr(11)) > 6.0);  // 6 s and the time the watch took to subscribe
  // AND a watch opened after it shows that lap (from the history), not only after the next
  REQUIRE(wait_until([&] { return metric(server.http_port(), "rinknav_websocket_clients") == 0; }, 3s));
  std::string later;
  run_program({"/usr/bin/timeout", "2", std::string(RINKNAV_BIN_DIR) + "/rinknav-watch", url, "--skater", "s3"}, later,
              err);
  INFO(later);
  CHECK(later.find("Cy lap=2") != std::string::npos);
  CHECK(later.find(last_lap) != std::string::npos);  // no passing since: only the history has it
  CHECK(out.find("Ada") == std::string::npos);
  CHECK(out.find("Bo") == std::string::npos);
}

TEST_CASE("rinknav-bench load --daemon: a short run over the real sockets measures what it says", "[bench]") {
  // GIVEN the benchmark as a person runs it: rinknavd, rinknav-sim as the arena, subscribers
  // and the bare receiver, each its own process or thread — here 6 moving skaters for 4 s
  std::string out, err;
  const int rc = run_program({std::string(RINKNAV_BIN_DIR) + "/rinknav-bench", "load", "--daemon", "--phones", "6",
                              "--subscribers", "2", "--warmup", "3", "--seconds", "4", "--json"},
                             out, err);
  INFO(err);
  REQUIRE(rc == 0);
  const auto r = json::parse(out);
  // THEN what was offered was taken, the estimates reached the subscribers as frames, and
  // every figure it prints was measured (a broken sim flag, port file or WebSocket reader
  // would leave one at zero)
  CHECK(r["offered_per_s"].get<double>() > 6 * 100 * 0.8);
  CHECK(r["processed_per_s"].get<double>() > 0.95 * r["offered_per_s"].get<double>());
  CHECK(r["frames"].get<double>() > 2 * 4 * 5);        // ≥ 5 Hz a subscriber
  CHECK(r["subscriber_estimates"].get<double>() > 0);  // in the frames, once skaters are placed
  CHECK(r["daemon_us_per_datagram"].get<double>() > 0);
  CHECK(r["bare_us_per_datagram"].get<double>() > 0);
  CHECK(r["ingest_to_publish_p99_s"].get<double>() > 0);
  CHECK(r["ingest_to_publish_p99_s"].get<double>() < 1.0);  // loose: a regression, not a benchmark
  // The share within the target's 2 ms: a share, and at least 99 % of them when the p99 is within 2 ms.
  const double within_2ms = r["ingest_to_publish_within_2ms_share"].get<double>();
  CHECK(within_2ms > 0);
  CHECK(within_2ms <= 1);
  if (r["ingest_to_publish_p99_s"].get<double>() <= 2e-3) CHECK(within_2ms >= 0.99);
  // the window's largest lies in a bucket at or above the p99's and within the bucket (buckets are
  // 2-2.5x apart) of the largest since the start
  CHECK(r["ingest_to_publish_window_max_le_s"].get<double>() >= r["ingest_to_publish_p99_s"].get<double>());
  CHECK(r["ingest_to_publish_window_max_le_s"].get<double>() < 3 * r["ingest_to_publish_max_s"].get<double>() + 1e-3);
  CHECK(r["rss_end_mb"].get<double>() > 1);
  // AND the bare receiver's own wait in its socket, from the kernel's timestamps as the
  // daemon's: measured (a socket without them counts none and gives -1), a share, ordered
  const double bare_p99 = r["bare_wait_p99_s"].get<double>();
  CHECK(r["bare_wait_p50_s"].get<double>() > 0);
  CHECK(bare_p99 >= r["bare_wait_p50_s"].get<double>());
  CHECK(bare_p99 < 1.0);
  // the largest, exact, lies in the p99's bucket (0.1 ms wide) or beyond
  CHECK(r["bare_wait_max_s"].get<double>() > bare_p99 - 1e-4);
  CHECK(r["bare_wait_within_2ms_share"].get<double>() > 0);
  CHECK(r["bare_wait_within_2ms_share"].get<double>() <= 1);
  // AND what the machine added is measured too: a share of the time, the machine busy
  CHECK(r["run_queue_wait_share"].get<double>() > 0);  // in ns: every wake-up waits a little
  CHECK(r["run_queue_wait_share"].get<double>() < 1);
  CHECK(r["machine_busy_share"].get<double>() > 0);
  CHECK(r["machine_busy_share"].get<double>() <= 1);
}
