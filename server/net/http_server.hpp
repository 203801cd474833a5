#pragma once
/// HTTP and WebSocket for dashboards: static files, /review, /api/…, /healthz, /metrics, /ws. Beast stays in
/// http_server.cpp (it compiles slowly); this header exposes only Asio types.
#include <functional>
#include <memory>
#include <string>

#include "server/core/hub.hpp"
#include "server/net/net.hpp"

namespace rinknav::net {

class http_server {
 public:
  /// A request to /api/… (the review's sessions): its method, and its path percent-decoded.
  struct api_request {
    std::string method;  ///< "GET", "HEAD", "DELETE", …
    std::string path;
  };
  /// The answer, given at once or later from any thread (the server posts it to its own).
  using api_reply = std::function<void(unsigned status, std::string json_body)>;

  struct handlers {
    std::function<std::string()> hello;    ///< first message on every WebSocket
    std::function<std::string()> metrics;  ///< Prometheus text
    /// Connected WebSocket clients, and how many of them take frames (their subscribe has
    /// taken effect): at every join, leave and subscribe.
    std::function<void(std::size_t clients, std::size_t taking_frames)> on_clients;
    std::function<void(std::uint64_t dropped)> on_drops;
    /// /healthz: whether the daemon works (else 503) and a JSON body saying what is alive.
    std::function<std::pair<bool, std::string>()> health;
    std::function<void()> on_not_allowed;                    ///< a connection from outside the allow list, closed
    std::function<void(const api_request&, api_reply)> api;  ///< null: /api is 404
    std::function<std::string()> history;                    ///< second message on every WebSocket
  };
  /// Who may connect (empty: anyone), and the token WebSocket subscribers and /api requests
  /// must give (none: no token asked) as `?token=T` or `Authorization: Bearer T`.
  struct access {
    config::allow_list allow;
    std::optional<std::string> token;
  };
  http_server(asio::io_context& ioc, const tcp::endpoint& at, std::string www_dir, handlers h, access a = {});
  ~http_server();
  std::uint16_t port() const;
  /// Queues an event (passing, lap, split, status) for every client.
  void broadcast(core::message_kind kind, const std::string& skater, const std::shared_ptr<const std::string>& json);
  /// Whether a client taking estimates one by one wants this skater's at this time (its rate
  /// on a grid of estimate time, so clients at one rate take the same ones).
  bool wants_estimate(const std::string& skater, std::int64_t t_us);
  void broadcast_estimate(const std::string& skater, std::int64_t t_us, const std::shared_ptr<const std::string>& json);
  /// Whether a client takes estimates frames, and one for those due.
  bool wants_frames() const;
  void broadcast_frame(const core::estimates_frame& frame);
  /// Stops accepting and closes every session.
  void close();

  struct impl;

 private:
  std::shared_ptr<impl> impl_;
};

}  // namespace rinknav::net
