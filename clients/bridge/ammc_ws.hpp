#pragma once
/// An AMM Converter WebSocket feed (ws://HOST:PORT/PATH): each text message is one JSON
/// passing object or an array of them, handed on as one line. Reconnects with backoff. Beast
/// lives only in ammc_ws.cpp (it compiles slowly).
#include <utility>

#include <boost/asio/io_context.hpp>

#include <functional>
#include <memory>
#include <string>

struct ammc_feed {
  virtual ~ammc_feed() = default;
  virtual void start() = 0;
};

/// Null if the URL is not ws://HOST:PORT[/PATH].
std::shared_ptr<ammc_feed> make_ammc_feed(boost::asio::io_context& io, const std::string& url,
                                          std::function<void(std::string)> on_message);
