// rinknav-bridge: runs on the timing PC that can reach the decoders when the server cannot.
//   rinknav-bridge --server HOST:PORT --decoder NAME=HOST:PORT [--decoder ...]
//                  [--ammc ws://HOST:PORT[/PATH]] [--spool DIR]
// Connects to each decoder as a P3 client and to rinknavd's listen.bridge_tcp (first saying
// hello with the token of --token-file, when the server's listen.token asks for one), and relays
// records both ways: decoder records go to the server as they are (each carries its decoder
// id), the server's requests (GET_TIME, RESEND) go to every decoder. Or reads an AMM
// Converter WebSocket feed and forwards its passings as JSON lines. Both sides reconnect with
// backoff (0.5 s doubling to 10 s). Every passing is written to the spool before it is sent;
// the server acknowledges each second how many of the link's passings it keeps (saved for its
// own restart), and after a lost link everything after those is sent again (the server drops
// passings it already has by decoder and number). After a bridge restart the spool's last
// hour is offered again.
#include <utility>  // before Asio (STYLE.md, Boost 1.74 pitfall)

#include <boost/asio.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <deque>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <spdlog/spdlog.h>

#include "clients/bridge/ammc_ws.hpp"
#include "config/config.hpp"
#include "protocol/bridge_hello.hpp"
#include "protocol/p3.hpp"
#include "server/core/recorder.hpp"
#include "server/net/utc_clock.hpp"

namespace asio = boost::asio;
using asio::ip::tcp;
using namespace rinknav;

namespace {

/// Passings kept for the server: in memory and, with --spool, appended to
/// DIR/passings.spool in the daemon's recording format (core::recorder: receive time, kind
/// p3|ammc, source, hex bytes) so that a bridge restart delivers them too. A spool file
/// whose first passing is a day old is renamed DIR/passings-YYYYmmdd-HHMMSS.spool (kept for
/// the record, never read again) and a new one starts with the last hour's passings.
class spool {
 public:
  struct item {
    std::int64_t t_us;
    std::vector<std::uint8_t> bytes;  ///< wire bytes as sent to the server
    std::string kind, source;
    std::uint64_t seq;  ///< its place among this run's items, from 0
  };
  static constexpr std::size_t max_items = 200'000;
  static constexpr std::int64_t replay_us = 3'600'000'000LL;  ///< offered again after a restart
  static constexpr std::int64_t rotate_us = 24 * replay_us;   ///< a spool file's span
  explicit spool(std::optional<std::filesystem::path> dir) : dir_(std::move(dir)) {
    if (!dir_) return;
    std::filesystem::create_directories(*dir_);
    std::size_t bad = 0;
    core::read_session(
        path(),
        [&](const core::recorded_event& e) {
          items_.push_back(
              {e.t_us, std::vector<std::uint8_t>(e.bytes.begin(), e.bytes.end()), e.ev, e.src, next_seq_++});
          if (items_.size() > max_items) items_.pop_front();
        },
        bad);
    if (bad) spdlog::warn("spool: {} unreadable lines in {} skipped", bad, path());
    // After a bridge restart the last hour is offered again (the server drops what it has);
    // older spooled passings stay on disk for the record but are not replayed live.
    const std::int64_t now = utc_now_us();
    first_unacked_ = next_seq_;
    for (auto i = items_.rbegin(); i != items_.rend() && i->t_us >= now - replay_us; ++i) first_unacked_ = i->seq;
    if (!items_.empty())
      spdlog::info("spool: {} passings in {}, those of the last hour will be offered to the server", items_.size(),
                   path());
    file_started_us_ = items_.empty() ? now : items_.front().t_us;
    if (now - file_started_us_ > rotate_us) rotate(now);
    if (!file_) file_.emplace(path());
  }
  void add(std::vector<std::uint8_t> bytes, std::string_view kind, std::string_view source) {
    const std::int64_t t = utc_now_us();
    if (file_ && t - file_started_us_ > rotate_us) rotate(t);
    if (file_) {
      file_->append(t, kind, source, bytes);
      file_->flush();  // on disk before it is sent: a crash of the bridge loses nothing either
    }
    items_.push_back({t, std::move(bytes), std::string(kind), std::string(source), next_seq_++});
    while (items_.size() > max_items) items_.pop_front();
  }
  /// The passings the server has not acknowledged (of the last hour), in order: what a new
  /// link sends first.
  std::vector<const item*> unacknowledged() const {
    std::vector<const item*> out;
    const std::int64_t oldest_us = utc_now_us() - replay_us;
    for (const auto& i : items_)
      if (i.seq >= first_unacked_ && i.t_us >= oldest_us) out.push_back(&i);
    return out;
  }
  /// A link that began by sending unacknowledged() (and then every passing added) is told the
  /// server keeps the first `passings` of them.
  void acknowledge(std::uint64_t link_first_seq, std::uint64_t passings) {
    first_unacked_ = std::max(first_unacked_, std::min(link_first_seq + passings, next_seq_));
  }
  std::uint64_t next_seq() const { return next_seq_; }

 private:
  std::string path() const { return (*dir_ / "passings.spool").string(); }
  /// The current file is renamed for the record; the new one starts with the last hour. The
  /// new file is written whole first and renamed in right after the old one is kept, so a
  /// bridge stopped meanwhile finds either the old spool or the new one, never an empty one.
  void rotate(std::int64_t now_us) {
    file_.reset();
    const std::time_t secs = static_cast<std::time_t>(now_us / 1'000'000);
    std::tm tm{};
    gmtime_r(&secs, &tm);
    char name[64];
    std::strftime(name, sizeof name, "passings-%Y%m%d-%H%M%S.spool", &tm);
    const std::string fresh = path() + ".new";
    std::error_code ec;
    std::filesystem::remove(fresh, ec);
    std::int64_t fresh_started_us = now_us;
    {
      core::recorder out(fresh);
      for (const auto& i : items_)
        if (i.t_us >= now_us - replay_us) {
          if (fresh_started_us == now_us) fresh_started_us = i.t_us;
          out.append(i.t_us, i.kind, i.source, i.bytes);
        }
      out.flush();
    }
    std::filesystem::rename(path(), *dir_ / name, ec);
    if (ec) {  // it keeps growing, but nothing is written twice
      spdlog::warn("spool: cannot rename {} to {}: {}", path(), name, ec.message());
      std::filesystem::remove(fresh, ec);
      file_.emplace(path());
      file_started_us_ = now_us;
      return;
    }
    std::filesystem::rename(fresh, path(), ec);
    file_.emplace(path());
    file_started_us_ = fresh_started_us;
    spdlog::info("spool: {} kept as {}, a new spool begins", path(), name);
  }

  std::optional<std::filesystem::path> dir_;
  std::optional<core::recorder> file_;
  std::int64_t file_started_us_ = 0;  ///< the first passing in the current file
  std::deque<item> items_;
  std::uint64_t next_seq_ = 0;
  std::uint64_t first_unacked_ = 0;  ///< the first passing the server has not said it keeps
};

/// A TCP link that keeps itself connected (backoff 0.5 s doubling to 10 s).
class tcp_link : public std::enable_shared_from_this<tcp_link> {
 public:
  using on_bytes = std::function<void(std::span<const std::uint8_t>)>;
  using on_state = std::function<void(bool up)>;
  tcp_link(asio::io_context& io, std::string name, std::string host, std::string port, on_bytes rx, on_state st)
      : io_(io),
        name_(std::move(name)),
        host_(std::move(host)),
        port_(std::move(port)),
        socket_(io),
        timer_(io),
        resolver_(io),
        rx_(std::move(rx)),
        state_(std::move(st)) {}
  void start() { connect(); }
  /// Bytes sent first on every connection, before anything else (the hello with the token).
  void set_greeting(std::string bytes) { greeting_ = std::move(bytes); }
  bool up() const { return up_; }
  void send(std::vector<std::uint8_t> bytes) {
    if (!up_) return;
    if (queue_bytes_ > 16 * 1024 * 1024) {  // a stuck peer: cut it and resend on reconnect
      spdlog::warn("{}: peer does not read, reconnecting", name_);
      fail();
      return;
    }
    queue_bytes_ += bytes.size();
    out_.push_back(std::move(bytes));
    if (out_.size() == 1) flush();
  }
  const std::string& name() const { return name_; }

 private:
  void connect() {
    resolver_.async_resolve(
        host_, port_, [self = shared_from_this()](boost::system::error_code ec, tcp::resolver::results_type r) {
          if (ec) return self->retry(ec.message());
          asio::async_connect(self->socket_, r, [self](boost::system::error_code ec2, const tcp::endpoint&) {
            if (ec2) return self->retry(ec2.message());
            self->up_ = true;
            self->backoff_s_ = 0.5;
            spdlog::info("{}: connected to {}:{}", self->name_, self->host_, self->port_);
            if (!self->greeting_.empty()) self->send({self->greeting_.begin(), self->greeting_.end()});
            self->state_(true);
            self->read();
          });
        });
  }
  void retry(const std::string& why) {
    spdlog::info("{}: {}:{} unreachable ({}), retry in {:.1f} s", name_, host_, port_, why, backoff_s_);
    timer_.expires_after(std::chrono::milliseconds(static_cast<int>(backoff_s_ * 1000)));
    backoff_s_ = std::min(10.0, backoff_s_ * 2);
    timer_.async_wait([self = shared_from_this()](boost::system::error_code ec) {
      if (!ec) self->connect();
    });
  }
  void read() {
    socket_.async_read_some(asio::buffer(buf_),
                            [self = shared_from_this()](boost::system::error_code ec, std::size_t n) {
                              if (ec) return self->fail();
                              self->rx_(std::span<const std::uint8_t>(self->buf_.data(), n));
                              self->read();
                            });
  }
  void flush() {
    asio::async_write(socket_, asio::buffer(out_.front()),
                      [self = shared_from_this()](boost::system::error_code ec, std::size_t n) {
                        if (ec) return self->fail();
                        self->queue_bytes_ -= n;
                        self->out_.pop_front();
                        if (!self->out_.empty()) self->flush();
                      });
  }
  void fail() {
    if (!up_) return;
    up_ = false;
    boost::system::error_code ignored;
    socket_.close(ignored);
    socket_ = tcp::socket(io_);
    out_.clear();
    queue_bytes_ = 0;
    spdlog::warn("{}: link lost", name_);
    state_(false);
    retry("lost");
  }

  asio::io_context& io_;
  std::string name_, host_, port_;
  tcp::socket socket_;
  asio::steady_timer timer_;
  tcp::resolver resolver_;
  on_bytes rx_;
  on_state state_;
  bool up_ = false;
  double backoff_s_ = 0.5;
  std::array<std::uint8_t, 4096> buf_{};
  std::deque<std::vector<std::uint8_t>> out_;
  std::size_t queue_bytes_ = 0;
  std::string greeting_;
};

bool split_host_port(const std::string& s, std::string& host, std::string& port) {
  const auto c = s.rfind(':');
  if (c == std::string::npos || c == 0 || c + 1 == s.size()) return false;
  host = s.substr(0, c);
  port = s.substr(c + 1);
  return true;
}

void usage() {
  std::fprintf(stderr,
               "usage: rinknav-bridge --server HOST:PORT --decoder NAME=HOST:PORT [--decoder ...]\n"
               "                      [--ammc ws://HOST:PORT[/PATH]] [--spool DIR] [--token-file FILE]\n"
               "                      [--log-level info]\n");
}

}  // namespace

int main(int argc, char** argv) {
  std::string server;
  std::vector<std::pair<std::string, std::string>> decoders;  // name, host:port
  std::optional<std::string> ammc_url;
  std::optional<std::filesystem::path> spool_dir;
  std::optional<std::string> token_file;  // a file, not an argument: ps shows arguments to everyone
  std::string level = "info";
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (i + 1 >= argc && a != "--help") {
      usage();
      return 2;
    }
    if (a == "--server")
      server = argv[++i];
    else if (a == "--decoder") {
      const std::string d = argv[++i];
      const auto eq = d.find('=');
      if (eq == std::string::npos) {
        std::fprintf(stderr, "rinknav-bridge: --decoder %s: expected NAME=HOST:PORT\n", d.c_str());
        return 2;
      }
      decoders.emplace_back(d.substr(0, eq), d.substr(eq + 1));
    } else if (a == "--ammc")
      ammc_url = argv[++i];
    else if (a == "--spool")
      spool_dir = argv[++i];
    else if (a == "--token-file")
      token_file = argv[++i];
    else if (a == "--log-level")
      level = argv[++i];
    else {
      usage();
      return a == "--help" ? 0 : 2;
    }
  }
  std::string server_host, server_port;
  if (!split_host_port(server, server_host, server_port) || (decoders.empty() && !ammc_url)) {
    usage();
    return 2;
  }
  // rinknavd reads a bridge link as P3 or as AMMC lines, by its first bytes: one link, one kind.
  if (!decoders.empty() && ammc_url) {
    std::fprintf(stderr,
                 "rinknav-bridge: --decoder and --ammc on one server link would mix P3 and AMMC lines: run one "
                 "bridge for the decoders and another for the AMMC feed\n");
    return 2;
  }
  spdlog::set_level(spdlog::level::from_str(level));
  spdlog::set_pattern("[%Y-%m-%d %H:%M:%S.%e] [rinknav-bridge] [%l] %v");

  asio::io_context io;
  spool passings(spool_dir);
  std::shared_ptr<tcp_link> server_link;
  std::vector<std::shared_ptr<tcp_link>> decoder_links;
  protocol::p3::stream_splitter from_server;
  std::string ack_line;              // an acknowledgement's bytes so far, between P3 records
  std::uint64_t link_first_seq = 0;  // the spool's first passing sent on this server link

  // Server → decoders: GET_TIME reaches every decoder; a RESEND that names its decoder (0x81)
  // goes to that one alone, without the id, as a decoder's own client would send it.
  std::map<std::uint32_t, std::size_t> link_of_decoder;  // decoder_id → decoder_links index, from their records
  auto on_server_bytes = [&](std::span<const std::uint8_t> bytes) {
    while (!bytes.empty()) {
      protocol::errc st;
      // Between records, a line starting 'r' is the server's acknowledgement (no P3 byte
      // 0x8E can be in it): collected to its newline, whatever the segments.
      if (!from_server.in_record() && (!ack_line.empty() || bytes[0] == protocol::bridge_ack_word[0])) {
        const auto nl = std::find(bytes.begin(), bytes.end(), std::uint8_t{'\n'});
        const auto take = static_cast<std::size_t>(nl - bytes.begin()) + (nl != bytes.end());
        ack_line.append(reinterpret_cast<const char*>(bytes.data()), std::min(take, protocol::max_bridge_ack_bytes));
        bytes = bytes.subspan(take);
        std::uint64_t kept = 0;
        const std::span<const std::uint8_t> line(reinterpret_cast<const std::uint8_t*>(ack_line.data()),
                                                 ack_line.size());
        protocol::parse_bridge_ack(line, kept, st);
        if (st == protocol::errc::need_more) continue;
        if (st == protocol::errc::ok)
          passings.acknowledge(link_first_seq, kept);
        else
          spdlog::warn("server: unreadable acknowledgement ({})", protocol::errc_name(st));
        ack_line.clear();
        continue;
      }
      bytes = bytes.subspan(from_server.put(bytes, st));
      if (st != protocol::errc::ok) continue;
      protocol::p3::record rec;
      const auto* rs = protocol::p3::decode(from_server.record(), rec) == protocol::errc::ok
                           ? std::get_if<protocol::p3::resend>(&rec.body)
                           : nullptr;
      if (rs && rec.decoder_id && rs->from_passing && rs->until_passing) {
        // As a decoder's own client sends it; to every decoder if that one has not spoken yet.
        const auto plain = protocol::p3::encode_resend(*rs->from_passing, *rs->until_passing);
        if (const auto at = link_of_decoder.find(*rec.decoder_id); at != link_of_decoder.end())
          decoder_links[at->second]->send(plain);
        else
          for (auto& d : decoder_links) d->send(plain);
        continue;
      }
      auto wire = protocol::p3::escape(from_server.record());
      for (auto& d : decoder_links) d->send(wire);
    }
  };
  auto on_server_state = [&](bool up) {
    ack_line.clear();
    from_server = {};
    if (!up) return;
    // A new link: first what the server has not said it keeps; it drops what it already has.
    const auto missed = passings.unacknowledged();
    link_first_seq = missed.empty() ? passings.next_seq() : missed.front()->seq;
    if (!missed.empty()) spdlog::info("server: sending {} passings it has not acknowledged", missed.size());
    for (const auto* i : missed) server_link->send(i->bytes);
  };
  server_link = std::make_shared<tcp_link>(io, "server", server_host, server_port, on_server_bytes, on_server_state);
  protocol::bridge_hello hello{.token = {}, .acks = true};
  if (token_file) {
    std::ifstream in(*token_file);
    std::string& token = hello.token;
    if (!in || !std::getline(in, token) || token.empty()) {
      std::fprintf(stderr, "rinknav-bridge: --token-file %s: cannot read a token from its first line\n",
                   token_file->c_str());
      return 2;
    }
    if (!token.empty() && token.back() == '\r') token.pop_back();
  }
  server_link->set_greeting(protocol::encode_bridge_hello(hello));

  // Decoders → server: records as they are; passings through the spool.
  std::vector<std::unique_ptr<protocol::p3::stream_splitter>> splitters;
  for (const auto& [name, ep] : decoders) {
    std::string host, port;
    if (!split_host_port(ep, host, port)) {
      std::fprintf(stderr, "rinknav-bridge: --decoder %s=%s: expected HOST:PORT\n", name.c_str(), ep.c_str());
      return 2;
    }
    splitters.push_back(std::make_unique<protocol::p3::stream_splitter>());
    auto* splitter = splitters.back().get();
    auto dname = name;
    const std::size_t index = decoder_links.size();
    auto on_bytes = [&, splitter, dname, index](std::span<const std::uint8_t> bytes) {
      while (!bytes.empty()) {
        protocol::errc st;
        bytes = bytes.subspan(splitter->put(bytes, st));
        if (st != protocol::errc::ok) {
          if (st != protocol::errc::truncated)
            spdlog::warn("decoder {}: record rejected ({})", dname, protocol::errc_name(st));
          continue;
        }
        protocol::p3::record rec;
        const auto e = protocol::p3::decode(splitter->record(), rec);
        if (e != protocol::errc::ok) {
          spdlog::warn("decoder {}: record rejected ({})", dname, protocol::errc_name(e));
          continue;
        }
        if (rec.decoder_id) link_of_decoder[*rec.decoder_id] = index;
        auto wire = protocol::p3::escape(splitter->record());
        if (std::holds_alternative<protocol::p3::passing>(rec.body)) {
          passings.add(wire, "p3", "decoder:" + dname);
          server_link->send(std::move(wire));
        } else if (!std::holds_alternative<protocol::p3::unlock>(rec.body)) {
          server_link->send(std::move(wire));  // status, GET_TIME replies: useful only live
        }
      }
    };
    decoder_links.push_back(std::make_shared<tcp_link>(io, "decoder " + name, host, port, on_bytes, [](bool) {}));
  }

  std::shared_ptr<ammc_feed> ammc;
  if (ammc_url) {
    ammc = make_ammc_feed(io, *ammc_url, [&](std::string line) {
      std::vector<std::uint8_t> bytes(line.begin(), line.end());
      bytes.push_back('\n');
      passings.add(bytes, "ammc", "ammc");
      server_link->send(std::move(bytes));
    });
    if (!ammc) {
      std::fprintf(stderr, "rinknav-bridge: --ammc %s: expected ws://HOST:PORT[/PATH]\n", ammc_url->c_str());
      return 2;
    }
  }

  server_link->start();
  for (auto& d : decoder_links) d->start();
  if (ammc) ammc->start();
  spdlog::info("relaying {} decoder(s){} to {}:{}", decoder_links.size(), ammc ? " and an AMMC feed" : "", server_host,
               server_port);
  asio::signal_set signals(io, SIGINT, SIGTERM);
  signals.async_wait([&](boost::system::error_code, int) {
    spdlog::info("stopping");
    io.stop();
  });
  io.run();
  return 0;
}
