// rinknav-watch: the daemon's live estimates in a terminal, like gpsd's cgps and gpspipe.
//   rinknav-watch [ws://HOST:PORT/ws] [--skater ID] [--json]
// Without --json: a table (skater, lap, speed, last lap, source, sigma) redrawn in place twice
// a second. With --json: every message the server sends, one JSON object per line, for
// scripts and recordings. Reconnects when the server goes away.
#include <utility>  // before Asio (STYLE.md, Boost 1.74 pitfall)

#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>

#include <unistd.h>
#include <chrono>
#include <cstdio>
#include <iostream>
#include <map>
#include <string>
#include <thread>

#include <nlohmann/json.hpp>

#include "protocol/messages.hpp"

namespace asio = boost::asio;
namespace beast = boost::beast;
using asio::ip::tcp;
using json = nlohmann::json;
namespace protocol = rinknav::protocol;

namespace {

struct row {
  std::string name;
  long lap = 0;
  double speed_mps = 0, sigma_pos = 0, sigma_speed = 0;
  std::optional<double> last_lap_s, stroke_hz;
  std::string source = "-";
  bool seen = false;
};

void draw(const std::map<std::string, row>& rows, const std::vector<std::string>& order, const std::string& url,
          const std::string& status) {
  std::string out = "\x1b[H\x1b[2J";  // home, clear: redrawn in place
  char line[256];
  std::snprintf(line, sizeof line, "rinknav-watch  %s  %s\n\n", url.c_str(), status.c_str());
  out += line;
  std::snprintf(line, sizeof line, "%-14s %4s %8s %7s %9s %8s %7s %8s\n", "SKATER", "LAP", "KM/H", "M/S", "LAST LAP",
                "SOURCE", "± M", "STROKE/S");
  out += line;
  for (const auto& id : order) {
    const row& r = rows.at(id);
    if (!r.seen) {
      std::snprintf(line, sizeof line, "%-14s %4s %8s %7s %9s %8s %7s %8s\n", r.name.c_str(), "-", "-", "-", "-", "-",
                    "-", "-");
    } else {
      char last[16] = "-", stroke[16] = "-";
      if (r.last_lap_s) std::snprintf(last, sizeof last, "%.2f", *r.last_lap_s);
      if (r.stroke_hz) std::snprintf(stroke, sizeof stroke, "%.2f", *r.stroke_hz);
      std::snprintf(line, sizeof line, "%-14s %4ld %8.1f %7.2f %9s %8s %7.1f %8s\n", r.name.c_str(), r.lap,
                    r.speed_mps * 3.6, r.speed_mps, last, r.source.c_str(), r.sigma_pos, stroke);
    }
    out += line;
  }
  std::fwrite(out.data(), 1, out.size(), stdout);
  std::fflush(stdout);
}

}  // namespace

int main(int argc, char** argv) {
  std::string url = "ws://127.0.0.1:8080/ws";
  std::optional<std::string> only;
  bool as_json = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--json")
      as_json = true;
    else if (a == "--skater" && i + 1 < argc)
      only = argv[++i];
    else if (a.rfind("ws://", 0) == 0)
      url = a;
    else {
      std::fprintf(stderr, "usage: rinknav-watch [ws://HOST:PORT/ws] [--skater ID] [--json]\n");
      return 2;
    }
  }
  const std::string rest = url.substr(5);
  const auto slash = rest.find('/');
  const std::string hostport = rest.substr(0, slash), target = slash == std::string::npos ? "/ws" : rest.substr(slash);
  const auto colon = hostport.rfind(':');
  const std::string host = colon == std::string::npos ? hostport : hostport.substr(0, colon);
  const std::string port = colon == std::string::npos ? "80" : hostport.substr(colon + 1);

  std::map<std::string, row> rows;
  std::vector<std::string> order;
  const bool tty = isatty(STDOUT_FILENO);
  for (double backoff_s = 0.5;; backoff_s = std::min(10.0, backoff_s * 2)) {
    try {
      asio::io_context io;
      tcp::resolver resolver(io);
      beast::websocket::stream<tcp::socket> ws(io);
      asio::connect(ws.next_layer(), resolver.resolve(host, port));
      ws.handshake(hostport, target);
      // The table: one frame of every skater 5 times a second; --json: each estimate as made.
      json sub = {{"type", "subscribe"}, {"rate_hz", as_json ? 0 : 5}, {"frames", !as_json}};
      sub["skaters"] = only ? json::array({*only}) : json("*");
      ws.write(asio::buffer(sub.dump()));
      backoff_s = 0.5;
      auto last_draw = std::chrono::steady_clock::now() - std::chrono::seconds(1);
      // A lap, wherever it comes: alone, in a frame's events or in the history.
      const auto take_lap = [&](const json& ev) {
        if (protocol::msg::lap l; ev.is_object() && ev.value("type", "") == "lap" &&
                                  protocol::msg::parse(ev.dump(), l) == protocol::errc::ok && rows.count(l.skater))
          rows[l.skater].last_lap_s = l.lap_time;
      };
      for (;;) {
        beast::flat_buffer buf;
        ws.read(buf);
        const std::string text = beast::buffers_to_string(buf.data());
        json m = json::parse(text, nullptr, false);
        if (!m.is_object()) continue;
        const std::string type = m.value("type", "");
        const std::string skater =
            m.contains("skater") && m["skater"].is_string() ? m["skater"].get<std::string>() : "";
        if (as_json) {
          if (!only || skater.empty() || skater == *only) std::cout << text << '\n' << std::flush;
          continue;
        }
        if (type == "hello") {
          for (const auto& s : m["skaters"]) {
            const std::string id = s["id"];
            if (only && id != *only) continue;
            if (!rows.count(id)) order.push_back(id);
            rows[id].name = s.value("name", id);
          }
        } else if (type == "lap") {  // alone: before its subscribe took effect, a client takes no frames
          take_lap(m);
        } else if (type == "history") {  // opened mid-session: her last lap so far
          if (const auto skaters = m.find("skaters"); skaters != m.end() && skaters->is_array())
            for (const auto& s : *skaters)
              if (const auto events = s.find("events"); s.is_object() && events != s.end() && events->is_array())
                for (const auto& ev : *events) take_lap(ev);
        } else if (std::vector<protocol::msg::estimate> frame;
                   type == "estimates" && protocol::msg::parse(text, frame) == protocol::errc::ok) {
          for (const auto& e : frame) {
            if (!rows.count(e.skater)) continue;
            row& r = rows[e.skater];
            r.seen = true;
            r.lap = static_cast<long>(e.lap);
            r.speed_mps = e.speed;
            r.sigma_pos = e.sigma_pos;
            r.source = protocol::msg::source_name(e.src);
            r.stroke_hz = e.stroke_rate_hz;
          }
          // the frame's events (passings, laps, ...) since the last one
          if (const auto events = m.find("events"); events != m.end() && events->is_array())
            for (const auto& ev : *events) take_lap(ev);
        }
        const auto now = std::chrono::steady_clock::now();
        if (now - last_draw > std::chrono::milliseconds(500)) {
          last_draw = now;
          if (tty)
            draw(rows, order, url, "live");
          else {  // not a terminal: one table per second, no escape codes
            for (const auto& id : order) {
              const row& r = rows[id];
              std::printf("%s lap=%ld speed_kmh=%.1f source=%s sigma_m=%.1f", r.name.c_str(), r.lap, r.speed_mps * 3.6,
                          r.source.c_str(), r.sigma_pos);
              if (r.last_lap_s) std::printf(" last_lap_s=%.2f", *r.last_lap_s);
              std::printf("\n");
            }
            std::fflush(stdout);
          }
        }
      }
    } catch (const std::exception& e) {
      if (tty && !as_json)
        draw(rows, order, url, std::string("connection lost (") + e.what() + "), retrying…");
      else
        std::fprintf(stderr, "rinknav-watch: %s: %s, retrying in %.1f s\n", url.c_str(), e.what(), backoff_s);
      std::this_thread::sleep_for(std::chrono::milliseconds(static_cast<int>(backoff_s * 1000)));
    }
  }
}
