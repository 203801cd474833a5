#include "clients/bridge/ammc_ws.hpp"

#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>

#include <spdlog/spdlog.h>

namespace asio = boost::asio;
namespace beast = boost::beast;
using asio::ip::tcp;

namespace {

class feed final : public ammc_feed, public std::enable_shared_from_this<feed> {
 public:
  feed(asio::io_context& io, std::string host, std::string port, std::string path, std::function<void(std::string)> cb)
      : io_(io),
        host_(std::move(host)),
        port_(std::move(port)),
        path_(std::move(path)),
        cb_(std::move(cb)),
        resolver_(io),
        timer_(io) {}
  void start() override { connect(); }

 private:
  void connect() {
    ws_ = std::make_unique<beast::websocket::stream<tcp::socket>>(io_);
    resolver_.async_resolve(
        host_, port_, [self = shared_from_this()](beast::error_code ec, tcp::resolver::results_type r) {
          if (ec) return self->retry(ec.message());
          asio::async_connect(self->ws_->next_layer(), r, [self](beast::error_code ec2, const tcp::endpoint&) {
            if (ec2) return self->retry(ec2.message());
            self->ws_->async_handshake(self->host_ + ":" + self->port_, self->path_, [self](beast::error_code ec3) {
              if (ec3) return self->retry(ec3.message());
              spdlog::info("ammc: connected to ws://{}:{}{}", self->host_, self->port_, self->path_);
              self->backoff_s_ = 0.5;
              self->read();
            });
          });
        });
  }
  void read() {
    ws_->async_read(buffer_, [self = shared_from_this()](beast::error_code ec, std::size_t) {
      if (ec) return self->retry("lost: " + ec.message());
      std::string text = beast::buffers_to_string(self->buffer_.data());
      self->buffer_.consume(self->buffer_.size());
      for (auto& c : text)
        if (c == '\n' || c == '\r') c = ' ';  // one message, one line
      self->cb_(std::move(text));
      self->read();
    });
  }
  void retry(const std::string& why) {
    spdlog::info("ammc: ws://{}:{}{} unavailable ({}), retry in {:.1f} s", host_, port_, path_, why, backoff_s_);
    timer_.expires_after(std::chrono::milliseconds(static_cast<int>(backoff_s_ * 1000)));
    backoff_s_ = std::min(10.0, backoff_s_ * 2);
    timer_.async_wait([self = shared_from_this()](beast::error_code ec) {
      if (!ec) self->connect();
    });
  }
  asio::io_context& io_;
  std::string host_, port_, path_;
  std::function<void(std::string)> cb_;
  tcp::resolver resolver_;
  asio::steady_timer timer_;
  std::unique_ptr<beast::websocket::stream<tcp::socket>> ws_;
  beast::flat_buffer buffer_;
  double backoff_s_ = 0.5;
};

}  // namespace

std::shared_ptr<ammc_feed> make_ammc_feed(asio::io_context& io, const std::string& url,
                                          std::function<void(std::string)> on_message) {
  const std::string scheme = "ws://";
  if (url.rfind(scheme, 0) != 0) return nullptr;
  const std::string rest = url.substr(scheme.size());
  const auto slash = rest.find('/');
  const std::string hostport = rest.substr(0, slash), path = slash == std::string::npos ? "/" : rest.substr(slash);
  const auto colon = hostport.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == hostport.size()) return nullptr;
  return std::make_shared<feed>(io, hostport.substr(0, colon), hostport.substr(colon + 1), path, std::move(on_message));
}
