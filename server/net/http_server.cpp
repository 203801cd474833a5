// The only translation unit with Beast (STYLE.md §9). One io_context thread runs everything,
// so sessions need no strands; shared_ptr + weak_ptr keep lifetimes right (Beast chat-multi).
#include "server/net/http_server.hpp"

#include <spdlog/spdlog.h>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#include <array>
#include <deque>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <set>
#include <sstream>
#include <unordered_map>

#include "protocol/messages.hpp"
#include "server/net/access.hpp"
#include "server/net/send_queue.hpp"
#include "server/net/static_files.hpp"

namespace rinknav::net {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;

namespace {

/// Frames come from the hub at 25 Hz (core::hub::frame_every_us); a client asks for that or less.
constexpr double max_frame_rate_hz = 1e6 / static_cast<double>(core::hub::frame_every_us);
constexpr std::size_t queue_soft_cap = 256;   ///< estimates and frames beyond this drop older ones
constexpr std::size_t queue_hard_cap = 4096;  ///< events beyond this: the client is gone
constexpr std::size_t queue_max_frames = 4;   ///< frames waiting beyond this drop the oldest (0.16 s)
constexpr auto stall_limit = std::chrono::seconds(10);
/// Kernel send buffer per dashboard: seconds of a full arena's estimates. Linux would grow it
/// to 4 MB for a client that stopped reading, minutes of data before the stall is noticed.
constexpr int ws_send_buffer_bytes = 128 * 1024;
/// A dashboard sends subscribe requests of a few hundred bytes; Beast's default is 16 MiB.
constexpr std::size_t ws_read_message_max = 4096;
/// Connections to the HTTP port (pages, metrics, WebSockets): a rink has tens of tablets; a
/// coach's tablets behind one NAT share an address.
constexpr std::size_t max_connections = 256;
constexpr std::size_t max_connections_per_address = 32;
/// After an accept error (EMFILE: out of descriptors) wait before the next, not spin.
constexpr auto accept_error_backoff = std::chrono::milliseconds(100);
}  // namespace

class ws_session;

struct http_server::impl : std::enable_shared_from_this<impl> {
  asio::io_context& ioc;
  tcp::acceptor acceptor;
  std::string www;
  handlers h;
  std::map<ws_session*, std::weak_ptr<ws_session>> weak;  ///< the live sessions
  /// Sessions by mode (recounted when one joins, leaves or subscribes anew).
  std::size_t estimate_sessions = 0, frame_sessions = 0;
  /// Per skater: when a session next wants one of its estimates, and the last time offered
  /// (earlier than that: time went back, offer again). Cleared when subscriptions change.
  struct estimate_due {
    std::int64_t at_us = 0;
    std::int64_t last_t_us = 0;
  };
  std::unordered_map<std::string, estimate_due> due_by_skater;
  void subscriptions_changed();
  std::map<asio::ip::address, std::size_t> connections_by_address;
  std::size_t connections = 0;
  std::uint64_t refused_connections = 0;
  std::uint64_t ws_too_big = 0, ws_binary = 0, ws_bad_request = 0;
  bool closed = false;

  /// The HTTP port's own counters, after the hub's in /metrics.
  std::string own_metrics() const {
    std::string o;
    o += "# HELP rinknav_http_refused_connections_total Connections closed at accept: over the total or per-address "
         "cap.\n";
    o += "# TYPE rinknav_http_refused_connections_total counter\n";
    o += "rinknav_http_refused_connections_total " + std::to_string(refused_connections) + "\n";
    o += "# HELP rinknav_websocket_rejected_total Client messages refused, by reason (too_big and binary close the "
         "connection).\n";
    o += "# TYPE rinknav_websocket_rejected_total counter\n";
    o += "rinknav_websocket_rejected_total{reason=\"too_big\"} " + std::to_string(ws_too_big) + "\n";
    o += "rinknav_websocket_rejected_total{reason=\"binary\"} " + std::to_string(ws_binary) + "\n";
    o += "rinknav_websocket_rejected_total{reason=\"bad_request\"} " + std::to_string(ws_bad_request) + "\n";
    o += "rinknav_websocket_rejected_total{reason=\"token\"} " + std::to_string(ws_bad_token) + "\n";
    o += "# HELP rinknav_api_rejected_total /api requests refused for want of the token (listen.token).\n";
    o += "# TYPE rinknav_api_rejected_total counter\n";
    o += "rinknav_api_rejected_total " + std::to_string(api_bad_token) + "\n";
    return o;
  }

  impl(asio::io_context& io, const tcp::endpoint& at, std::string dir, handlers hh, access a)
      : ioc(io), acceptor(io, at), www(std::move(dir)), h(std::move(hh)), rules(std::move(a)) {}
  access rules;
  std::uint64_t ws_bad_token = 0, api_bad_token = 0;
  awaitable<void> accept_loop();
  void joined(const std::shared_ptr<ws_session>& s);
  void left(ws_session* s);
};

/// One dashboard connection: a reader (subscribe requests), a writer draining a bounded
/// queue (one pending write per stream, beast#147), and a stall watchdog.
class ws_session : public std::enable_shared_from_this<ws_session> {
 public:
  ws_session(tcp::socket socket, std::shared_ptr<http_server::impl> server)
      : ws_(std::move(socket)), server_(std::move(server)), wake_(ws_.get_executor()), watchdog_(ws_.get_executor()) {
    wake_.expires_at(std::chrono::steady_clock::time_point::max());
  }

  awaitable<void> run(http::request<http::string_body> req) {
    auto self = shared_from_this();
    ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
    ws_.read_message_max(ws_read_message_max);  // larger: Beast closes with 1009 (too big)
    ws_.auto_fragment(false);                   // a frame of every skater is one WebSocket frame, one write
    beast::error_code ec;
    beast::get_lowest_layer(ws_).socket().set_option(asio::socket_base::send_buffer_size(ws_send_buffer_bytes), ec);
    co_await ws_.async_accept(req, asio::redirect_error(use_awaitable, ec));
    if (ec) co_return;
    server_->joined(self);
    enqueue_event(std::make_shared<const std::string>(server_->h.hello()));
    if (server_->h.history) enqueue_event(std::make_shared<const std::string>(server_->h.history()));
    asio::co_spawn(
        ws_.get_executor(), [self] { return self->writer(); }, asio::detached);
    asio::co_spawn(
        ws_.get_executor(), [self] { return self->watchdog(); }, asio::detached);
    co_await reader();
    close();
  }

  /// Events: every client. One taking frames gets them in its next frame, in order, not a
  /// message each: at 500 skaters that is ~200 writes a second to every dashboard, a fifth of
  /// the daemon's time (issue #19).
  void offer_event(const send_queue::text& json) {
    if (closed_) return;
    if (!sub_.frames) {
      enqueue_event(json);
    } else if (!queue_.hold_event(json)) {
      spdlog::warn("websocket client: {} events held for its frames, closing it", queue_.held_events());
      close();
    }
  }

  bool takes_frames() const noexcept { return sub_.frames; }

  /// An estimate one by one: the subscription's skaters at up to rate_hz, on a grid of
  /// estimate time. Returns the estimate time from which this session wants the skater's
  /// next (max: never).
  std::int64_t offer_estimate(const std::string& skater, std::int64_t t_us,
                              const std::shared_ptr<const std::string>& json) {
    constexpr auto never = std::numeric_limits<std::int64_t>::max();
    if (closed_ || sub_.frames) return never;
    if (!sub_.all_skaters && std::find(sub_.skaters.begin(), sub_.skaters.end(), skater) == sub_.skaters.end())
      return never;
    std::int64_t next_us = t_us;  // rate 0: every one
    if (sub_.rate_hz > 0) {
      const auto period_us = static_cast<std::int64_t>(1e6 / sub_.rate_hz);
      const std::int64_t slot = t_us / period_us;
      next_us = (slot + 1) * period_us;
      auto [it, fresh] = last_slot_.try_emplace(skater, slot);
      if (!fresh && it->second == slot) return next_us;
      it->second = slot;
    }
    if (const auto dropped = queue_.push_estimate(skater, json)) server_->h.on_drops(dropped);
    wake_.cancel_one();
    return next_us;
  }

  /// A frame queued, if this session takes frames and one is due at its rate (all its skaters'
  /// estimates in one message; a subset rebuilt from the frame's parts). Returns whether one
  /// was: the writer is woken by wake(), in turn with the other sessions.
  bool queue_frame(const core::estimates_frame& f) {
    if (closed_ || !sub_.frames) return false;
    const double rate_hz = sub_.rate_hz <= 0 ? max_frame_rate_hz : std::min(sub_.rate_hz, max_frame_rate_hz);
    const std::int64_t slot = f.t_us / static_cast<std::int64_t>(1e6 / rate_hz);
    if (slot == last_frame_slot_) return false;
    last_frame_slot_ = slot;
    auto json = f.json;
    if (!sub_.all_skaters) {
      std::vector<std::string_view> mine;
      for (const auto& [id, one] : f.estimates)
        if (std::find(sub_.skaters.begin(), sub_.skaters.end(), *id) != sub_.skaters.end()) mine.emplace_back(*one);
      std::string out;
      protocol::msg::write_estimates_frame(out, static_cast<double>(f.t_us) / 1e6, mine);
      json = std::make_shared<const std::string>(std::move(out));
    }
    if (const auto dropped = queue_.push_frame(std::move(json))) server_->h.on_drops(dropped);
    return true;
  }

  void wake() { wake_.cancel_one(); }

  void close() {
    if (closed_) return;
    closed_ = true;
    wake_.cancel();
    watchdog_.cancel();
    beast::error_code ec;
    beast::get_lowest_layer(ws_).socket().close(ec);
    server_->left(this);
  }

 private:
  void enqueue_event(const send_queue::text& json) {
    if (!queue_.push_event(json)) {
      spdlog::warn("websocket client: {} messages queued, closing it", queue_.size());
      close();
      return;
    }
    wake_.cancel_one();
  }

  awaitable<void> reader() {
    beast::flat_buffer buffer;
    for (;;) {
      beast::error_code ec;
      buffer.clear();
      co_await ws_.async_read(buffer, asio::redirect_error(use_awaitable, ec));
      if (ec) {
        if (ec == websocket::error::message_too_big) {
          ++server_->ws_too_big;
          spdlog::info("websocket client sent over 4 KiB, closed");
        }
        co_return;
      }
      if (!ws_.got_text()) {  // the protocol is JSON text: a binary frame is no request of ours
        ++server_->ws_binary;
        spdlog::info("websocket client sent a binary message, closed");
        co_await ws_.async_close(websocket::close_code::unknown_data, asio::redirect_error(use_awaitable, ec));
        co_return;
      }
      const auto text = beast::buffers_to_string(buffer.data());
      protocol::msg::subscribe s;
      if (protocol::msg::parse_subscribe(text, s) == protocol::errc::ok) {
        sub_ = std::move(s);
        if (!sub_.frames) {  // the events held for a frame go as messages now
          queue_.release_held();
          wake_.cancel_one();
        }
        last_slot_.clear();
        last_frame_slot_ = -1;
        server_->subscriptions_changed();
      } else {
        ++server_->ws_bad_request;
        spdlog::info("websocket client sent an unusable message ({} bytes), ignored", text.size());
      }
    }
  }

  awaitable<void> writer() {
    auto self = shared_from_this();
    while (!closed_) {
      if (queue_.empty()) {
        beast::error_code ec;
        co_await wake_.async_wait(asio::redirect_error(use_awaitable, ec));
        continue;
      }
      const auto e = queue_.pop();
      beast::error_code ec;
      ws_.text(true);
      if (e.events.empty()) {
        co_await ws_.async_write(asio::buffer(*e.json), asio::redirect_error(use_awaitable, ec));
      } else {  // the frame shared by every client, its last byte replaced by this client's events
        std::string tail;
        protocol::msg::write_frame_events_tail(tail, e.events);
        co_await ws_.async_write(
            std::array<asio::const_buffer, 2>{asio::buffer(e.json->data(), e.json->size() - 1), asio::buffer(tail)},
            asio::redirect_error(use_awaitable, ec));
      }
      if (ec) {
        close();
        co_return;
      }
      last_write_done_ = std::chrono::steady_clock::now();
    }
  }

  /// A client that has had data waiting for 10 s without a write completing is closed, so a
  /// stalled tablet cannot hold memory or a socket.
  awaitable<void> watchdog() {
    auto self = shared_from_this();
    while (!closed_) {
      watchdog_.expires_after(std::chrono::seconds(1));
      beast::error_code ec;
      co_await watchdog_.async_wait(asio::redirect_error(use_awaitable, ec));
      if (closed_) co_return;
      if (!queue_.empty() && std::chrono::steady_clock::now() - last_write_done_ > stall_limit) {
        spdlog::warn("websocket client stalled for {} s, closing it", stall_limit.count());
        close();
      }
      if (queue_.empty()) last_write_done_ = std::chrono::steady_clock::now();
    }
  }

  websocket::stream<beast::tcp_stream> ws_;
  std::shared_ptr<http_server::impl> server_;
  asio::steady_timer wake_;
  asio::steady_timer watchdog_;
  send_queue queue_{queue_soft_cap, queue_hard_cap, queue_max_frames};
  protocol::msg::subscribe sub_;
  std::unordered_map<std::string, std::int64_t> last_slot_;  ///< per skater: the rate grid slot last sent
  std::int64_t last_frame_slot_ = -1;
  std::chrono::steady_clock::time_point last_write_done_ = std::chrono::steady_clock::now();
  bool closed_ = false;
};

void http_server::impl::joined(const std::shared_ptr<ws_session>& s) {
  weak[s.get()] = s;
  subscriptions_changed();
}

void http_server::impl::subscriptions_changed() {
  estimate_sessions = frame_sessions = 0;
  for (auto& [p, w] : weak)
    if (auto s = w.lock()) ++(s->takes_frames() ? frame_sessions : estimate_sessions);
  due_by_skater.clear();
  h.on_clients(weak.size(), frame_sessions);
}

void http_server::impl::left(ws_session* s) {
  weak.erase(s);
  subscriptions_changed();
}

namespace {

template <typename Body>
void common_headers(http::response<Body>& res, unsigned version, bool keep_alive) {
  res.version(version);
  res.set(http::field::server, "rinknavd");
  res.keep_alive(keep_alive);
}

http::response<http::string_body> text_response(http::status st, std::string body, std::string_view type,
                                                unsigned version, bool keep_alive) {
  http::response<http::string_body> res{st, version};
  common_headers(res, version, keep_alive);
  res.set(http::field::content_type, beast::string_view(type.data(), type.size()));
  res.body() = std::move(body);
  res.prepare_payload();
  return res;
}

/// The token a WebSocket request gives: "Authorization: Bearer T", else "?token=T" ("" if none).
std::string given_token(const http::request<http::string_body>& req) {
  const auto auth = req[http::field::authorization];
  if (auth.starts_with("Bearer ")) return std::string(auth.substr(7));
  const std::string_view target(req.target().data(), req.target().size());
  const auto q = target.find('?');
  if (q == std::string_view::npos) return {};
  std::string_view query = target.substr(q + 1);
  while (!query.empty()) {
    const auto amp = query.find('&');
    const auto param = query.substr(0, amp);
    if (param.starts_with("token=")) return std::string(param.substr(6));
    query.remove_prefix(amp == std::string_view::npos ? query.size() : amp + 1);
  }
  return {};
}

/// /api/…: the token (when listen.token is set) as for /ws, then the handler, whose answer
/// may come from another thread: it is posted back here and this coroutine waits on a timer
/// the answer cancels.
awaitable<http::response<http::string_body>> api_response(http_server::impl& server,
                                                          const http::request<http::string_body>& req,
                                                          std::string_view target_path) {
  const auto version = req.version();
  const bool keep = req.keep_alive();
  if (server.rules.token && !token_matches(*server.rules.token, given_token(req))) {
    ++server.api_bad_token;
    co_return text_response(http::status::unauthorized, "{\"error\":\"token required (listen.token)\"}",
                            "application/json", version, keep);
  }
  const auto path = url_decode(target_path);
  if (!server.h.api || !path) {
    co_return text_response(http::status::not_found, "{\"error\":\"not found\"}", "application/json", version, keep);
  }
  struct pending {
    explicit pending(asio::any_io_executor ex) : done(std::move(ex)) {
      done.expires_at(std::chrono::steady_clock::time_point::max());
    }
    asio::steady_timer done;
    std::optional<std::pair<unsigned, std::string>> answer;
  };
  auto wait = std::make_shared<pending>(co_await asio::this_coro::executor);
  const auto method = req.method() == http::verb::head ? std::string("GET") : std::string(req.method_string());
  server.h.api({method, *path}, [wait, ex = wait->done.get_executor()](unsigned status, std::string body) {
    asio::post(ex, [wait, status, body = std::move(body)]() mutable {
      wait->answer.emplace(status, std::move(body));
      wait->done.cancel();
    });
  });
  while (!wait->answer) {
    beast::error_code ec;
    co_await wait->done.async_wait(asio::redirect_error(use_awaitable, ec));
  }
  auto res = text_response(static_cast<http::status>(wait->answer->first), std::move(wait->answer->second),
                           "application/json", version, keep);
  res.set(http::field::cache_control, "no-store");
  co_return res;
}

awaitable<void> http_session(tcp::socket socket, std::shared_ptr<http_server::impl> server) {
  beast::tcp_stream stream(std::move(socket));
  beast::flat_buffer buffer;
  for (;;) {
    http::request_parser<http::string_body> parser;
    parser.body_limit(64 * 1024);
    stream.expires_after(std::chrono::seconds(30));
    beast::error_code ec;
    co_await http::async_read(stream, buffer, parser, asio::redirect_error(use_awaitable, ec));
    if (ec) co_return;
    auto req = parser.release();
    const std::string target(req.target());
    if (websocket::is_upgrade(req)) {
      const std::string_view path = std::string_view(target).substr(0, target.find('?'));
      if (path != "/ws") {
        auto res =
            text_response(http::status::not_found, "no WebSocket here; use /ws\n", "text/plain", req.version(), false);
        co_await http::async_write(stream, res, asio::redirect_error(use_awaitable, ec));
        co_return;
      }
      if (server->rules.token && !token_matches(*server->rules.token, given_token(req))) {
        ++server->ws_bad_token;
        auto res = text_response(http::status::unauthorized, "token required: /ws?token=... (listen.token)\n",
                                 "text/plain", req.version(), false);
        co_await http::async_write(stream, res, asio::redirect_error(use_awaitable, ec));
        co_return;
      }
      stream.expires_never();
      auto session = std::make_shared<ws_session>(stream.release_socket(), server);
      co_await session->run(std::move(req));
      co_return;
    }
    const bool keep = req.keep_alive();
    http::response<http::string_body> res;
    const std::string_view path = std::string_view(target).substr(0, target.find('?'));
    if (path.starts_with("/api/")) {
      res = co_await api_response(*server, req, path);
    } else if (req.method() != http::verb::get && req.method() != http::verb::head) {
      res = text_response(http::status::method_not_allowed, "GET only\n", "text/plain", req.version(), keep);
    } else if (target == "/healthz") {
      const auto [healthy, body] = server->h.health();
      res = text_response(healthy ? http::status::ok : http::status::service_unavailable, body, "application/json",
                          req.version(), keep);
    } else if (target == "/metrics") {
      res = text_response(http::status::ok, server->h.metrics() + server->own_metrics(), "text/plain; version=0.0.4",
                          req.version(), keep);
    } else if (auto file = resolve_static(server->www, path == "/review" ? std::string_view("/review.html") : target)) {
      std::ifstream in(*file, std::ios::binary);
      std::stringstream ss;
      ss << in.rdbuf();
      res = text_response(http::status::ok, ss.str(), mime_type(file->string()), req.version(), keep);
      res.set(http::field::cache_control, "no-cache");
    } else {
      res = text_response(http::status::not_found, "not found\n", "text/plain", req.version(), keep);
    }
    if (req.method() == http::verb::head) res.body().clear();
    // A deadline of its own: the one set for the read has passed if a review took long.
    stream.expires_after(std::chrono::seconds(30));
    co_await http::async_write(stream, res, asio::redirect_error(use_awaitable, ec));
    if (ec || !keep) co_return;
  }
}

}  // namespace

awaitable<void> http_server::impl::accept_loop() {
  auto self = shared_from_this();
  asio::steady_timer backoff(ioc);
  bool error_logged = false;
  while (!closed) {
    beast::error_code ec;
    tcp::socket socket = co_await acceptor.async_accept(asio::redirect_error(use_awaitable, ec));
    if (ec) {
      if (closed) co_return;
      if (!error_logged) spdlog::warn("http: accept failed ({}), retrying every 100 ms", ec.message());
      error_logged = true;
      backoff.expires_after(accept_error_backoff);
      co_await backoff.async_wait(asio::redirect_error(use_awaitable, ec));
      continue;
    }
    error_logged = false;
    const auto address = socket.remote_endpoint(ec).address();
    if (!ec && !allowed(rules.allow, address)) {
      if (h.on_not_allowed) h.on_not_allowed();
      socket.close(ec);
      continue;
    }
    const auto from_it = connections_by_address.find(address);
    const std::size_t from_address = from_it == connections_by_address.end() ? 0 : from_it->second;
    if (ec || connections >= max_connections || from_address >= max_connections_per_address) {
      if (refused_connections++ % 100 == 0)
        spdlog::warn("http: connection from {} refused ({} open, {} from it)", ec ? "?" : address.to_string(),
                     connections, from_address);
      socket.close(ec);
      continue;
    }
    ++connections;
    ++connections_by_address[address];
    // Counted until the session ends, however it ends.
    auto release = std::shared_ptr<void>(nullptr, [self, address](void*) {
      --self->connections;
      if (--self->connections_by_address[address] == 0) self->connections_by_address.erase(address);
    });
    asio::co_spawn(ioc, http_session(std::move(socket), self), [release](std::exception_ptr e) {
      if (!e) return;
      try {
        std::rethrow_exception(e);
      } catch (const std::exception& ex) {
        spdlog::warn("http session ended: {}", ex.what());
      }
    });
  }
}

http_server::http_server(asio::io_context& ioc, const tcp::endpoint& at, std::string www_dir, handlers h, access a)
    : impl_(std::make_shared<impl>(ioc, at, std::move(www_dir), std::move(h), std::move(a))) {
  auto self = impl_;
  asio::co_spawn(
      ioc, [self] { return self->accept_loop(); }, asio::detached);
}

http_server::~http_server() { close(); }

std::uint16_t http_server::port() const { return impl_->acceptor.local_endpoint().port(); }

namespace {
/// The live sessions, snapshot first: an offer may close a session, which edits the set.
std::vector<std::shared_ptr<ws_session>> live_sessions(const http_server::impl& impl) {
  std::vector<std::shared_ptr<ws_session>> live;
  live.reserve(impl.weak.size());
  for (auto& [p, w] : impl.weak)
    if (auto s = w.lock()) live.push_back(std::move(s));
  return live;
}
}  // namespace

void http_server::broadcast(core::message_kind, const std::string&, const std::shared_ptr<const std::string>& json) {
  for (auto& s : live_sessions(*impl_)) s->offer_event(json);
}

bool http_server::wants_estimate(const std::string& skater, std::int64_t t_us) {
  if (impl_->estimate_sessions == 0) return false;
  const auto it = impl_->due_by_skater.find(skater);
  return it == impl_->due_by_skater.end() || t_us >= it->second.at_us || t_us < it->second.last_t_us;
}

void http_server::broadcast_estimate(const std::string& skater, std::int64_t t_us,
                                     const std::shared_ptr<const std::string>& json) {
  std::int64_t next_us = std::numeric_limits<std::int64_t>::max();
  for (auto& s : live_sessions(*impl_)) next_us = std::min(next_us, s->offer_estimate(skater, t_us, json));
  impl_->due_by_skater[skater] = {next_us, t_us};
}

bool http_server::wants_frames() const { return impl_->frame_sessions > 0; }

namespace {
/// Wakes the writers one a handler, each handler posting the next: between two sessions'
/// writes the io_context polls its sockets, so the phones' datagrams are read while a frame
/// goes out to every dashboard. Woken in one handler, 50 dashboards' writes of a frame (6 MB
/// at 500 skaters, each write running the receiver's TCP too on loopback) left the UDP socket
/// unread for 4–5 ms, 25 times a second: ingest-to-publish p99 <= 10 ms, now <= 5 ms.
void wake_in_turn(asio::io_context& ioc, std::shared_ptr<std::vector<std::weak_ptr<ws_session>>> sessions,
                  std::size_t next) {
  if (next >= sessions->size()) return;
  if (auto s = (*sessions)[next].lock()) s->wake();
  asio::post(ioc, [&ioc, sessions = std::move(sessions), next] { wake_in_turn(ioc, sessions, next + 1); });
}
}  // namespace

void http_server::broadcast_frame(const core::estimates_frame& frame) {
  auto due = std::make_shared<std::vector<std::weak_ptr<ws_session>>>();
  for (auto& s : live_sessions(*impl_))
    if (s->queue_frame(frame)) due->push_back(s);
  wake_in_turn(impl_->ioc, std::move(due), 0);
}

void http_server::close() {
  if (impl_->closed) return;
  impl_->closed = true;
  beast::error_code ec;
  impl_->acceptor.close(ec);
  std::vector<std::shared_ptr<ws_session>> live;
  for (auto& [p, w] : impl_->weak)
    if (auto s = w.lock()) live.push_back(std::move(s));
  for (auto& s : live) s->close();
}

}  // namespace rinknav::net
