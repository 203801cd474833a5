#include "server/daemon_harness.hpp"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fstream>
#include <map>
#include <random>
#include <sstream>

#include "protocol/p3.hpp"

extern char** environ;

namespace rinknav::test {

namespace p3 = protocol::p3;

bool wait_until(const std::function<bool()>& pred, std::chrono::milliseconds timeout) {
  const auto end = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < end) {
    if (pred()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));  // polling interval, not synchronisation
  }
  return pred();
}

namespace {
std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

int spawn(const std::vector<std::string>& argv, const std::string& out_path, const std::string& err_path) {
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_addopen(&fa, 2, err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  pid_t pid = -1;
  // spawnp: a name without a slash is looked up in PATH (xz), a path is used as it is
  if (posix_spawnp(&pid, args[0], &fa, nullptr, args.data(), environ) != 0) pid = -1;
  posix_spawn_file_actions_destroy(&fa);
  return pid;
}
}  // namespace

daemon_process::daemon_process(const json& config, std::vector<std::string> extra_args, std::vector<std::string> env) {
  std::random_device rd;
  dir_ = std::filesystem::temp_directory_path() / ("rinknavd-test-" + std::to_string(rd()));
  std::filesystem::create_directories(dir_);
  json cfg = config;
  if (!cfg.contains("record_dir")) cfg["record_dir"] = (dir_ / "sessions").string();  // a restart may keep one
  std::ofstream(dir_ / "config.json") << cfg.dump(2);
  std::vector<std::string> argv{std::string(RINKNAV_BIN_DIR) + "/rinknavd",
                                "--config",
                                (dir_ / "config.json").string(),
                                "--port-file",
                                (dir_ / "ports.json").string(),
                                "--log-level",
                                "debug"};
  argv.insert(argv.end(), extra_args.begin(), extra_args.end());
  if (!env.empty()) {  // env(1) execs the daemon in the same process: pid_ is the daemon's
    env.insert(env.begin(), "env");
    argv.insert(argv.begin(), env.begin(), env.end());
  }
  pid_ = spawn(argv, (dir_ / "stdout.txt").string(), (dir_ / "stderr.txt").string());
  if (pid_ < 0) throw std::runtime_error("cannot start rinknavd");
  if (!wait_until([&] { return std::filesystem::exists(dir_ / "ports.json"); }, std::chrono::seconds(10)))
    throw std::runtime_error("rinknavd did not start: " + log());
  ports_ = json::parse(slurp(dir_ / "ports.json"));
}

daemon_process::~daemon_process() {
  if (pid_ > 0) {
    kill(pid_, SIGKILL);
    waitpid(pid_, nullptr, 0);
  }
  std::error_code ec;
  std::filesystem::remove_all(dir_, ec);
}

int daemon_process::terminate(std::chrono::milliseconds limit, std::chrono::milliseconds* took) {
  const auto start = std::chrono::steady_clock::now();
  kill(pid_, SIGTERM);
  int status = 0;
  bool exited = wait_until([&] { return waitpid(pid_, &status, WNOHANG) == pid_; }, limit);
  if (took) *took = std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now() - start);
  if (!exited) {
    kill(pid_, SIGKILL);
    waitpid(pid_, &status, 0);
    pid_ = -1;
    return -1;
  }
  pid_ = -1;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

std::string daemon_process::log() const { return slurp(dir_ / "stderr.txt"); }

int run_program(const std::vector<std::string>& argv, std::string& out, std::string& err) {
  std::random_device rd;
  auto base = std::filesystem::temp_directory_path() / ("rinknav-run-" + std::to_string(rd()));
  const int pid = spawn(argv, base.string() + ".out", base.string() + ".err");
  if (pid < 0) {  // not started: waiting would reap some other child and say 0
    err = "cannot start " + argv.front();
    return -1;
  }
  int status = 0;
  waitpid(pid, &status, 0);
  out = slurp(base.string() + ".out");
  err = slurp(base.string() + ".err");
  std::filesystem::remove(base.string() + ".out");
  std::filesystem::remove(base.string() + ".err");
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

// ---- fake decoder ---------------------------------------------------------------------------

fake_decoder::fake_decoder(std::int64_t rtc_offset_us, std::uint32_t decoder_id)
    : acceptor_(ioc_, tcp::endpoint(asio::ip::make_address("127.0.0.1"), 0)),
      rtc_offset_us_(rtc_offset_us),
      decoder_id_(decoder_id) {
  port_ = acceptor_.local_endpoint().port();
  splitter_ = std::make_shared<p3::stream_splitter>();
  accept_next();
  send_status_every_second();
  thread_ = std::thread([this] { ioc_.run(); });
}

void fake_decoder::send_status_every_second() {
  // Real decoders send STATUS about every 5 s; once a second keeps the daemon's silence
  // watchdog quiet in short tests too.
  status_timer_.expires_after(std::chrono::seconds(1));
  status_timer_.async_wait([this](boost::system::error_code ec) {
    if (ec) return;
    if (!silent_) write(p3::encode_status(p3::status{.noise = 20}, decoder_id_));
    send_status_every_second();
  });
}

void fake_decoder::go_silent() {
  asio::post(ioc_, [this] { silent_ = true; });
}

fake_decoder::~fake_decoder() {
  asio::post(ioc_, [this] {
    boost::system::error_code ec;
    status_timer_.cancel();
    acceptor_.close(ec);
    if (conn_) conn_->close(ec);
  });
  ioc_.stop();
  thread_.join();
}

void fake_decoder::accept_next() {
  acceptor_.async_accept([this](boost::system::error_code ec, tcp::socket s) {
    if (ec) return;
    conn_ = std::make_shared<tcp::socket>(std::move(s));
    silent_ = false;  // the link restored
    *std::static_pointer_cast<p3::stream_splitter>(splitter_) = p3::stream_splitter{};
    ++connections;
    read_more();
    accept_next();
  });
}

void fake_decoder::read_more() {
  auto c = conn_;
  c->async_read_some(asio::buffer(buf_), [this, c](boost::system::error_code ec, std::size_t n) {
    if (ec || c != conn_) return;
    if (silent_) return read_more();  // requests vanish on a cut cable
    auto& sp = *std::static_pointer_cast<p3::stream_splitter>(splitter_);
    std::span<const std::uint8_t> in(buf_.data(), n);
    while (!in.empty()) {
      protocol::errc st;
      in = in.subspan(sp.put(in, st));
      if (st != protocol::errc::ok) continue;
      p3::record r;
      if (p3::decode(sp.record(), r) != protocol::errc::ok) continue;
      if (auto* gt = std::get_if<p3::get_time>(&r.body); gt && gt->is_request()) {
        ++get_time_requests;
        write(p3::encode_get_time_reply(rtc_now_us(), decoder_id_));
      } else if (auto* rs = std::get_if<p3::resend>(&r.body)) {
        ++resend_requests;
        last_resend_from = rs->from_passing.value_or(0);
        last_resend_until = rs->until_passing.value_or(0);
        std::lock_guard lk(mu_);
        for (auto it = stored_.lower_bound(last_resend_from); it != stored_.end() && it->first <= last_resend_until;
             ++it)
          write(it->second);
      }
    }
    read_more();
  });
}

void fake_decoder::write(std::vector<std::uint8_t> bytes) {
  auto c = conn_;
  if (!c) return;
  auto b = std::make_shared<std::vector<std::uint8_t>>(std::move(bytes));
  asio::async_write(*c, asio::buffer(*b), [b](boost::system::error_code, std::size_t) {});
}

void fake_decoder::store_passing(std::uint32_t number, std::uint32_t transponder, std::uint64_t rtc_us) {
  p3::passing p{.passing_number = number,
                .transponder = transponder,
                .rtc_time_us = rtc_us,
                .strength = 120,
                .hits = 30,
                .flags = 0};
  std::lock_guard lk(mu_);
  stored_[number] = p3::encode_passing(p, decoder_id_);
}

void fake_decoder::send_passing(std::uint32_t number, std::uint32_t transponder, std::uint64_t rtc_us) {
  store_passing(number, transponder, rtc_us);
  std::vector<std::uint8_t> bytes;
  {
    std::lock_guard lk(mu_);
    bytes = stored_[number];
  }
  asio::post(ioc_, [this, bytes]() mutable {
    if (!silent_) write(std::move(bytes));
  });
}

void fake_decoder::drop_connection() {
  asio::post(ioc_, [this] {
    boost::system::error_code ec;
    if (conn_) conn_->close(ec);
    conn_.reset();
  });
}

// ---- WebSocket client -----------------------------------------------------------------------

ws_client::ws_client(int port, std::string subscribe, const std::string& target) : ws_(ioc_) {
  tcp::endpoint ep(asio::ip::make_address("127.0.0.1"), static_cast<unsigned short>(port));
  ws_.next_layer().connect(ep);
  ws_.handshake("127.0.0.1", target);
  if (!subscribe.empty()) ws_.write(asio::buffer(subscribe));
  thread_ = std::thread([this] {
    for (;;) {
      boost::beast::flat_buffer b;
      boost::system::error_code ec;
      ws_.read(b, ec);
      if (ec) break;
      auto j = json::parse(boost::beast::buffers_to_string(b.data()), nullptr, false);
      std::lock_guard lk(mu_);
      msgs_.push_back(std::move(j));
    }
    done_ = true;
  });
}

ws_client::~ws_client() {
  boost::system::error_code ec;
  ws_.next_layer().shutdown(tcp::socket::shutdown_both, ec);
  ws_.next_layer().close(ec);
  thread_.join();
}

std::vector<json> ws_client::messages() {
  std::lock_guard lk(mu_);
  return msgs_;
}

json ws_client::wait_for(const std::function<bool(const json&)>& pred, std::chrono::milliseconds timeout) {
  json found;
  wait_until(
      [&] {
        std::lock_guard lk(mu_);
        for (const auto& m : msgs_)
          if (pred(m)) {
            found = m;
            return true;
          }
        return false;
      },
      timeout);
  return found;
}

std::size_t ws_client::count(const std::function<bool(const json&)>& pred) {
  std::lock_guard lk(mu_);
  return static_cast<std::size_t>(std::count_if(msgs_.begin(), msgs_.end(), pred));
}

void send_udp(int port, const std::string& payload) {
  static asio::io_context ioc;
  static asio::ip::udp::socket s(ioc, asio::ip::udp::endpoint(asio::ip::udp::v4(), 0));
  s.send_to(asio::buffer(payload),
            asio::ip::udp::endpoint(asio::ip::make_address("127.0.0.1"), static_cast<unsigned short>(port)));
}

std::pair<int, std::string> http_get(int port, const std::string& target) { return http_request(port, "GET", target); }

std::pair<int, std::string> http_request(int port, const std::string& method, const std::string& target,
                                         const std::string& headers) {
  asio::io_context ioc;
  tcp::socket s(ioc);
  s.connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), static_cast<unsigned short>(port)));
  const std::string req = method + " " + target + " HTTP/1.1\r\nHost: x\r\nConnection: close\r\n" + headers + "\r\n";
  asio::write(s, asio::buffer(req));
  std::string resp;
  boost::system::error_code ec;
  std::array<char, 4096> b;
  for (;;) {
    auto n = s.read_some(asio::buffer(b), ec);
    resp.append(b.data(), n);
    if (ec) break;
  }
  int status = 0;
  if (resp.size() > 12) status = std::stoi(resp.substr(9, 3));
  auto body = resp.find("\r\n\r\n");
  return {status, body == std::string::npos ? "" : resp.substr(body + 4)};
}

double metric(int http_port, const std::string& name) {
  const auto body = "\n" + http_get(http_port, "/metrics").second;
  const auto at = body.find("\n" + name + " ");  // a sample line, not the HELP text naming it
  return at == std::string::npos ? -1 : std::stod(body.substr(at + name.size() + 2));
}

}  // namespace rinknav::test
