#include "server/net/daemon.hpp"

#include <spdlog/spdlog.h>

#include <netinet/in.h>
#include <netinet/tcp.h>
#include <sys/socket.h>

#include <time.h>

#include <algorithm>
#include <array>
#include <cstring>
#include <deque>
#include <filesystem>
#include <fstream>
#include <map>

#include "protocol/bridge_hello.hpp"
#include "protocol/messages.hpp"
#include "server/analysis/session_catalog.hpp"
#include "server/core/file_saver.hpp"
#include "server/core/hub.hpp"
#include "server/core/latency_histogram.hpp"
#include "server/core/recorder.hpp"
#include "server/net/access.hpp"
#include "server/net/http_server.hpp"
#include "server/net/mqtt_output.hpp"
#include "server/net/net.hpp"

namespace rinknav::net {

namespace {

std::string source_name(std::string_view kind, const asio::ip::address& a, std::uint16_t port) {
  return std::string(kind) + ":" + a.to_string() + ":" + std::to_string(port);
}

tcp::endpoint resolve(asio::io_context& ioc, const config::endpoint& ep) {
  tcp::resolver r(ioc);
  return *r.resolve(ep.host, std::to_string(ep.port)).begin();
}

/// Dialing a decoder gives up after this (a host that drops SYNs would hold it for minutes).
constexpr auto connect_timeout = std::chrono::seconds(5);
/// With listen.token a bridge says hello at once; a link silent this long is closed.
constexpr auto bridge_hello_timeout = std::chrono::seconds(10);
/// Without a token: a bridge's first bytes (a decoder's STATUS) come within seconds.
constexpr auto bridge_first_bytes_timeout = std::chrono::seconds(60);
constexpr std::size_t max_bridge_links = 64;
constexpr std::size_t max_bridge_links_per_address = 8;

/// TCP keepalive after 10 s idle, 3 probes 5 s apart: a bridge whose host vanished (no FIN)
/// is noticed within 25 s, not the kernel's 2 h.
void set_keepalive(tcp::socket& s) {
  const int fd = s.native_handle();
  int on = 1, idle_s = 10, interval_s = 5, probes = 3;
  ::setsockopt(fd, SOL_SOCKET, SO_KEEPALIVE, &on, sizeof on);
  ::setsockopt(fd, IPPROTO_TCP, TCP_KEEPIDLE, &idle_s, sizeof idle_s);
  ::setsockopt(fd, IPPROTO_TCP, TCP_KEEPINTVL, &interval_s, sizeof interval_s);
  ::setsockopt(fd, IPPROTO_TCP, TCP_KEEPCNT, &probes, sizeof probes);
}

/// A TCP link the hub may send requests on (GET_TIME, RESEND): serialised writes.
struct tcp_link : std::enable_shared_from_this<tcp_link> {
  explicit tcp_link(tcp::socket s) : socket(std::move(s)) {}
  tcp::socket socket;
  std::chrono::steady_clock::time_point last_rx = std::chrono::steady_clock::now();
  bool ended = false;
  std::deque<std::vector<std::uint8_t>> out;
  bool writing = false;
  /// A bridge that said "+acks" in its hello: told each second how many of its passings are
  /// kept (protocol/bridge_hello.hpp), so after a lost link it resends only what follows.
  bool wants_acks = false;
  std::uint64_t passings_acked = 0;
  void send(std::vector<std::uint8_t> bytes) {
    if (out.size() > 64) return;  // a link that does not drain gets no more requests
    out.push_back(std::move(bytes));
    if (!writing) write_next();
  }
  void write_next() {
    if (out.empty()) {
      writing = false;
      return;
    }
    writing = true;
    asio::async_write(socket, asio::buffer(out.front()),
                      [self = shared_from_this()](boost::system::error_code ec, std::size_t) {
                        self->out.pop_front();
                        if (ec) {
                          self->out.clear();
                          self->writing = false;
                          return;
                        }
                        self->write_next();
                      });
  }
};

class daemon final : public core::outputs {
 public:
  daemon(const config::config& cfg, const daemon_options& opt)
      : cfg_(cfg), opt_(opt), signals_(ioc_, SIGINT, SIGTERM), tick_(ioc_) {}

  int run() {
    recorder_ = std::make_unique<core::recorder>(cfg_.record_dir, utc_now_us());
    if (!recorder_->ok()) {
      spdlog::error("cannot write recordings to {} (record_dir)", recorder_->path());
      return 1;
    }
    if (!opt_.config_text.empty()) {
      const auto* text = reinterpret_cast<const std::uint8_t*>(opt_.config_text.data());
      recorder_->begin_files_with(utc_now_us(), "config", "rinknavd", {text, opt_.config_text.size()});
    }
    if (cfg_.mqtt) mqtt_ = std::make_unique<mqtt_output>(*cfg_.mqtt);
    hub_ = std::make_unique<core::hub>(cfg_, *this, recorder_.get(), true);
    restore_decoder_memory();
    prune_recordings();
    sessions_ = std::make_unique<analysis::session_catalog>(cfg_, cfg_.record_dir, opt_.config_text);
    hub_->cpu_seconds = [] {
      return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
    };
    try {
      udp_.emplace(ioc_, udp::endpoint(asio::ip::make_address(cfg_.listen.imu_udp.host), cfg_.listen.imu_udp.port));
      // Phones burst after Wi-Fi stalls: a large receive buffer keeps those datagrams.
      udp_->set_option(asio::socket_base::receive_buffer_size(4 * 1024 * 1024));
      const int on = 1;  // kernel receive timestamps (udp_loop)
      ::setsockopt(udp_->native_handle(), SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on);
      bridge_.emplace(ioc_, resolve(ioc_, cfg_.listen.bridge_tcp));
      http_ = std::make_unique<http_server>(
          ioc_, resolve(ioc_, cfg_.listen.http), opt_.www_dir,
          http_server::handlers{
              [this] { return hub_->hello_json(); }, [this] { return hub_->metrics_text() + own_metrics(); },
              [this](std::size_t n, std::size_t frames) { hub_->set_ws_clients(n, frames); },
              [this](std::uint64_t n) { hub_->add_queue_drops(n); }, [this] { return health(); },
              [this] { ++not_allowed_http_; },
              [this](const http_server::api_request& req, http_server::api_reply reply) { api(req, std::move(reply)); },
              [this] { return hub_->history_json(); }},
          http_server::access{cfg_.listen.allow_http, cfg_.listen.token});
    } catch (const std::exception& e) {
      spdlog::error("cannot listen: {}", e.what());
      return 1;
    }
    spdlog::info("rinknavd {}: rink \"{}\", {} loops, {} decoders, {} skaters; recording to {}", RINKNAV_VERSION,
                 cfg_.rink.name, cfg_.loops.size(), cfg_.decoders.size(), cfg_.skaters.size(), recorder_->path());
    spdlog::info("listening: http/ws {}:{}, imu udp {}:{}, bridge tcp {}:{}", cfg_.listen.http.host, http_->port(),
                 cfg_.listen.imu_udp.host, udp_->local_endpoint().port(), cfg_.listen.bridge_tcp.host,
                 bridge_->local_endpoint().port());
    if (!opt_.port_file.empty()) {
      std::string ports = "{\"http\":" + std::to_string(http_->port()) +
                          ",\"imu_udp\":" + std::to_string(udp_->local_endpoint().port()) +
                          ",\"bridge_tcp\":" + std::to_string(bridge_->local_endpoint().port()) + ",\"recording\":";
      protocol::msg::append_json_string(ports, recorder_->path());
      ports += "}\n";
      // Readers never see half a file.
      if (!core::write_file_atomically(opt_.port_file, ports)) spdlog::error("cannot write {}", opt_.port_file);
    }
    supervise("udp", [this] { return udp_loop(); });
    supervise("bridge_accept", [this] { return bridge_accept_loop(); });
    for (const auto& d : cfg_.decoders)
      if (d.host) supervise("decoder:" + d.id, [this, &d] { return decoder_loop(d); });
    supervise("tick", [this] { return tick_loop(); });
    signals_.async_wait([this](boost::system::error_code ec, int sig) {
      if (ec) return;
      spdlog::info("signal {}: stopping", sig);
      stop();
    });
    ioc_.run();
    save_decoder_memory_now();
    recorder_->flush();
    spdlog::info("stopped; recording {}", recorder_->path());
    return 0;
  }

  /// /api/sessions (the list), /api/sessions/NAME/review, DELETE /api/sessions/NAME (only with
  /// listen.token: the HTTP layer has checked it by then). The review page's data.
  void api(const http_server::api_request& req, const http_server::api_reply& reply) {
    const auto error = [&](unsigned status, std::string_view what) {
      std::string body = "{\"error\":";
      protocol::msg::append_json_string(body, what);
      reply(status, body + "}");
    };
    constexpr std::string_view list = "/api/sessions", one = "/api/sessions/", review = "/review";
    const std::string_view path = req.path;
    if (path == list) {
      if (req.method != "GET") return error(405, "GET only");
      return reply(200, sessions_->list_json(recorder_->path(), cfg_.listen.token.has_value()));
    }
    if (!path.starts_with(one)) return error(404, "no such API: " + req.path);
    const auto rest = path.substr(one.size());
    if (rest.ends_with(review)) {
      if (req.method != "GET") return error(405, "GET only");
      return sessions_->review(std::string(rest.substr(0, rest.size() - review.size())), recorder_->path(), reply);
    }
    if (req.method != "DELETE") return error(405, "DELETE, or GET " + req.path + "/review");
    if (!cfg_.listen.token) return error(403, "deleting a session needs listen.token set in the config");
    switch (sessions_->remove(std::string(rest), recorder_->path())) {
      case analysis::session_catalog::removal::deleted: {
        std::string body = "{\"deleted\":";
        protocol::msg::append_json_string(body, rest);
        return reply(200, body + "}");
      }
      case analysis::session_catalog::removal::not_found: return error(404, "no session " + std::string(rest));
      case analysis::session_catalog::removal::recording: return error(409, "this session is being recorded");
      case analysis::session_catalog::removal::failed: return error(500, "cannot delete " + std::string(rest));
    }
  }

  void publish(core::message_kind kind, const std::string& skater, std::shared_ptr<const std::string> json) override {
    http_->broadcast(kind, skater, json);
    if (mqtt_) mqtt_->publish_event(kind, skater, *json);
  }
  bool wants_estimate(const std::string& skater, std::int64_t t_us) override {
    return http_->wants_estimate(skater, t_us);
  }
  void publish_estimate(const std::string& skater, std::int64_t t_us,
                        std::shared_ptr<const std::string> json) override {
    http_->broadcast_estimate(skater, t_us, json);
  }
  bool wants_frames() override { return http_->wants_frames() || mqtt_; }
  void publish_frame(const core::estimates_frame& frame) override {
    http_->broadcast_frame(frame);
    if (mqtt_) mqtt_->publish_frame(frame);
  }
  void send_to(const std::string& source, std::vector<std::uint8_t> bytes) override {
    auto it = links_.find(source);
    if (it != links_.end()) it->second->send(std::move(bytes));
  }

 private:
  void stop() {
    stopping_ = true;
    boost::system::error_code ec;
    if (udp_) udp_->close(ec);
    if (bridge_) bridge_->close(ec);
    tick_.cancel();
    for (auto& [_, l] : links_) l->socket.close(ec);
    for (auto* t : backoff_timers_) t->cancel();
    if (http_) http_->close();
    recorder_->flush();
    ioc_.stop();  // sessions still in flight are dropped; all inputs are already recorded
  }

  /// Runs a loop for the daemon's life: one that throws or ends is logged and started again
  /// (0.1 s, doubling to 5 s), counted, and reported by /healthz while it is down.
  template <typename Make>
  void supervise(std::string name, Make make) {
    tasks_[name];
    asio::co_spawn(
        ioc_,
        [this, name, make]() -> awaitable<void> {
          asio::steady_timer backoff(ioc_);
          backoff_timers_.push_back(&backoff);
          auto delay = std::chrono::milliseconds(100);
          while (!stopping_) {
            tasks_[name].running = true;
            std::string why = "ended";
            try {
              co_await make();
            } catch (const std::exception& e) {
              why = e.what();
            }
            tasks_[name].running = false;
            if (stopping_) break;
            ++tasks_[name].restarts;
            spdlog::error("{} loop {}; restarting in {} ms", name, why, delay.count());
            backoff.expires_after(delay);
            boost::system::error_code ec;
            co_await backoff.async_wait(asio::redirect_error(use_awaitable, ec));
            delay = std::min(delay * 2, std::chrono::milliseconds(5000));
          }
          std::erase(backoff_timers_, &backoff);
        },
        asio::detached);
  }

  std::pair<bool, std::string> health() const {
    bool ok = recorder_->ok();
    std::string body = "{\"tasks\":{";
    bool first = true;
    for (const auto& [name, t] : tasks_) {
      ok = ok && t.running;
      if (!first) body += ',';
      protocol::msg::append_json_string(body, name);
      body += std::string(":{\"running\":") + (t.running ? "true" : "false") +
              ",\"restarts\":" + std::to_string(t.restarts) + "}";
      first = false;
    }
    body += "},\"recording\":";
    body += recorder_->ok() ? "\"ok\"" : "\"failing\"";
    body += ",\"decoders\":{";
    first = true;
    for (const auto& [id, connected] : hub_->decoder_links()) {
      std::string key;
      protocol::msg::append_json_string(key, id);
      body += (first ? "" : ",") + key + ":" + (connected ? "\"connected\"" : "\"not connected\"");
      first = false;
    }
    body += "},\"wall_clock_step_s\":" + std::to_string(static_cast<double>(wall_clock_step().first) / 1e6);
    body += ",\"status\":";
    body += ok ? "\"ok\"}\n" : "\"degraded\"}\n";
    return {ok, body};
  }

  template <typename Awaitable>
  void spawn(Awaitable&& a) {
    asio::co_spawn(ioc_, std::forward<Awaitable>(a), [](std::exception_ptr e) {
      if (!e) return;
      try {
        std::rethrow_exception(e);
      } catch (const std::exception& ex) {
        spdlog::error("task ended: {}", ex.what());
      }
    });
  }

  /// Datagrams in batches (recvmmsg, up to 64 a system call) once the socket is readable; each
  /// timed by the kernel's receive timestamp, so its arrival is when it reached the machine,
  /// not when the daemon got to it, and the ingest-to-publish metric covers the socket queue.
  awaitable<void> udp_loop() {
    constexpr std::size_t batch = 64;
    // 64 KiB each: the largest UDP payload (SensorLog records are ~0.4–2 KiB). Pages are
    // touched only as far as datagrams fill them.
    std::vector<std::uint8_t> bufs(batch * 65536);
    std::array<mmsghdr, batch> msgs{};
    std::array<iovec, batch> iov{};
    std::array<sockaddr_storage, batch> names{};
    std::array<std::array<char, CMSG_SPACE(sizeof(timespec))>, batch> control{};
    const int fd = udp_->native_handle();
    while (!stopping_) {
      boost::system::error_code ec;
      co_await udp_->async_wait(udp::socket::wait_read, asio::redirect_error(use_awaitable, ec));
      if (ec) {
        if (stopping_) co_return;
        continue;
      }
      for (;;) {  // drain what is queued, then wait again
        for (std::size_t k = 0; k < batch; ++k) {
          iov[k] = {bufs.data() + k * 65536, 65536};
          auto& h = msgs[k].msg_hdr;
          h.msg_name = &names[k];
          h.msg_namelen = sizeof names[k];
          h.msg_iov = &iov[k];
          h.msg_iovlen = 1;
          h.msg_control = control[k].data();
          h.msg_controllen = control[k].size();
          h.msg_flags = 0;
        }
        const int n = ::recvmmsg(fd, msgs.data(), batch, MSG_DONTWAIT, nullptr);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) break;  // EAGAIN: the queue is empty
        const std::int64_t batch_utc_us = utc_now_us();
        const std::int64_t batch_rt_ns = realtime_ns();
        for (int k = 0; k < n; ++k) {
          auto& h = msgs[static_cast<std::size_t>(k)].msg_hdr;
          const auto from = endpoint_of(names[static_cast<std::size_t>(k)], h.msg_namelen);
          if (!allowed(cfg_.listen.allow_imu_udp, from.address())) {
            ++not_allowed_udp_;  // not recorded either: an open port's junk must not fill the disk
            continue;
          }
          ++udp_datagrams_;
          // Its wait in the socket queue: 0 without a kernel timestamp, or if it says under 0 or
          // over 1 s (the system clock was set in between: arrivals must not move with it).
          std::int64_t received_rt_ns = kernel_timestamp_ns(h).value_or(batch_rt_ns);
          if (batch_rt_ns - received_rt_ns < 0 || batch_rt_ns - received_rt_ns > 1'000'000'000)
            received_rt_ns = batch_rt_ns;
          const std::int64_t queued_us = (batch_rt_ns - received_rt_ns) / 1000;
          hub_->on_udp(batch_utc_us - queued_us, udp_source_name(from),
                       {bufs.data() + static_cast<std::size_t>(k) * 65536, msgs[static_cast<std::size_t>(k)].msg_len});
          ingest_to_publish_.observe(static_cast<double>(realtime_ns() - received_rt_ns) * 1e-9);
        }
        if (static_cast<std::size_t>(n) < batch) break;
      }
    }
  }

  static std::int64_t realtime_ns() {
    timespec ts{};
    ::clock_gettime(CLOCK_REALTIME, &ts);
    return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
  }
  /// SO_TIMESTAMPNS: the kernel's CLOCK_REALTIME at the datagram's arrival.
  static std::optional<std::int64_t> kernel_timestamp_ns(msghdr& h) {
    for (cmsghdr* c = CMSG_FIRSTHDR(&h); c; c = CMSG_NXTHDR(&h, c))
      if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SCM_TIMESTAMPNS) {
        timespec ts{};
        std::memcpy(&ts, CMSG_DATA(c), sizeof ts);
        return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
      }
    return std::nullopt;
  }
  static udp::endpoint endpoint_of(const sockaddr_storage& a, socklen_t len) {
    udp::endpoint e;
    std::memcpy(e.data(), &a, std::min<std::size_t>(len, sizeof(sockaddr_storage)));
    e.resize(len);
    return e;
  }
  /// "udp:IP:PORT", built once per sender (a phone sends 100 a second), not per datagram.
  const std::string& udp_source_name(const udp::endpoint& from) {
    auto it = udp_names_.find(from);
    if (it != udp_names_.end()) return it->second;
    if (udp_names_.size() >= 4096) udp_names_.clear();  // junk from many ports must not grow it
    return udp_names_.emplace(from, source_name("udp", from.address(), from.port())).first->second;
  }

  /// Reads a link until it drops; a dialed decoder's (silence given) is cut when it has sent
  /// nothing for that long.
  awaitable<void> read_link(std::shared_ptr<tcp_link> link, std::string source,
                            std::optional<std::chrono::milliseconds> silence = std::nullopt,
                            std::vector<std::uint8_t> first_bytes = {}) {
    std::array<std::uint8_t, 4096> buf;
    links_[source] = link;
    set_keepalive(link->socket);
    hub_->on_tcp_open(utc_now_us(), source);
    if (silence) spawn(watch_link(link, source, *silence));
    if (!first_bytes.empty()) hub_->on_tcp_data(utc_now_us(), source, first_bytes);
    for (;;) {
      boost::system::error_code ec;
      const auto n = co_await link->socket.async_read_some(asio::buffer(buf), asio::redirect_error(use_awaitable, ec));
      if (ec) break;
      link->last_rx = std::chrono::steady_clock::now();
      hub_->on_tcp_data(utc_now_us(), source, {buf.data(), n});
    }
    link->ended = true;
    links_.erase(source);
    if (!stopping_) hub_->on_tcp_close(utc_now_us(), source);
  }

  std::string own_metrics() const {
    std::string o =
        "# HELP rinknav_silent_links_cut_total Dialed decoder links cut after silence_s without a byte (no FIN "
        "seen).\n# TYPE rinknav_silent_links_cut_total counter\nrinknav_silent_links_cut_total " +
        std::to_string(silent_links_cut_) + "\n";
    o += "# HELP rinknav_not_allowed_total Connections and datagrams from outside listen.allow, dropped unrecorded.\n"
         "# TYPE rinknav_not_allowed_total counter\n";
    o += "rinknav_not_allowed_total{port=\"http\"} " + std::to_string(not_allowed_http_) + "\n";
    o += "rinknav_not_allowed_total{port=\"imu_udp\"} " + std::to_string(not_allowed_udp_) + "\n";
    o += "rinknav_not_allowed_total{port=\"bridge_tcp\"} " + std::to_string(not_allowed_bridge_) + "\n";
    o += "# HELP rinknav_udp_datagrams_total Datagrams taken from the IMU port (within listen.allow).\n"
         "# TYPE rinknav_udp_datagrams_total counter\nrinknav_udp_datagrams_total " +
         std::to_string(udp_datagrams_) + "\n";
    ingest_to_publish_.append_text(o, "rinknav_ingest_to_publish_seconds",
                                   "From a datagram's arrival at the machine (kernel timestamp) to the end of its "
                                   "processing, when the estimate it gives is published.");
    const auto [step_us, steps] = wall_clock_step();
    o += "# HELP rinknav_wall_clock_step_seconds The system clock minus the daemon's (monotonic) one while they differ "
         "by over 1 s: the system clock was set, and the daemon keeps its own time.\n"
         "# TYPE rinknav_wall_clock_step_seconds gauge\nrinknav_wall_clock_step_seconds " +
         std::to_string(static_cast<double>(step_us) / 1e6) + "\n";
    o += "# HELP rinknav_wall_clock_steps_total Times the system clock was seen set away from the daemon's.\n"
         "# TYPE rinknav_wall_clock_steps_total counter\nrinknav_wall_clock_steps_total " +
         std::to_string(steps) + "\n";
    o += "# HELP rinknav_recordings_deleted_total Session files deleted by retention (record_keep_gb, "
         "record_keep_days).\n# TYPE rinknav_recordings_deleted_total counter\nrinknav_recordings_deleted_total " +
         std::to_string(recordings_deleted_) + "\n";
    o += "# HELP rinknav_bridge_refused_total Bridge links closed before their first record, by reason.\n"
         "# TYPE rinknav_bridge_refused_total counter\n";
    for (const auto& [why, n] : bridge_refused_)
      o += "rinknav_bridge_refused_total{reason=\"" + why + "\"} " + std::to_string(n) + "\n";
    if (mqtt_) o += mqtt_->metrics();
    return o;
  }

  awaitable<void> watch_link(std::shared_ptr<tcp_link> link, std::string source, std::chrono::milliseconds silence) {
    asio::steady_timer t(ioc_);
    while (!link->ended && !stopping_) {
      t.expires_after(std::min(silence / 4, std::chrono::milliseconds(1000)));
      boost::system::error_code ec;
      co_await t.async_wait(asio::redirect_error(use_awaitable, ec));
      if (link->ended || stopping_) co_return;
      if (std::chrono::steady_clock::now() - link->last_rx > silence) {
        spdlog::warn("{}: nothing for {} s (no STATUS): link cut, redialing", source, silence.count() / 1000.0);
        ++silent_links_cut_;
        link->socket.close(ec);
        co_return;
      }
    }
  }

  awaitable<void> bridge_accept_loop() {
    while (!stopping_) {
      boost::system::error_code ec;
      tcp::socket s = co_await bridge_->async_accept(asio::redirect_error(use_awaitable, ec));
      if (ec) {
        if (stopping_) co_return;
        continue;
      }
      const auto remote = s.remote_endpoint(ec);
      if (ec) continue;
      if (!allowed(cfg_.listen.allow_bridge_tcp, remote.address())) {
        ++not_allowed_bridge_;
        s.close(ec);
        continue;
      }
      // A timing PC has one bridge (two while one restarts); idle links must not fill the port.
      if (bridge_links_->total >= max_bridge_links ||
          bridge_links_->by_address[remote.address()] >= max_bridge_links_per_address) {
        ++bridge_refused_["too_many"];
        s.close(ec);
        continue;
      }
      spawn(bridge_link(std::make_shared<tcp_link>(std::move(s)), remote.address(),
                        source_name("bridge", remote.address(), remote.port())));
    }
  }

  /// A bridge's link: its hello first (required with listen.token, taken off without), then
  /// what follows goes to the hub. A link refused never reaches the hub or the recording.
  awaitable<void> bridge_link(std::shared_ptr<tcp_link> link, asio::ip::address address, std::string source) {
    ++bridge_links_->total;
    ++bridge_links_->by_address[address];
    // Counted until this link ends, however it ends (also when the io_context destroys the
    // coroutine after the daemon's members: the counts live as long as the last link).
    const auto release = std::shared_ptr<void>(nullptr, [counts = bridge_links_, address](void*) {
      --counts->total;
      if (--counts->by_address[address] == 0) counts->by_address.erase(address);
    });
    std::vector<std::uint8_t> head;
    protocol::bridge_hello hello;
    protocol::errc st = protocol::errc::need_more;
    std::size_t hello_bytes = 0;
    // The first bytes: a hello at once when a token is asked; else a decoder's STATUS within
    // seconds of the bridge reaching it. A link that says nothing holds a slot for nothing.
    asio::steady_timer deadline(ioc_);
    deadline.expires_after(cfg_.listen.token ? bridge_hello_timeout : bridge_first_bytes_timeout);
    deadline.async_wait([link](boost::system::error_code e) {
      if (!e) link->socket.close(e);  // the read below ends
    });
    while (st == protocol::errc::need_more) {
      std::array<std::uint8_t, protocol::max_bridge_hello_bytes> buf;
      boost::system::error_code ec;
      const auto n = co_await link->socket.async_read_some(asio::buffer(buf), asio::redirect_error(use_awaitable, ec));
      if (ec) {
        ++bridge_refused_[std::string(cfg_.listen.token ? "no_hello" : "silent")];
        co_return;  // gone, or silent too long, before saying anything (nothing to record)
      }
      head.insert(head.end(), buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(n));
      hello_bytes = protocol::parse_bridge_hello(head, hello, st);
    }
    deadline.cancel();
    if (cfg_.listen.token && (st != protocol::errc::ok || !token_matches(*cfg_.listen.token, hello.token))) {
      const char* why = st == protocol::errc::ok ? "bad_token" : "no_hello";
      ++bridge_refused_[why];
      spdlog::warn("{}: refused ({}): listen.token is set", source, why);
      boost::system::error_code ec;
      link->socket.close(ec);
      co_return;
    }
    if (st != protocol::errc::ok && st != protocol::errc::unknown_format) {
      ++bridge_refused_[std::string(protocol::errc_name(st))];  // a hello cut off or with control bytes
      boost::system::error_code ec;
      link->socket.close(ec);
      co_return;
    }
    head.erase(head.begin(), head.begin() + static_cast<std::ptrdiff_t>(hello_bytes));
    link->wants_acks = hello.acks;
    co_await read_link(link, source, std::nullopt, std::move(head));
  }

  /// Dials a decoder (a TCP server on 5403 with at most 4 clients), reads until the link
  /// drops, and redials with exponential backoff 0.5 s → 10 s (reset after a good link).
  awaitable<void> decoder_loop(const config::decoder_config& d) {
    asio::steady_timer backoff(ioc_);
    backoff_timers_.push_back(&backoff);
    auto delay = std::chrono::milliseconds(500);
    const std::string source = "decoder:" + d.id;
    while (!stopping_) {
      boost::system::error_code ec;
      tcp::resolver resolver(ioc_);
      auto endpoints =
          co_await resolver.async_resolve(*d.host, std::to_string(d.port), asio::redirect_error(use_awaitable, ec));
      if (!ec) {
        tcp::socket s(ioc_);
        asio::steady_timer give_up(ioc_);
        give_up.expires_after(connect_timeout);
        give_up.async_wait([&s](boost::system::error_code e) {
          boost::system::error_code ignored;
          if (!e) s.close(ignored);  // the connect completes with operation_aborted
        });
        co_await asio::async_connect(s, endpoints, asio::redirect_error(use_awaitable, ec));
        give_up.cancel();
        if (!ec) {
          s.set_option(tcp::no_delay(true), ec);
          delay = std::chrono::milliseconds(500);
          const auto silence = std::chrono::milliseconds(static_cast<std::int64_t>(d.silence_s * 1000));
          co_await read_link(std::make_shared<tcp_link>(std::move(s)), source, silence);
          if (stopping_) break;
        }
      }
      if (ec && !stopping_)
        spdlog::debug("decoder {} ({}:{}): {}; retry in {} ms", d.id, *d.host, d.port, ec.message(), delay.count());
      backoff.expires_after(delay);
      co_await backoff.async_wait(asio::redirect_error(use_awaitable, ec));
      delay = std::min(delay * 2, std::chrono::milliseconds(10000));
    }
    std::erase(backoff_timers_, &backoff);
  }

  awaitable<void> tick_loop() {
    auto next_save = std::chrono::steady_clock::now();
    while (!stopping_) {
      tick_.expires_after(std::chrono::milliseconds(20));  // frames at 25 Hz even without input
      boost::system::error_code ec;
      co_await tick_.async_wait(asio::redirect_error(use_awaitable, ec));
      if (stopping_) co_return;
      hub_->advance_to(utc_now_us());
      if (std::chrono::steady_clock::now() >= next_save) {
        save_decoder_memory();
        next_save += std::chrono::seconds(1);
        if (++seconds_since_prune_ >= prune_every_s) prune_recordings();
      }
    }
  }

  /// The decoders' memory (last passing numbers, recent passings) outlives the daemon in
  /// record_dir/decoders.state.json: after a restart a bridge's replay is no second
  /// publication, and a dialed decoder's downtime is asked for by RESEND.
  std::string decoder_memory_path() const { return cfg_.record_dir + "/decoders.state.json"; }
  void restore_decoder_memory() {
    std::error_code ec;
    const auto kind = std::filesystem::status(decoder_memory_path(), ec).type();
    if (kind == std::filesystem::file_type::not_found) return;  // a first start
    std::string text, error;
    std::ifstream in(decoder_memory_path(), std::ios::binary);
    if (kind != std::filesystem::file_type::regular || !in)
      error = "not a file that can be read";
    else
      try {
        text.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
      } catch (const std::exception& e) {
        error = e.what();
      }
    if (!error.empty() || !hub_->restore_decoder_memory(utc_now_us(), text, error))
      spdlog::error("{}: {}; starting without it (passings replayed by a bridge may be published again)",
                    decoder_memory_path(), error);
    saved_memory_version_ = hub_->decoder_memory_version();
  }
  /// Retention (record_keep_gb, record_keep_days): at start and every few minutes.
  void prune_recordings() {
    seconds_since_prune_ = 0;
    const auto keep_bytes = static_cast<std::uint64_t>(cfg_.record_keep_gb * 1e9);
    const auto keep_age_us = static_cast<std::int64_t>(cfg_.record_keep_days * 86400e6);
    for (const auto& f : core::prune_recordings(cfg_.record_dir, keep_bytes, keep_age_us, recorder_->path())) {
      spdlog::info("recording {} deleted (record_keep_gb {}, record_keep_days {})", f, cfg_.record_keep_gb,
                   cfg_.record_keep_days);
      ++recordings_deleted_;
    }
  }
  /// Once the decoders' memory is on disk (a restart keeps what is acknowledged) and the
  /// recording written: each bridge that asked is told how many of its passings are kept, as
  /// many as the memory saved holds (`taken`, counted when it was made). Nothing while the
  /// memory cannot be saved: the bridge then keeps them to resend.
  void acknowledge_bridges(const std::map<std::string, std::uint64_t>& taken_by_source) {
    if (memory_save_failed_) return;
    bool flushed = false;
    for (const auto& [source, link] : links_) {
      if (!link->wants_acks) continue;
      const auto it = taken_by_source.find(source);
      if (it == taken_by_source.end()) continue;
      const auto taken = it->second;
      if (taken <= link->passings_acked) continue;
      if (!flushed) recorder_->flush();
      flushed = true;
      link->passings_acked = taken;
      const auto line = protocol::encode_bridge_ack(taken);
      link->send({line.begin(), line.end()});
    }
  }
  /// The passings each bridge link has had taken, now.
  std::map<std::string, std::uint64_t> passings_taken_by_link() const {
    std::map<std::string, std::uint64_t> taken;
    for (const auto& [source, link] : links_)
      if (link->wants_acks) taken[source] = hub_->passings_taken(source);
    return taken;
  }
  /// Each second: the decoders' memory, if it changed, saved on the saver's thread (its fsync
  /// off this one), the bridges acknowledged when it is on disk; unchanged, they are at once.
  void save_decoder_memory() {
    if (memory_saving_) return;  // acknowledged when that one is done
    const auto version = hub_->decoder_memory_version();
    auto taken = passings_taken_by_link();
    if (version == saved_memory_version_) return acknowledge_bridges(taken);
    memory_saving_ = true;
    saver_.save(decoder_memory_path(), hub_->decoder_memory_json(),
                [this, version, taken = std::move(taken)](bool ok) mutable {
                  asio::post(ioc_, [this, version, ok, taken = std::move(taken)] {
                    memory_saving_ = false;
                    memory_saved(version, ok);
                    acknowledge_bridges(taken);
                  });
                });
  }
  void memory_saved(std::uint64_t version, bool ok) {
    if (ok) {
      saved_memory_version_ = version;
      memory_save_failed_ = false;
    } else if (!memory_save_failed_) {
      spdlog::error("{}: cannot write it; a restart may publish a bridge's replay again", decoder_memory_path());
      memory_save_failed_ = true;
    }
  }
  /// At the end, on this thread: the memory as it is, once any save under way is done.
  void save_decoder_memory_now() {
    saver_.wait_idle();
    const auto version = hub_->decoder_memory_version();
    if (version != saved_memory_version_)
      memory_saved(version, core::write_file_atomically(decoder_memory_path(), hub_->decoder_memory_json()));
  }

  const config::config& cfg_;
  daemon_options opt_;
  asio::io_context ioc_{1};
  core::file_saver saver_;  ///< after ioc_: stopped (its saves done) before it goes
  bool memory_saving_ = false;
  asio::signal_set signals_;
  asio::steady_timer tick_;
  std::optional<udp::socket> udp_;
  std::optional<tcp::acceptor> bridge_;
  std::unique_ptr<http_server> http_;
  std::unique_ptr<core::recorder> recorder_;
  std::unique_ptr<core::hub> hub_;
  std::map<std::string, std::shared_ptr<tcp_link>> links_;
  std::vector<asio::steady_timer*> backoff_timers_;
  std::uint64_t silent_links_cut_ = 0;
  std::uint64_t saved_memory_version_ = 0;
  static constexpr int prune_every_s = 300;
  int seconds_since_prune_ = 0;
  std::uint64_t recordings_deleted_ = 0;
  bool memory_save_failed_ = false;
  std::uint64_t not_allowed_http_ = 0, not_allowed_udp_ = 0, not_allowed_bridge_ = 0;
  std::uint64_t udp_datagrams_ = 0;
  std::unique_ptr<mqtt_output> mqtt_;  ///< config mqtt, if given
  std::map<udp::endpoint, std::string> udp_names_;
  core::latency_histogram ingest_to_publish_;
  std::map<std::string, std::uint64_t> bridge_refused_;
  struct link_counts {
    std::size_t total = 0;
    std::map<asio::ip::address, std::size_t> by_address;
  };
  std::shared_ptr<link_counts> bridge_links_ = std::make_shared<link_counts>();
  struct task_state {
    bool running = false;
    std::uint64_t restarts = 0;
  };
  std::map<std::string, task_state> tasks_;  ///< the supervised loops, for /healthz
  bool stopping_ = false;
  /// record_dir for /review (declared last: its thread stops before the rest goes).
  std::unique_ptr<analysis::session_catalog> sessions_;
};

}  // namespace

int run_daemon(const config::config& cfg, const daemon_options& opt) {
  daemon d(cfg, opt);
  return d.run();
}

}  // namespace rinknav::net
