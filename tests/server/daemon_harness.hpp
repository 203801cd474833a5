#pragma once
/// Loopback harness for rinknavd integration tests: the real daemon as a child process, a
/// simulated P3 decoder (TCP server that answers GET_TIME and RESEND), a WebSocket client that
/// collects messages, and condition waits with timeouts (no sleeps as synchronisation).
#include <utility>  // before Asio: Boost 1.74's awaitable.hpp uses std::exchange

#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>
#include <nlohmann/json.hpp>

#include "server/net/utc_clock.hpp"

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <functional>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace rinknav::test {

namespace asio = boost::asio;
using asio::ip::tcp;
using json = nlohmann::json;

using rinknav::utc_now_us;  ///< server/net/utc_clock.hpp

/// Polls `pred` until true or the timeout; returns pred's last value.
bool wait_until(const std::function<bool()>& pred, std::chrono::milliseconds timeout);

/// rinknavd started with a config (ports 0), killed on destruction if still running.
class daemon_process {
 public:
  /// `env`: NAME=VALUE settings for the daemon alone (run through env(1)).
  explicit daemon_process(const json& config, std::vector<std::string> extra_args = {},
                          std::vector<std::string> env = {});
  ~daemon_process();
  int http_port() const { return ports_["http"]; }
  int udp_port() const { return ports_["imu_udp"]; }
  int bridge_port() const { return ports_["bridge_tcp"]; }
  std::string recording() const { return ports_["recording"]; }
  const std::filesystem::path& dir() const { return dir_; }
  int pid() const { return pid_; }
  /// SIGTERM, then waits up to `limit`; returns the exit code (-1 if it had to be killed).
  int terminate(std::chrono::milliseconds limit, std::chrono::milliseconds* took = nullptr);
  std::string log() const;

 private:
  std::filesystem::path dir_;
  int pid_ = -1;
  json ports_;
};

/// Runs a program to completion; returns exit code, fills stdout/stderr.
int run_program(const std::vector<std::string>& argv, std::string& out, std::string& err);

/// A decoder: a P3 TCP server on 127.0.0.1:0. Its RTC runs `rtc_offset_us` ahead of UTC.
class fake_decoder {
 public:
  fake_decoder(std::int64_t rtc_offset_us, std::uint32_t decoder_id);
  ~fake_decoder();
  int port() const { return port_; }
  std::uint64_t rtc_now_us() const { return static_cast<std::uint64_t>(utc_now_us() + rtc_offset_us_); }
  /// Sends a PASSING on the current connection (kept for RESEND).
  void send_passing(std::uint32_t number, std::uint32_t transponder, std::uint64_t rtc_us);
  /// Stores a passing without sending it (as if the link was down when it happened).
  void store_passing(std::uint32_t number, std::uint32_t transponder, std::uint64_t rtc_us);
  void drop_connection();
  /// Goes silent on the current connection without closing it (a cable pulled, a switch
  /// down): no STATUS, no replies, no FIN. A new connection is served again.
  void go_silent();
  std::atomic<int> connections{0};
  std::atomic<int> get_time_requests{0};
  std::atomic<int> resend_requests{0};
  std::atomic<std::uint32_t> last_resend_from{0}, last_resend_until{0};

 private:
  void accept_next();
  void read_more();
  void write(std::vector<std::uint8_t> bytes);
  asio::io_context ioc_;
  tcp::acceptor acceptor_;
  std::shared_ptr<tcp::socket> conn_;
  std::array<std::uint8_t, 2048> buf_{};
  std::int64_t rtc_offset_us_;
  std::uint32_t decoder_id_;
  int port_ = 0;
  std::mutex mu_;
  std::map<std::uint32_t, std::vector<std::uint8_t>> stored_;
  std::shared_ptr<void> splitter_;
  asio::steady_timer status_timer_{ioc_};
  bool silent_ = false;
  void send_status_every_second();
  std::thread thread_;
};

/// WebSocket client collecting every text message as JSON.
class ws_client {
 public:
  /// Connects to target (the query may carry ?token=); throws if the server refuses.
  explicit ws_client(int port, std::string subscribe = "", const std::string& target = "/ws");
  ~ws_client();
  std::vector<json> messages();
  /// Waits until some message satisfies pred; returns it (null json on timeout).
  json wait_for(const std::function<bool(const json&)>& pred, std::chrono::milliseconds timeout);
  std::size_t count(const std::function<bool(const json&)>& pred);

 private:
  asio::io_context ioc_;
  boost::beast::websocket::stream<tcp::socket> ws_;
  std::mutex mu_;
  std::vector<json> msgs_;
  std::atomic<bool> done_{false};
  std::thread thread_;
};

void send_udp(int port, const std::string& payload);
/// Plain HTTP GET over loopback; returns "STATUS\n\nBODY".
std::pair<int, std::string> http_get(int port, const std::string& target);
/// Any method; `headers` are whole lines ("Authorization: Bearer T\r\n").
std::pair<int, std::string> http_request(int port, const std::string& method, const std::string& target,
                                         const std::string& headers = "");
/// One sample of /metrics ("name{labels}" exactly as exported), or -1 if it is not there.
double metric(int http_port, const std::string& name);

}  // namespace rinknav::test
