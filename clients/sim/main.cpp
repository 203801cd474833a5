// rinknav-sim: an arena without ice. Skaters, phones and decoders from the physics in
// arena.cpp, spoken over the real protocols to a running rinknavd: SensorLog JSON over UDP to
// listen.imu_udp, and one P3 TCP server per configured decoder (host:port from the config),
// which answers GET_TIME and RESEND. Or, with --session, the same inputs written as a
// rinknavd session file (simulated time, as fast as it computes) for replay and analysis.
#include <utility>  // before Asio (STYLE.md, Boost 1.74 pitfall)

#include <boost/asio.hpp>
#include <nlohmann/json.hpp>

#include <sys/socket.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "clients/sim/arena.hpp"
#include "config/config.hpp"
#include "protocol/p3.hpp"
#include "server/core/recorder.hpp"
#include "server/net/utc_clock.hpp"

namespace asio = boost::asio;
using asio::ip::tcp;
using asio::ip::udp;
using namespace rinknav;

namespace {

void usage() {
  std::fprintf(stderr,
               "usage: rinknav-sim [--config FILE] [--server HOST] [--imu-port PORT] [--seed N] [--duration S]\n"
               "                   [--skater ID=PATTERN[:MOUNT][:SPEED_MPS][:nophone][:csv]]... [--dead DECODER]...\n"
               "                   [--truth FILE.csv] [--session FILE.jsonl] [--calibration-recording ID=FILE.csv]\n"
               "                   [--port-file FILE] [--imu-port-file FILE] [--mirror-imu-port PORT]\n"
               "                   [--start-spacing S]\n"
               "  PATTERN training|race|box, MOUNT back|arm|flat. Without --skater: the config's first four\n"
               "  skaters as race, training, the pushed box and a skater without phone; a skater is the box\n"
               "  if and only if its config says \"carrier\": \"box\".\n"
               "  --session writes the inputs as a rinknavd session (no sockets, simulated time).\n"
               "  --calibration-recording writes ID's phone (the one this seed simulates) lying still in\n"
               "  the study's six positions, for rinknav-calibrate, and exits.\n"
               "  --skater skaters start at 3 s, one every --start-spacing seconds (2) after the other.\n"
               "  :csv streams that phone as SensorLog CSV from its own UDP port (the others share one).\n"
               "  --mirror-imu-port sends every datagram also to that port (rinknav-bench's bare receiver).\n"
               "  --port-file writes the decoders' ports as {\"decoders\":{\"ID\":PORT}} (port 0 in the config:\n"
               "  the kernel's choice); --imu-port-file sends the phones to the imu_udp port of a rinknavd\n"
               "  --port-file, read once it exists (phones stay silent until then).\n");
}

/// One decoder's P3 server: accepts the daemon (or a bridge), sends what the arena produces,
/// answers GET_TIME and RESEND.
class decoder_server {
 public:
  decoder_server(asio::io_context& io, sim::arena& arena, std::size_t index, const tcp::endpoint& ep)
      : arena_(arena), index_(index), acceptor_(io, ep) {
    accept();
  }
  void send(const std::vector<std::uint8_t>& bytes) {
    for (auto it = clients_.begin(); it != clients_.end();) {
      if (!(*it)->open) {
        it = clients_.erase(it);
        continue;
      }
      (*it)->write(std::make_shared<std::vector<std::uint8_t>>(bytes));
      ++it;
    }
  }
  std::size_t clients() const { return clients_.size(); }
  std::uint16_t port() const { return acceptor_.local_endpoint().port(); }

 private:
  struct client : std::enable_shared_from_this<client> {
    client(tcp::socket s, decoder_server& d) : socket(std::move(s)), owner(d) {}
    tcp::socket socket;
    decoder_server& owner;
    bool open = true, writing = false;
    std::array<std::uint8_t, 512> buf{};
    protocol::p3::stream_splitter splitter;
    std::deque<std::shared_ptr<std::vector<std::uint8_t>>> out;
    void read() {
      socket.async_read_some(asio::buffer(buf),
                             [self = shared_from_this()](boost::system::error_code ec, std::size_t n) {
                               if (ec) {
                                 self->open = false;
                                 return;
                               }
                               std::span<const std::uint8_t> rest(self->buf.data(), n);
                               while (!rest.empty()) {
                                 protocol::errc st;
                                 rest = rest.subspan(self->splitter.put(rest, st));
                                 if (st != protocol::errc::ok) continue;
                                 protocol::p3::record rec;
                                 if (protocol::p3::decode(self->splitter.record(), rec) != protocol::errc::ok) continue;
                                 if (std::holds_alternative<protocol::p3::get_time>(rec.body)) {
                                   self->write(std::make_shared<std::vector<std::uint8_t>>(
                                       self->owner.arena_.get_time_reply(self->owner.index_, utc_now_us())));
                                 } else if (auto* r = std::get_if<protocol::p3::resend>(&rec.body)) {
                                   auto bytes = self->owner.arena_.resend(
                                       self->owner.index_, r->from_passing.value_or(0), r->until_passing.value_or(0));
                                   if (!bytes.empty())
                                     self->write(std::make_shared<std::vector<std::uint8_t>>(std::move(bytes)));
                                 }
                               }
                               self->read();
                             });
    }
    void write(std::shared_ptr<std::vector<std::uint8_t>> bytes) {
      if (out.size() > 10000) return;  // a stuck reader: drop rather than grow
      out.push_back(std::move(bytes));
      if (!writing) flush();
    }
    void flush() {
      if (out.empty() || !open) {
        writing = false;
        return;
      }
      writing = true;
      asio::async_write(socket, asio::buffer(*out.front()),
                        [self = shared_from_this()](boost::system::error_code ec, std::size_t) {
                          if (ec) {
                            self->open = false;
                            return;
                          }
                          self->out.pop_front();
                          self->flush();
                        });
    }
  };
  void accept() {
    acceptor_.async_accept([this](boost::system::error_code ec, tcp::socket s) {
      if (!ec) {
        auto c = std::make_shared<client>(std::move(s), *this);
        clients_.push_back(c);
        c->read();
      }
      accept();
    });
  }
  sim::arena& arena_;
  std::size_t index_;
  tcp::acceptor acceptor_;
  std::vector<std::shared_ptr<client>> clients_;
};

/// The phones' datagrams of one tick, sent with sendmmsg (the sender must not be what limits
/// a load test): JSON phones share one socket, each CSV phone has its own, since the server
/// keeps a CSV column map per sender address.
class phone_sender {
 public:
  phone_sender(asio::io_context& io, const sim::scenario& sc) : shared_{udp::socket(io, udp::v4()), {}} {
    for (std::size_t i = 0; i < sc.skaters.size(); ++i)
      if (sc.skaters[i].csv) own_.emplace(i, socket_batch{udp::socket(io, udp::v4()), {}});
  }
  void add(std::size_t skater, const std::vector<std::uint8_t>& bytes) {
    auto it = own_.find(skater);
    (it == own_.end() ? shared_ : it->second).datagrams.push_back(&bytes);
  }
  /// Sends this tick's datagrams to `to`; returns how many were given to the kernel.
  std::size_t send(const udp::endpoint& to) {
    std::size_t n = send(shared_, to);
    for (auto& [i, b] : own_) n += send(b, to);
    return n;
  }
  void clear() {
    shared_.datagrams.clear();
    for (auto& [i, b] : own_) b.datagrams.clear();
  }

 private:
  struct socket_batch {
    udp::socket socket;
    std::vector<const std::vector<std::uint8_t>*> datagrams;
  };
  std::size_t send(socket_batch& b, const udp::endpoint& to) {
    const std::size_t n = b.datagrams.size();
    if (n == 0) return 0;
    iov_.resize(n);
    msgs_.assign(n, mmsghdr{});
    for (std::size_t k = 0; k < n; ++k) {
      iov_[k] = {const_cast<std::uint8_t*>(b.datagrams[k]->data()), b.datagrams[k]->size()};
      msgs_[k].msg_hdr.msg_name = const_cast<sockaddr*>(to.data());
      msgs_[k].msg_hdr.msg_namelen = static_cast<socklen_t>(to.size());
      msgs_[k].msg_hdr.msg_iov = &iov_[k];
      msgs_[k].msg_hdr.msg_iovlen = 1;
    }
    std::size_t done = 0;
    while (done < n) {
      const int r = ::sendmmsg(b.socket.native_handle(), msgs_.data() + done, static_cast<unsigned>(n - done), 0);
      if (r > 0)
        done += static_cast<std::size_t>(r);
      else if (r < 0 && errno == EINTR)
        continue;
      else
        ++done;  // refused (no server yet) or full: that datagram is lost, as on Wi-Fi
    }
    return n;
  }
  socket_batch shared_;
  std::map<std::size_t, socket_batch> own_;
  std::vector<iovec> iov_;
  std::vector<mmsghdr> msgs_;
};

}  // namespace

int main(int argc, char** argv) {
  std::string config_path = RINKNAV_SOURCE_DIR "/config/sormarka.json", server_host = "127.0.0.1", truth_path,
              session_path;
  std::optional<std::uint16_t> imu_port, mirror_port;
  std::uint64_t seed = 1;
  double duration_s = 1e7;       // the demo runs until stopped
  double start_spacing_s = 2.0;  // --skater starts: 3 s, then one every this
  std::vector<std::string> skater_args, dead;
  std::string calibration_arg;  // ID=FILE
  std::string port_file, imu_port_file;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "rinknav-sim: %s needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--config")
      config_path = value();
    else if (a == "--server")
      server_host = value();
    else if (a == "--imu-port")
      imu_port = static_cast<std::uint16_t>(std::stoi(value()));
    else if (a == "--seed")
      seed = std::stoull(value());
    else if (a == "--duration")
      duration_s = std::stod(value());
    else if (a == "--skater")
      skater_args.push_back(value());
    else if (a == "--dead")
      dead.push_back(value());
    else if (a == "--truth")
      truth_path = value();
    else if (a == "--session")
      session_path = value();
    else if (a == "--calibration-recording")
      calibration_arg = value();
    else if (a == "--port-file")
      port_file = value();
    else if (a == "--imu-port-file")
      imu_port_file = value();
    else if (a == "--start-spacing")
      start_spacing_s = std::stod(value());
    else if (a == "--mirror-imu-port")
      mirror_port = static_cast<std::uint16_t>(std::stoi(value()));
    else if (a == "--help" || a == "-h") {
      usage();
      return 0;
    } else {
      usage();
      return 2;
    }
  }
  std::string err;
  auto cfg = config::load(config_path, err);
  if (!cfg) {
    std::fprintf(stderr, "rinknav-sim: %s\n", err.c_str());
    return 2;
  }
  sim::scenario sc = sim::default_scenario(*cfg, seed, duration_s);
  if (!skater_args.empty()) {
    sc.skaters.clear();
    for (const auto& s : skater_args) {
      // ID=PATTERN[:MOUNT][:SPEED][:nophone]
      const auto eq = s.find('=');
      sim::skater_spec spec;
      spec.id = s.substr(0, eq);
      std::vector<std::string> parts;
      for (std::size_t p = eq == std::string::npos ? s.size() : eq + 1, q; p <= s.size(); p = q + 1) {
        q = s.find(':', p);
        if (q == std::string::npos) q = s.size();
        parts.push_back(s.substr(p, q - p));
      }
      bool ok = eq != std::string::npos && !parts.empty();
      if (ok) {
        auto pat = sim::parse_pattern(parts[0]);
        ok = pat.has_value();
        if (ok) spec.kind = *pat;
        if (spec.kind == sim::pattern::box)
          spec.mount = sim::mounting::box_flat, spec.cruise_mps = 5.0, spec.stroke_hz = 1.0;
      }
      for (std::size_t p = 1; ok && p < parts.size(); ++p) {
        if (auto m = sim::parse_mounting(parts[p]))
          spec.mount = *m;
        else if (parts[p] == "nophone")
          spec.phone = false;
        else if (parts[p] == "csv")
          spec.csv = true;
        else {
          char* end = nullptr;
          spec.cruise_mps = std::strtod(parts[p].c_str(), &end);
          ok = end && *end == 0 && spec.cruise_mps > 0 && spec.cruise_mps < 20;
        }
      }
      bool known = false;
      for (const auto& c : cfg->skaters) known |= c.id == spec.id;
      if (!ok || !known) {
        std::fprintf(stderr,
                     "rinknav-sim: --skater %s: expected ID=training|race|box[:back|arm|flat][:SPEED][:nophone][:csv] "
                     "with "
                     "an ID from the config\n",
                     s.c_str());
        return 2;
      }
      for (const auto& c : cfg->skaters)
        if (c.id == spec.id && (c.carrier == config::carrier::box) != (spec.kind == sim::pattern::box))
          std::fprintf(stderr, "rinknav-sim: warning: %s is simulated %s, but the config's \"carrier\" says %s\n",
                       spec.id.c_str(), spec.kind == sim::pattern::box ? "on a box" : "as a skater",
                       c.carrier == config::carrier::box ? "box" : "skater");
      spec.start_s = 3.0 + start_spacing_s * static_cast<double>(sc.skaters.size());
      sc.skaters.push_back(spec);
    }
  }
  sc.dead_decoders = dead;

  if (!calibration_arg.empty()) {
    const auto eq = calibration_arg.find('=');
    const std::string id = calibration_arg.substr(0, eq);
    const std::string path = eq == std::string::npos ? "" : calibration_arg.substr(eq + 1);
    const sim::arena arena(*cfg, sc, 1'765'650'000'000'000);
    const std::size_t index = arena.skater_index(id);
    if (eq == std::string::npos || index == sc.skaters.size() || arena.device(index).empty()) {
      std::fprintf(
          stderr,
          "rinknav-sim: --calibration-recording %s: expected ID=FILE with the ID of a simulated skater with a phone\n",
          calibration_arg.c_str());
      return 2;
    }
    std::ofstream out(path);
    out << arena.calibration_recording(index);
    if (!out) {
      std::fprintf(stderr, "rinknav-sim: cannot write %s\n", path.c_str());
      return 1;
    }
    std::fprintf(stderr, "rinknav-sim: %s's phone, six still positions, written to %s\n", id.c_str(), path.c_str());
    return 0;
  }

  std::ofstream truth;
  if (!truth_path.empty()) {
    truth.open(truth_path);
    truth << "t_utc_s,skater,x_m,y_m,station_m,lateral_m,speed_mps,path_m\n";
  }
  auto write_truth = [&](const std::vector<sim::truth_sample>& ts) {
    if (!truth.is_open()) return;
    for (const auto& t : ts) {
      if ((t.t_us / 10'000) % 10 != 0) continue;  // 10 Hz
      char line[200];
      std::snprintf(line, sizeof line, "%.3f,%s,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f\n", static_cast<double>(t.t_us) / 1e6,
                    sc.skaters[t.skater].id.c_str(), t.x_m, t.y_m, t.station_m, t.lateral_m, t.speed_mps, t.path_m);
      truth << line;
    }
  };

  if (!session_path.empty()) {
    // Offline: the inputs as rinknavd would have recorded them, in simulated time.
    if (duration_s > 1e6) duration_s = 120;
    sc.duration_s = duration_s;
    const std::int64_t start = 1'765'650'000'000'000;
    sim::arena arena(*cfg, sc, start);
    core::recorder out(session_path);  // the daemon's own recording format
    if (!out.ok()) {
      std::fprintf(stderr, "rinknav-sim: cannot write %s\n", session_path.c_str());
      return 1;
    }
    for (const auto& d : cfg->decoders) out.append(start, "open", "decoder:" + d.id, {});
    std::vector<sim::event> events;
    std::vector<sim::truth_sample> ts;
    for (std::int64_t t = start; t <= start + static_cast<std::int64_t>(duration_s * 1e6); t += 10'000) {
      events.clear();
      ts.clear();
      arena.run_until(t, events, &ts);
      write_truth(ts);
      if ((t - start) % 10'000'000 == 0) {  // the daemon's GET_TIME every 10 s, and the replies
        const auto request = protocol::p3::encode_get_time_request();
        for (std::size_t d = 0; d < cfg->decoders.size(); ++d) {
          const std::string src = "decoder:" + cfg->decoders[d].id;
          out.append(t, "tx", src, request);
          out.append(t + 2000, "data", src, arena.get_time_reply(d, t + 1000));
        }
      }
      for (const auto& e : events) {
        if (e.type == sim::event::kind::udp)
          out.append(e.deliver_us, "udp", "udp:127.0.0.1:" + std::to_string(40000 + e.index), e.bytes);
        else
          out.append(e.deliver_us, "data", "decoder:" + cfg->decoders[e.index].id, e.bytes);
      }
    }
    out.flush();
    std::fprintf(stderr, "rinknav-sim: wrote %.0f s of %zu skaters to %s\n", duration_s, sc.skaters.size(),
                 session_path.c_str());
    return 0;
  }

  asio::io_context io;
  sim::arena arena(*cfg, sc, utc_now_us());
  std::vector<std::unique_ptr<decoder_server>> servers;
  for (std::size_t i = 0; i < cfg->decoders.size(); ++i) {
    const auto& d = cfg->decoders[i];
    if (!d.host) continue;
    try {
      servers.push_back(
          std::make_unique<decoder_server>(io, arena, i, tcp::endpoint(asio::ip::make_address(*d.host), d.port)));
    } catch (const std::exception& e) {
      std::fprintf(stderr, "rinknav-sim: decoder %s: cannot listen on %s:%u: %s\n", d.id.c_str(), d.host->c_str(),
                   d.port, e.what());
      return 1;
    }
  }
  std::vector<decoder_server*> server_of(cfg->decoders.size(), nullptr);
  for (std::size_t i = 0, k = 0; i < cfg->decoders.size(); ++i)
    if (cfg->decoders[i].host) server_of[i] = servers[k++].get();
  if (!port_file.empty()) {
    nlohmann::json ports;
    ports["decoders"] = nlohmann::json::object();
    for (std::size_t i = 0; i < cfg->decoders.size(); ++i)
      if (server_of[i]) ports["decoders"][cfg->decoders[i].id] = server_of[i]->port();
    // Readers never see half a file.
    if (!core::write_file_atomically(port_file, ports.dump() + "\n"))
      std::fprintf(stderr, "rinknav-sim: cannot write %s\n", port_file.c_str());
  }
  phone_sender phones(io, sc);
  udp::endpoint imu_ep(asio::ip::make_address(server_host), imu_port.value_or(cfg->listen.imu_udp.port));
  bool imu_port_known = imu_port_file.empty();
  // The daemon's port file, once it is there: {"http":N,"imu_udp":N,...} (rinknavd --port-file).
  const auto read_imu_port = [&] {
    std::ifstream in(imu_port_file);
    const auto ports = nlohmann::json::parse(in, nullptr, false);  // absent or unreadable: not yet
    if (ports.is_discarded() || !ports.is_object() || !ports.contains("imu_udp") ||
        !ports["imu_udp"].is_number_unsigned())
      return;
    imu_ep.port(ports["imu_udp"].get<std::uint16_t>());
    imu_port_known = true;
    std::fprintf(stderr, "rinknav-sim: phones -> udp %s:%u (from %s)\n", server_host.c_str(), imu_ep.port(),
                 imu_port_file.c_str());
  };
  std::fprintf(stderr, "rinknav-sim: %zu skaters, phones -> udp %s:%u, %zu decoders listening (seed %llu)\n",
               sc.skaters.size(), server_host.c_str(), imu_ep.port(), servers.size(),
               static_cast<unsigned long long>(seed));

  asio::steady_timer timer(io);
  std::vector<sim::event> events;
  std::vector<sim::truth_sample> ts;
  std::uint64_t sent = 0;
  std::function<void()> tick = [&]() {
    events.clear();
    ts.clear();
    arena.run_until(utc_now_us(), events, truth.is_open() ? &ts : nullptr);
    write_truth(ts);
    if (!imu_port_known) read_imu_port();
    for (const auto& e : events) {
      if (e.type == sim::event::kind::udp) {
        if (imu_port_known) phones.add(e.index, e.bytes);
      } else if (server_of[e.index]) {
        server_of[e.index]->send(e.bytes);
      }
    }
    sent += phones.send(imu_ep);
    if (mirror_port) phones.send(udp::endpoint(imu_ep.address(), *mirror_port));
    phones.clear();
    // Each datagram near its delivery time: 1 ms, not bursts of 10 ms of every phone at once.
    timer.expires_after(std::chrono::milliseconds(1));
    timer.async_wait([&](boost::system::error_code ec) {
      if (!ec) tick();
    });
  };
  tick();
  asio::signal_set signals(io, SIGINT, SIGTERM);
  signals.async_wait([&](boost::system::error_code, int) {
    std::fprintf(stderr, "rinknav-sim: stopping (%llu datagrams sent)\n", static_cast<unsigned long long>(sent));
    io.stop();
  });
  io.run();
  return 0;
}
