// Integration tests: the real rinknavd on loopback, a simulated decoder, phones over UDP and
// dashboards over WebSocket. GIVEN/WHEN/THEN in the comments; every wait is bounded.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <set>
#include <sstream>
#include <thread>

#include <mosquitto.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <mutex>

#include "protocol/bridge_hello.hpp"
#include "protocol/messages.hpp"
#include "protocol/p3.hpp"
#include "server/daemon_harness.hpp"
#include "support/schema_check.hpp"

using namespace rinknav::test;
using namespace std::chrono_literals;

namespace {

constexpr std::int64_t two_hours_us = 2LL * 3600 * 1000000;
constexpr std::uint32_t ada_transponder = 102758186;

json base_config(int decoder_port) {
  json c = json::parse(R"({
    "listen": {"http": "127.0.0.1:0", "imu_udp": "127.0.0.1:0", "bridge_tcp": "127.0.0.1:0"},
    "rink": {"name": "Test Arena", "straight_m": 110.43, "inner_radius_m": 26.0, "lane_width_m": 4.0},
    "loops": [{"name": "finish", "s_m": 0.79, "decoder": "d1"}, {"name": "curve", "s_m": 152.06, "decoder": "d2"}],
    "decoders": [{"id": "d1", "host": "127.0.0.1", "port": 1, "decoder_id": 786640},
                 {"id": "d2", "decoder_id": 786641}],
    "skaters": [{"id": "s1", "name": "Ada", "transponder": 102758186, "imu_device": "ada-iphone"},
                {"id": "s2", "name": "Bo", "transponder": 5}]
  })");
  c["decoders"][0]["port"] = decoder_port;
  return c;
}

std::string sensorlog_record(const std::string& device, double t_sensor, double wz) {
  char buf[512];
  std::snprintf(
      buf, sizeof buf,
      R"({"deviceID":"%s","accelerometerTimestamp_sinceReboot":"%.6f","accelerometerAccelerationX":"0.0",)"
      R"("accelerometerAccelerationY":"0.0","accelerometerAccelerationZ":"-1.0","gyroTimestamp_sinceReboot":"%.6f",)"
      R"("gyroRotationX":"0.0","gyroRotationY":"0.0","gyroRotationZ":"%.5f"})",
      device.c_str(), t_sensor, t_sensor, wz);
  return buf;
}

/// A dashboard that subscribes to everything and then never reads (a tablet gone to sleep),
/// with its receive buffer set before it connects if asked.
std::unique_ptr<boost::beast::websocket::stream<tcp::socket>> silent_subscriber(asio::io_context& ioc, int http_port,
                                                                                int receive_buffer_bytes = 0) {
  auto ws = std::make_unique<boost::beast::websocket::stream<tcp::socket>>(ioc);
  ws->next_layer().open(tcp::v4());
  if (receive_buffer_bytes > 0)
    ws->next_layer().set_option(asio::socket_base::receive_buffer_size(receive_buffer_bytes));
  ws->next_layer().connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), static_cast<unsigned short>(http_port)));
  ws->handshake("127.0.0.1", "/ws");
  ws->write(asio::buffer(std::string(R"({"type":"subscribe","skaters":"*","rate_hz":0})")));
  return ws;
}

auto is_type(const char* t) {
  return [t](const json& m) { return m.is_object() && m.value("type", "") == t; };
}

}  // namespace

TEST_CASE("rinknavd: hello, passings through a decoder clock 2 h off, laps", "[server][daemon]") {
  // GIVEN a decoder whose RTC is 2 hours ahead of UTC and a running daemon dialling it
  fake_decoder dec(two_hours_us, 786640);
  daemon_process d(base_config(dec.port()));
  ws_client ws(d.http_port());
  // THEN the first message is a hello that matches its schema and the config
  auto hello = ws.wait_for(is_type("hello"), 5s);
  REQUIRE(hello.is_object());
  CHECK(schema_violation(load_json_file(std::string(RINKNAV_SCHEMA_DIR) + "/hello.schema.json"), hello) == "");
  CHECK(hello["rink"]["name"] == "Test Arena");
  CHECK_THAT(hello["rink"]["lap_m"].get<double>(), Catch::Matchers::WithinAbs(387.3635, 0.001));
  CHECK(hello["loops"].size() == 2);
  CHECK(hello["skaters"][0]["name"] == "Ada");
  // WHEN the daemon has asked the decoder for its time
  REQUIRE(wait_until([&] { return dec.get_time_requests > 0; }, 5s));
  auto status = ws.wait_for(
      [](const json& m) {
        return m.value("type", "") == "status" && m["decoders"][0].value("clock_source", "") == "get_time";
      },
      5s);
  REQUIRE(status.is_object());
  CHECK_THAT(status["decoders"][0]["clock_offset_s"].get<double>(), Catch::Matchers::WithinAbs(7200.0, 0.05));
  // AND a crossing 0.8 s ago is reported now (decoders report late), then a lap 31.234 s later
  const auto crossing_us = utc_now_us() - 800000;
  const auto rtc1 = static_cast<std::uint64_t>(crossing_us + two_hours_us);
  dec.send_passing(100, ada_transponder, rtc1);
  dec.send_passing(101, 999, rtc1 + 1000);  // a transponder nobody has
  dec.send_passing(102, ada_transponder, rtc1 + 31234000);
  // THEN the passing carries the crossing's UTC time, not the arrival time nor the RTC
  auto p = ws.wait_for(
      [](const json& m) { return m.value("type", "") == "passing" && m.value("passing_number", 0) == 100; }, 5s);
  REQUIRE(p.is_object());
  CHECK(schema_violation(load_json_file(std::string(RINKNAV_SCHEMA_DIR) + "/passing.schema.json"), p) == "");
  CHECK(p["skater"] == "s1");
  CHECK(p["loop"] == "finish");
  CHECK(p["rtc_time_us"].get<std::uint64_t>() == rtc1);
  CHECK_THAT(p["t"].get<double>(), Catch::Matchers::WithinAbs(crossing_us / 1e6, 0.05));
  auto nobody = ws.wait_for(
      [](const json& m) { return m.value("type", "") == "passing" && m.value("passing_number", 0) == 101; }, 5s);
  REQUIRE(nobody.is_object());
  CHECK(nobody["skater"].is_null());
  CHECK(nobody["transponder"] == 999);
  // AND the lap time is the exact decoder-time difference
  auto lap = ws.wait_for(is_type("lap"), 5s);
  REQUIRE(lap.is_object());
  CHECK(lap["skater"] == "s1");
  CHECK(lap["lap"] == 1);
  CHECK(lap["lap_time"].get<double>() == 31.234);
  // AND a skater with a passing gets estimates even without a phone (loops only)
  auto est = ws.wait_for([](const json& m) { return m.value("type", "") == "estimate" && m["skater"] == "s1"; }, 5s);
  REQUIRE(est.is_object());
  CHECK(est["source"] == "loops");
  CHECK(schema_violation(load_json_file(std::string(RINKNAV_SCHEMA_DIR) + "/estimate.schema.json"), est) == "");
  // AND a dashboard that connects now gets, right after the hello, the session so far: her lap
  // as it was sent, and her speed of the last seconds (not an empty page)
  ws_client late(d.http_port());
  REQUIRE(late.wait_for(is_type("history"), 5s).is_object());
  const auto first_two = late.messages();
  REQUIRE(first_two.size() >= 2);
  CHECK(first_two[0]["type"] == "hello");
  const auto history = first_two[1];
  CHECK(history["type"] == "history");
  CHECK(schema_violation(load_json_file(std::string(RINKNAV_SCHEMA_DIR) + "/history.schema.json"), history) == "");
  REQUIRE(history["skaters"].size() == 1);  // Bo and the unknown transponder have nothing to show
  const auto& ada = history["skaters"][0];
  CHECK(ada["skater"] == "s1");
  bool lap_kept = false;
  for (const auto& ev : ada["events"]) lap_kept = lap_kept || ev == lap;
  CHECK(lap_kept);
  REQUIRE(!ada["speeds"].empty());
  CHECK(ada["speeds"].back()[0].get<double>() == est["t"].get<double>());  // her estimate, at 4 Hz at most
  for (std::size_t i = 1; i < ada["speeds"].size(); ++i)
    CHECK(ada["speeds"][i][0].get<double>() - ada["speeds"][i - 1][0].get<double>() >= 0.25 - 1e-6);
}

TEST_CASE("rinknavd: a decoder that drops and comes back loses no passing (RESEND)", "[server][daemon]") {
  // GIVEN a connected decoder that has delivered passing 10
  fake_decoder dec(0, 786640);
  daemon_process d(base_config(dec.port()));
  ws_client ws(d.http_port());
  REQUIRE(wait_until([&] { return dec.get_time_requests > 0; }, 5s));
  const auto now_rtc = dec.rtc_now_us();
  dec.send_passing(10, ada_transponder, now_rtc);
  REQUIRE(ws.wait_for([](const json& m) { return m.value("passing_number", 0) == 10; }, 5s).is_object());
  // WHEN the link drops, passings 11 and 12 happen while it is down, and it comes back
  dec.drop_connection();
  dec.store_passing(11, 5, now_rtc + 1000000);
  dec.store_passing(12, ada_transponder, now_rtc + 2000000);
  REQUIRE(wait_until([&] { return dec.connections >= 2; }, 5s));  // redialled within the backoff
  REQUIRE(wait_until([&] { return dec.get_time_requests >= 2; }, 5s));
  dec.send_passing(13, 5, now_rtc + 3000000);
  // THEN the daemon asks RESEND for exactly the gap, and every passing arrives once
  REQUIRE(wait_until([&] { return dec.resend_requests > 0; }, 5s));
  CHECK(dec.last_resend_from == 11u);
  CHECK(dec.last_resend_until == 12u);
  for (int n : {10, 11, 12, 13}) {
    INFO("passing " << n);
    CHECK(
        ws.wait_for(
              [n](const json& m) { return m.value("type", "") == "passing" && m.value("passing_number", 0) == n; }, 5s)
            .is_object());
  }
  CHECK(ws.count([](const json& m) { return m.value("type", "") == "passing"; }) == 4);
}

TEST_CASE("rinknavd: a decoder link cut without a FIN is noticed by its silence, redialed, its gap resent",
          "[server][daemon]") {
  // GIVEN a dialed decoder (silent for 2 s means cut) that has delivered passing 10
  fake_decoder dec(0, 786640);
  json cfg = base_config(dec.port());
  cfg["decoders"][0]["silence_s"] = 2.0;
  daemon_process d(cfg);
  ws_client ws(d.http_port());
  REQUIRE(wait_until([&] { return dec.get_time_requests > 0; }, 5s));
  const auto now_rtc = dec.rtc_now_us();
  dec.send_passing(10, ada_transponder, now_rtc);
  REQUIRE(ws.wait_for([](const json& m) { return m.value("passing_number", 0) == 10; }, 5s).is_object());
  // AND STATUS keeps it alive past its silence limit
  std::this_thread::sleep_for(3s);
  CHECK(dec.connections == 1);
  // WHEN the cable is pulled (no FIN: the socket stays open, nothing comes) while passings 11
  // and 12 happen
  const auto cut_at = std::chrono::steady_clock::now();
  dec.go_silent();
  dec.store_passing(11, 5, now_rtc + 1000000);
  dec.store_passing(12, ada_transponder, now_rtc + 2000000);
  // THEN the daemon cuts the link within its silence limit and redials (and the link is back)
  REQUIRE(wait_until([&] { return dec.connections >= 2; }, 8s));
  const double noticed_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - cut_at).count();
  INFO("redialed " << noticed_s << " s after the cut");
  CHECK(noticed_s >= 1.5);
  CHECK(noticed_s <= 5.0);
  CHECK(d.log().find("link cut") != std::string::npos);
  CHECK(metric(d.http_port(), "rinknav_silent_links_cut_total") == 1);
  // AND the next passing shows the gap: RESEND brings 11 and 12, each published once with
  // the decoder's exact time
  REQUIRE(wait_until([&] { return dec.get_time_requests >= 2; }, 5s));
  dec.send_passing(13, 5, now_rtc + 3000000);
  REQUIRE(wait_until([&] { return dec.resend_requests > 0; }, 5s));
  for (int n : {10, 11, 12, 13}) {
    INFO("passing " << n);
    const auto p = ws.wait_for(
        [n](const json& m) { return m.value("type", "") == "passing" && m.value("passing_number", 0) == n; }, 5s);
    REQUIRE(p.is_object());
    CHECK(p["rtc_time_us"].get<std::uint64_t>() == now_rtc + static_cast<std::uint64_t>(n - 10) * 1000000);
  }
  CHECK(ws.count([](const json& m) { return m.value("type", "") == "passing"; }) == 4);
}

TEST_CASE("rinknavd: phone clock seconds off, unknown devices, late passings", "[server][daemon]") {
  fake_decoder dec(two_hours_us, 786640);
  daemon_process d(base_config(dec.port()));
  ws_client ws(d.http_port());
  REQUIRE(wait_until([&] { return dec.get_time_requests > 0; }, 5s));
  // GIVEN the skater was seen at the finish loop
  dec.send_passing(1, ada_transponder, dec.rtc_now_us() - 300000);
  REQUIRE(ws.wait_for(is_type("passing"), 5s).is_object());
  // WHEN her phone streams 100 Hz SensorLog whose clock reads 1000 s (booted recently) and an
  // unassigned phone streams too
  const double sensor0 = 1000.0;
  const auto start_us = utc_now_us();
  for (int k = 0; k < 150; ++k) {
    send_udp(d.udp_port(), sensorlog_record("ada-iphone", sensor0 + k * 0.01, 0.0));
    if (k % 10 == 0) send_udp(d.udp_port(), sensorlog_record("stranger-phone", 5.0 + k * 0.01, 0.0));
    wait_until([&] { return utc_now_us() >= start_us + (k + 1) * 10000; }, 50ms);  // pace at 100 Hz
  }
  // THEN status shows the phone with its clock offset (server UTC − sensor clock) and rate,
  // and the stranger among unknown devices
  auto st = ws.wait_for(
      [](const json& m) {
        return m.value("type", "") == "status" && !m["devices"].empty() && !m["unknown_devices"].empty();
      },
      6s);
  REQUIRE(st.is_object());
  CHECK(schema_violation(load_json_file(std::string(RINKNAV_SCHEMA_DIR) + "/status.schema.json"), st) == "");
  CHECK(st["devices"][0]["device"] == "ada-iphone");
  CHECK(st["devices"][0]["skater"] == "s1");
  CHECK_THAT(st["devices"][0]["clock_offset_s"].get<double>(),
             Catch::Matchers::WithinAbs(start_us / 1e6 - sensor0, 0.05));
  CHECK(st["unknown_devices"][0]["device"] == "stranger-phone");
  // AND estimates of s1 carry server UTC times (not the phone's 1000 s)
  auto est = ws.wait_for([](const json& m) { return m.value("type", "") == "estimate" && m["skater"] == "s1"; }, 5s);
  REQUIRE(est.is_object());
  CHECK_THAT(est["t"].get<double>(), Catch::Matchers::WithinAbs(utc_now_us() / 1e6, 3.0));
  // WHEN a passing arrives 1.2 s after its crossing, and one 30 s late (beyond the history)
  dec.send_passing(2, ada_transponder, dec.rtc_now_us() - 1200000);
  dec.send_passing(3, ada_transponder, dec.rtc_now_us() - 30000000);
  // THEN the first is fused at its own time and the second is counted as too old, not lost
  REQUIRE(wait_until(
      [&] { return http_get(d.http_port(), "/metrics").second.find("outcome=\"too_old\"} 1") != std::string::npos; },
      5s));
  const auto metrics = http_get(d.http_port(), "/metrics").second;
  CHECK(metrics.find("rinknav_passing_outcomes_total{outcome=\"accepted\"}") != std::string::npos);
  CHECK(metrics.find("rinknav_imu_samples_total{device=\"ada-iphone\"} 150") != std::string::npos);
  CHECK(metric(d.http_port(), "rinknav_filter_step_seconds_count") == 150 / 16);  // one sample in 16 timed
  CHECK(metric(d.http_port(), "rinknav_filter_step_seconds_sum") > 0);
  CHECK(metrics.find("rinknav_imu_samples_dropped_total{reason=\"unknown_device\"} 15") != std::string::npos);
  // AND all three are published (counted before the dashboard has read them: on a loaded
  // machine the last two were still on their way)
  CHECK(wait_until([&] { return ws.count([](const json& m) { return m.value("type", "") == "passing"; }) == 3; }, 5s));
}

TEST_CASE("rinknavd: junk is counted, a subscriber gets its skaters at its rate", "[server][daemon]") {
  fake_decoder dec(0, 786640);
  daemon_process d(base_config(dec.port()));
  // GIVEN a client subscribed to s1 at 50 Hz
  ws_client fast(d.http_port(), R"({"type":"subscribe","skaters":["s1"],"rate_hz":50})");
  REQUIRE(wait_until([&] { return dec.get_time_requests > 0; }, 5s));
  // AND both skaters seen at the finish loop, so both have estimates (s2 from the loops)
  dec.send_passing(1, ada_transponder, dec.rtc_now_us());
  dec.send_passing(2, 5, dec.rtc_now_us());
  // WHEN s1's phone streams at 200 Hz (with junk datagrams mixed in) for 2 s
  const auto start_us = utc_now_us();
  for (int k = 0; k < 400; ++k) {
    send_udp(d.udp_port(), sensorlog_record("ada-iphone", 50.0 + k * 0.005, 0.3));
    if (k % 50 == 0) send_udp(d.udp_port(), "\x01\x02 not a record");
    if (k % 50 == 0) send_udp(d.udp_port(), R"({"accelerometerTimestamp_sinceReboot":"1",)");
    wait_until([&] { return utc_now_us() >= start_us + (k + 1) * 5000; }, 50ms);
  }
  REQUIRE(wait_until(
      [&] {
        return http_get(d.http_port(), "/metrics")
                   .second.find("rinknav_imu_samples_total{device=\"ada-iphone\"} 400") != std::string::npos;
      },
      5s));
  // THEN it received s1's estimates at 50 Hz of their own time (one in four of the phone's
  // 200), and none of s2's although s2's were published
  std::vector<double> t_s;
  for (const auto& m : fast.messages())
    if (m.value("type", "") == "estimate") {
      CHECK(m["skater"] == "s1");
      if (m["t"].get<double>() >= start_us / 1e6)
        t_s.push_back(m["t"].get<double>());  // the phone's, not the ticks' before
    }
  REQUIRE(t_s.size() >= 30);
  const double rate_hz = static_cast<double>(t_s.size() - 1) / (t_s.back() - t_s.front());
  INFO(t_s.size() << " estimates at " << rate_hz << " Hz of estimate time");
  CHECK(rate_hz <= 50.0 * 1.15);
  CHECK(rate_hz >= 50.0 * 0.6);
  ws_client everyone(d.http_port(), R"({"type":"subscribe","skaters":["s2"],"rate_hz":0})");
  CHECK(everyone.wait_for([](const json& m) { return m.value("type", "") == "estimate" && m["skater"] == "s2"; }, 5s)
            .is_object());
  // AND the junk was counted, by reason
  const auto metrics = http_get(d.http_port(), "/metrics").second;
  CHECK(metrics.find("rinknav_rejected_total{port=\"imu_udp\",reason=\"unknown_format\"} 8") != std::string::npos);
  CHECK(metrics.find("rinknav_rejected_total{port=\"imu_udp\",reason=\"json\"} 8") != std::string::npos);
  CHECK(metrics.find("rinknav_websocket_clients 2") != std::string::npos);
}

TEST_CASE("rinknavd: a dashboard asking for frames gets every skater's latest estimate in one message a tick",
          "[server][daemon]") {
  fake_decoder dec(0, 786640);
  daemon_process d(base_config(dec.port()));
  // GIVEN a dashboard taking frames of everyone at 10 Hz, one taking frames of s1 at 25 Hz,
  // and a client taking each of s1's estimates one by one
  ws_client all(d.http_port(), R"({"type":"subscribe","skaters":"*","rate_hz":10,"frames":true})");
  ws_client one(d.http_port(), R"({"type":"subscribe","skaters":["s1"],"rate_hz":25,"frames":true})");
  ws_client each(d.http_port(), R"({"type":"subscribe","skaters":["s1"],"rate_hz":0})");
  REQUIRE(wait_until([&] { return dec.get_time_requests > 0; }, 5s));
  dec.send_passing(1, ada_transponder, dec.rtc_now_us());
  dec.send_passing(2, 5, dec.rtc_now_us());
  // WHEN s1's phone streams at 100 Hz for 2 s
  const auto start_us = utc_now_us();
  for (int k = 0; k < 200; ++k) {
    send_udp(d.udp_port(), sensorlog_record("ada-iphone", 50.0 + k * 0.01, 0.3));
    wait_until([&] { return utc_now_us() >= start_us + (k + 1) * 10'000; }, 50ms);
  }
  REQUIRE(
      wait_until([&] { return metric(d.http_port(), "rinknav_imu_samples_total{device=\"ada-iphone\"}") == 200; }, 5s));
  std::this_thread::sleep_for(200ms);
  // THEN the frames clients got frames and no single estimate, the events as they happened
  const auto frames_of = [&](ws_client& c) {
    std::vector<json> frames;
    for (const auto& m : c.messages()) {
      CHECK(m.value("type", "") != "estimate");
      if (m.value("type", "") == "estimates" && m["t"].get<double>() >= start_us / 1e6) frames.push_back(m);
    }
    return frames;
  };
  const auto everyone = frames_of(all);
  // s1's frames from the first that holds her: a frame holds the skaters heard from in the last
  // 2 s, and her passing's estimate can age out before the phone's first one (a loaded machine)
  auto only_s1 = frames_of(one);
  while (!only_s1.empty() && only_s1.front()["estimates"].empty()) only_s1.erase(only_s1.begin());
  // the passings in the frames' events, in order, none on its own; the one-by-one client has them alone
  const auto is_passing = [](const json& m) { return m.value("type", "") == "passing"; };
  const auto passings_in_frames = [&](ws_client& c) {
    std::vector<std::int64_t> numbers;
    for (const auto& m : c.messages())
      if (m.value("type", "") == "estimates" && m.contains("events"))
        for (const auto& e : m["events"])
          if (is_passing(e)) numbers.push_back(e["passing_number"].get<std::int64_t>());
    return numbers;
  };
  CHECK(all.count(is_passing) == 0);
  CHECK(one.count(is_passing) == 0);
  CHECK(passings_in_frames(all) == std::vector<std::int64_t>{1, 2});
  CHECK(passings_in_frames(one) == std::vector<std::int64_t>{1, 2});
  CHECK(each.count(is_passing) == 2);
  const auto frame_schema = load_json_file(std::string(RINKNAV_SCHEMA_DIR) + "/estimates.schema.json");
  for (const auto& m : all.messages())
    if (m.value("type", "") == "estimates" && m.contains("events")) CHECK(schema_violation(frame_schema, m) == "");
  // at their rate of frame time (25 Hz ticks; 10 Hz takes every 2nd or 3rd)
  const auto rate_of = [](const std::vector<json>& f) {
    return static_cast<double>(f.size() - 1) / (f.back()["t"].get<double>() - f.front()["t"].get<double>());
  };
  REQUIRE(everyone.size() >= 10);
  REQUIRE(only_s1.size() >= 25);
  CHECK(rate_of(everyone) <= 10 * 1.15);
  CHECK(rate_of(everyone) >= 10 * 0.8);
  CHECK(rate_of(only_s1) <= 25 * 1.15);
  CHECK(rate_of(only_s1) >= 25 * 0.8);
  // each frame of everyone holds both skaters (s2 from the loops), s1's only s1
  const auto ids = [](const json& frame) {
    std::set<std::string> s;
    for (const auto& e : frame["estimates"]) s.insert(e["skater"].get<std::string>());
    return s;
  };
  CHECK(ids(everyone.back()) == std::set<std::string>{"s1", "s2"});
  for (const auto& f : only_s1) CHECK(ids(f) == std::set<std::string>{"s1"});
  // and s1's estimate in a frame is one of those the one-by-one client got, the latest at the
  // frame's time
  std::map<double, json> single;
  for (const auto& m : each.messages())
    if (m.value("type", "") == "estimate") single[m["t"].get<double>()] = m;
  REQUIRE(single.size() >= 150);
  int matched = 0;
  for (const auto& f : only_s1) {
    REQUIRE(f["estimates"].size() == 1);
    const auto& e = f["estimates"][0];
    std::vector<rinknav::protocol::msg::estimate> parsed;
    REQUIRE(rinknav::protocol::msg::parse(f.dump(), parsed) == rinknav::protocol::errc::ok);
    const auto it = single.find(e["t"].get<double>());
    REQUIRE(it != single.end());
    CHECK(it->second["x"] == e["x"]);
    CHECK(it->second["speed"] == e["speed"]);
    CHECK(e["t"].get<double>() <= f["t"].get<double>() + 0.011);  // made by the frame's tick
    ++matched;
  }
  CHECK(matched == static_cast<int>(only_s1.size()));
}

namespace {
/// A real mosquitto broker on a free loopback port (scripts/test installs the package).
struct mosquitto_broker {
  int port = 0;
  pid_t pid = -1;
  mosquitto_broker() {
    asio::io_context io;
    tcp::acceptor probe(io, tcp::endpoint(asio::ip::make_address("127.0.0.1"), 0));
    port = probe.local_endpoint().port();
  }
  void start() {
    const std::string p = std::to_string(port);
    pid = ::fork();
    if (pid == 0) {
      ::execl("/usr/sbin/mosquitto", "mosquitto", "-p", p.c_str(), static_cast<char*>(nullptr));
      ::_exit(127);
    }
  }
  ~mosquitto_broker() {
    if (pid > 0) {
      ::kill(pid, SIGTERM);
      ::waitpid(pid, nullptr, 0);
    }
  }
};

/// A subscriber to topic/# (QoS 1): each message's topic, delivered QoS and payload.
struct mqtt_subscriber {
  struct message {
    std::string topic;
    int qos;
    std::string payload;
  };
  std::mutex mu;
  std::vector<message> got;
  mosquitto* mosq = nullptr;
  std::atomic<bool> subscribed{false};
  mqtt_subscriber(int port, const std::string& topic) {
    mosquitto_lib_init();
    mosq = mosquitto_new(nullptr, true, this);
    mosquitto_connect_callback_set(mosq, [](mosquitto* m, void* self, int rc) {
      if (rc == 0) mosquitto_subscribe(m, nullptr, static_cast<mqtt_subscriber*>(self)->filter.c_str(), 1);
    });
    mosquitto_subscribe_callback_set(mosq, [](mosquitto*, void* self, int, int, const int*) {
      static_cast<mqtt_subscriber*>(self)->subscribed = true;
    });
    mosquitto_message_callback_set(mosq, [](mosquitto*, void* self, const mosquitto_message* m) {
      auto* me = static_cast<mqtt_subscriber*>(self);
      std::lock_guard lock(me->mu);
      me->got.push_back({m->topic, m->qos, std::string(static_cast<const char*>(m->payload), m->payloadlen)});
    });
    filter = topic + "/#";
    mosquitto_connect_async(mosq, "127.0.0.1", port, 30);
    mosquitto_loop_start(mosq);
  }
  ~mqtt_subscriber() {
    mosquitto_disconnect(mosq);
    mosquitto_loop_stop(mosq, true);
    mosquitto_destroy(mosq);
  }
  std::vector<message> messages() {
    std::lock_guard lock(mu);
    return got;
  }
  std::string filter;
};
}  // namespace

TEST_CASE("rinknavd: with mqtt.url its messages reach a real broker, per skater, and a broker started later is found",
          "[server][daemon][mqtt]") {
  fake_decoder dec(0, 786640);
  mosquitto_broker broker;
  // GIVEN a daemon publishing to a broker that is not there yet
  auto cfg = base_config(dec.port());
  cfg["mqtt"] = {{"url", "mqtt://127.0.0.1:" + std::to_string(broker.port)}, {"topic", "rinks/test"}, {"rate_hz", 5}};
  daemon_process d(cfg);
  REQUIRE(wait_until([&] { return metric(d.http_port(), "rinknav_mqtt_connected") == 0; }, 5s));
  // WHEN the broker starts, a client subscribes, and passings and a phone's samples come
  broker.start();
  REQUIRE(wait_until([&] { return metric(d.http_port(), "rinknav_mqtt_connected") == 1; }, 20s));
  mqtt_subscriber sub(broker.port, "rinks/test");
  REQUIRE(wait_until([&] { return sub.subscribed.load(); }, 5s));
  REQUIRE(wait_until([&] { return dec.get_time_requests > 0; }, 5s));
  dec.send_passing(1, ada_transponder, dec.rtc_now_us());
  dec.send_passing(2, 77, dec.rtc_now_us());  // nobody's transponder
  const auto start_us = utc_now_us();
  for (int k = 0; k < 200; ++k) {
    send_udp(d.udp_port(), sensorlog_record("ada-iphone", 50.0 + k * 0.01, 0.3));
    wait_until([&] { return utc_now_us() >= start_us + (k + 1) * 10'000; }, 50ms);
  }
  // THEN the broker carries her passing (QoS 1), the unassigned one, her estimates at 5 Hz
  // (QoS 0) and the status, each the daemon's JSON message
  REQUIRE(wait_until(
      [&] {
        for (const auto& m : sub.messages())
          if (m.topic == "rinks/test/status") return true;
        return false;
      },
      5s));
  std::vector<double> estimate_t;
  int passings = 0, unassigned = 0;
  for (const auto& m : sub.messages()) {
    if (m.topic == "rinks/test/s1/passing") {
      ++passings;
      CHECK(m.qos == 1);
      rinknav::protocol::msg::passing p;
      REQUIRE(rinknav::protocol::msg::parse(m.payload, p) == rinknav::protocol::errc::ok);
      CHECK(p.skater == "s1");
    } else if (m.topic == "rinks/test/unassigned/passing") {
      ++unassigned;
      CHECK(m.qos == 1);
    } else if (m.topic == "rinks/test/s1/estimate") {
      CHECK(m.qos == 0);
      rinknav::protocol::msg::estimate e;
      REQUIRE(rinknav::protocol::msg::parse(m.payload, e) == rinknav::protocol::errc::ok);
      if (e.t >= start_us / 1e6) estimate_t.push_back(e.t);
    }
  }
  CHECK(passings == 1);
  CHECK(unassigned == 1);
  REQUIRE(estimate_t.size() >= 6);
  const double rate_hz = static_cast<double>(estimate_t.size() - 1) / (estimate_t.back() - estimate_t.front());
  INFO(estimate_t.size() << " estimates at " << rate_hz << " Hz");
  CHECK(rate_hz <= 5 * 1.25);
  CHECK(rate_hz >= 5 * 0.6);
  CHECK(metric(d.http_port(), "rinknav_mqtt_messages_total{qos=\"1\",outcome=\"sent\"}") >= 2);
}

TEST_CASE("rinknavd: a dashboard that stops reading is closed after 10 s, the others keep theirs", "[server][daemon]") {
  fake_decoder dec(0, 786640);
  daemon_process d(base_config(dec.port()));
  // GIVEN a client with a 2 KB receive buffer that subscribes to everything and never reads
  // (a tablet gone to sleep), and a normal client
  asio::io_context ioc;
  const auto asleep = silent_subscriber(ioc, d.http_port(), 2048);
  ws_client awake(d.http_port(), R"({"type":"subscribe","skaters":["s1"],"rate_hz":10})");
  REQUIRE(wait_until([&] { return dec.get_time_requests > 0; }, 5s));
  dec.send_passing(1, ada_transponder, dec.rtc_now_us());
  const auto clients = [&](int n) {
    return http_get(d.http_port(), "/metrics").second.find("rinknav_websocket_clients " + std::to_string(n) + "\n") !=
           std::string::npos;
  };
  REQUIRE(wait_until([&] { return clients(2); }, 5s));
  // WHEN a phone streams at 300 Hz (its estimates, 90 kB/s, fill the sleeping client's
  // buffers within two seconds) until the server gives up on that client, for at most 25 s
  const auto start_us = utc_now_us();
  std::int64_t closed_after_us = -1;
  std::size_t awake_at_7s = 0;
  double drops_at_7s = -1;
  for (int k = 0; k < 2500 && closed_after_us < 0; ++k) {
    for (int i = 0; i < 3; ++i) send_udp(d.udp_port(), sensorlog_record("ada-iphone", 50.0 + (3 * k + i) / 300.0, 0.3));
    wait_until([&] { return utc_now_us() >= start_us + (k + 1) * 10'000; }, 50ms);
    if (k % 50 == 49 && clients(1)) closed_after_us = utc_now_us() - start_us;
    if (k == 700) {
      // Seven seconds in, the sleeping client's queue is full: newer estimates replace older
      // ones there (counted), while the awake client has had its 10 Hz all along
      awake_at_7s = awake.count(is_type("estimate"));
      drops_at_7s = metric(d.http_port(), "rinknav_queue_drops_total");
    }
  }
  INFO("awake client: " << awake_at_7s << " estimates in 7 s; queue drops " << drops_at_7s);
  CHECK(drops_at_7s > 0);
  CHECK(awake_at_7s >= 45);
  CHECK(awake_at_7s <= 85);
  // THEN it was closed, not before it had been stalled for 10 s and not long after (its
  // buffers are full within 2-3 s of the stream's start), and the log says why
  REQUIRE(closed_after_us > 0);
  INFO("closed after " << closed_after_us / 1e6 << " s");
  CHECK(closed_after_us >= 10'000'000);
  CHECK(closed_after_us <= 16'000'000);
  CHECK(d.log().find("stalled") != std::string::npos);
  const auto before = awake.count(is_type("estimate"));
  for (int k = 0; k < 100; ++k) {
    send_udp(d.udp_port(), sensorlog_record("ada-iphone", 100.0 + k * 0.01, 0.3));
    wait_until([&] { return utc_now_us() >= start_us + closed_after_us + (k + 1) * 10'000; }, 50ms);
  }
  CHECK(wait_until([&] { return awake.count(is_type("estimate")) > before; }, 3s));
}

TEST_CASE("rinknavd: static files never escape the dashboard folder", "[server][daemon]") {
  fake_decoder dec(0, 786640);
  daemon_process d(base_config(dec.port()));
  CHECK(http_get(d.http_port(), "/healthz").first == 200);
  CHECK(http_get(d.http_port(), "/").first == 200);
  for (const char* evil :
       {"/../../../etc/passwd", "/%2e%2e/%2e%2e/etc/passwd", "/..%2f..%2fetc/passwd", "//etc/passwd",
        "/%2Fetc%2Fpasswd", "/./index.html/../../x", "/index.html%00.js", "/..\\..\\etc\\passwd", "/nope.html"}) {
    INFO(evil);
    CHECK(http_get(d.http_port(), evil).first == 404);
  }
  CHECK(http_get(d.http_port(), "/metrics").second.find("# TYPE rinknav_passings_total counter") != std::string::npos);
}

TEST_CASE("rinknavd: static files are regular files of the folder: no link, no dotfile, no endless name",
          "[server][daemon]") {
  // GIVEN a dashboard folder with a page, a dotfile, a hidden folder and links out of it
  const auto www = std::filesystem::temp_directory_path() / "rinknav-www-test";
  std::filesystem::remove_all(www);
  std::filesystem::create_directories(www / ".git");
  std::filesystem::create_directories(www / "js");
  std::ofstream(www / "index.html") << "<p>page</p>";
  std::ofstream(www / "js" / "app.js") << "1";
  std::ofstream(www / ".env") << "TOKEN=secret";
  std::ofstream(www / ".git" / "config") << "[core]";
  std::filesystem::create_symlink("/etc/passwd", www / "passwd.txt");
  std::filesystem::create_directory_symlink("/etc", www / "etc");
  std::filesystem::create_symlink(www / "index.html", www / "inside.html");  // even inside
  fake_decoder dec(0, 786640);
  daemon_process d(base_config(dec.port()), {"--www", www.string()});
  // THEN the page and the script are served …
  CHECK(http_get(d.http_port(), "/") == std::pair<int, std::string>{200, "<p>page</p>"});
  CHECK(http_get(d.http_port(), "/js/app.js").first == 200);
  // … and nothing else, each a plain 404 (a 300-byte name threw from is_regular_file)
  for (const std::string& evil : std::vector<std::string>{
           "/.env", "/.git/config", "/%2egit/config", "/passwd.txt", "/etc/passwd", "/etc/hostname", "/inside.html",
           "/js/", "/" + std::string(300, 'a'), "/js/" + std::string(5000, 'b') + "/x"}) {
    INFO(evil.substr(0, 40));
    CHECK(http_get(d.http_port(), evil).first == 404);
  }
  CHECK(http_get(d.http_port(), "/healthz").first == 200);
}

TEST_CASE("rinknavd: hostile dashboards are closed and counted, the others keep theirs", "[server][daemon]") {
  fake_decoder dec(0, 786640);
  daemon_process d(base_config(dec.port()));
  ws_client good(d.http_port(), R"({"type":"subscribe","skaters":["s1"],"rate_hz":0})");
  REQUIRE(wait_until([&] { return dec.get_time_requests > 0; }, 5s));
  asio::io_context ioc;
  const auto connect = [&] {
    auto ws = std::make_unique<boost::beast::websocket::stream<tcp::socket>>(ioc);
    ws->next_layer().connect(
        tcp::endpoint(asio::ip::make_address("127.0.0.1"), static_cast<unsigned short>(d.http_port())));
    ws->handshake("127.0.0.1", "/ws");
    boost::beast::flat_buffer hello;
    ws->read(hello);  // the hello
    return ws;
  };
  const auto closed_by_server = [](boost::beast::websocket::stream<tcp::socket>& ws) {
    boost::beast::flat_buffer b;
    boost::system::error_code ec;
    for (int i = 0; i < 100 && !ec; ++i) ws.read(b, ec);  // status messages until the close
    // The close frame's code (the server may close the socket before this side's echo: EPIPE)
    UNSCOPED_INFO("closed: " << ec.message());
    return ec ? static_cast<int>(ws.reason().code) : -1;
  };
  // WHEN one client sends 8 KiB of text (Beast's default limit is 16 MiB)
  auto big = connect();
  big->write(asio::buffer(std::string(R"({"type":"subscribe","skaters":[")") + std::string(8000, 'x') + "\"]}"));
  // THEN it is closed as too big (1009)
  CHECK(closed_by_server(*big) == 1009);
  // WHEN another sends a binary frame
  auto binary = connect();
  binary->binary(true);
  binary->write(asio::buffer(std::string(R"({"type":"subscribe"})")));
  // THEN it is closed as unsupported data (1003)
  CHECK(closed_by_server(*binary) == 1003);
  // WHEN a third subscribes to 300 skaters (each searched for every estimate), under 4 KiB
  auto many = connect();
  json req{{"type", "subscribe"}, {"skaters", json::array()}};
  for (int i = 0; i < 300; ++i) req["skaters"].push_back("s" + std::to_string(i));
  REQUIRE(req.dump().size() < 4096);
  many->write(asio::buffer(req.dump()));
  // THEN each is counted by reason, and the good client still gets its skater
  REQUIRE(wait_until(
      [&] { return metric(d.http_port(), "rinknav_websocket_rejected_total{reason=\"bad_request\"}") >= 0; }, 3s));
  CHECK(metric(d.http_port(), "rinknav_websocket_rejected_total{reason=\"too_big\"}") == 1);
  CHECK(metric(d.http_port(), "rinknav_websocket_rejected_total{reason=\"binary\"}") == 1);
  CHECK(wait_until(
      [&] { return metric(d.http_port(), "rinknav_websocket_rejected_total{reason=\"bad_request\"}") == 1; }, 3s));
  dec.send_passing(1, ada_transponder, dec.rtc_now_us());
  CHECK(good.wait_for([](const json& m) { return m.value("type", "") == "estimate" && m["skater"] == "s1"; }, 5s)
            .is_object());
}

TEST_CASE("rinknavd: connections to the HTTP port are capped per address, and freed when they close",
          "[server][daemon]") {
  fake_decoder dec(0, 786640);
  daemon_process d(base_config(dec.port()));
  // GIVEN 32 idle connections from one address (the per-address cap)
  asio::io_context ioc;
  std::vector<std::unique_ptr<tcp::socket>> idle;
  for (int i = 0; i < 32; ++i) {
    idle.push_back(std::make_unique<tcp::socket>(ioc));
    idle.back()->connect(
        tcp::endpoint(asio::ip::make_address("127.0.0.1"), static_cast<unsigned short>(d.http_port())));
  }
  // THEN the next one is closed at once, with no answer
  CHECK(wait_until([&] { return http_get(d.http_port(), "/healthz").first == 0; }, 3s));
  // WHEN the idle ones close
  idle.clear();
  // THEN requests are answered again, and the refusals were counted
  CHECK(wait_until([&] { return http_get(d.http_port(), "/healthz").first == 200; }, 3s));
  CHECK(metric(d.http_port(), "rinknav_http_refused_connections_total") >= 1);
}

TEST_CASE("rinknavd: /healthz says what is alive, and 503 while the recording fails", "[server][daemon]") {
  fake_decoder dec(0, 786640);
  daemon_process d(base_config(dec.port()));
  REQUIRE(wait_until([&] { return dec.get_time_requests > 0; }, 5s));
  // GIVEN a daemon whose loops run and whose dialed decoder is connected (d2, bridged, is not)
  auto [code, body] = http_get(d.http_port(), "/healthz");
  CHECK(code == 200);
  json h = json::parse(body);
  CHECK(h["status"] == "ok");
  for (const char* task : {"udp", "tick", "bridge_accept", "decoder:d1"}) {
    INFO(task);
    CHECK(h["tasks"][task]["running"] == true);
    CHECK(h["tasks"][task]["restarts"] == 0);
  }
  CHECK(h["recording"] == "ok");
  CHECK(h["decoders"]["d1"] == "connected");
  CHECK(h["decoders"]["d2"] == "not connected");
  // WHEN its recording can grow by 2 kB only (a file-size limit standing for a full disk) and
  // phones go on streaming
  const auto size = std::filesystem::file_size(d.recording());
  std::string out, err;
  REQUIRE(run_program(
              {"prlimit", "--pid", std::to_string(d.pid()), "--fsize=" + std::to_string(size + 2000) + ":unlimited"},
              out, err) == 0);
  const auto stream = [&](double from_s) {
    for (int k = 0; k < 300; ++k) send_udp(d.udp_port(), sensorlog_record("ada-iphone", from_s + k * 0.01, 0.1));
  };
  stream(50.0);
  // THEN /healthz says the recording fails, with a 503, and the failed writes are counted;
  // the daemon goes on (the estimates do not depend on the disk)
  REQUIRE(wait_until([&] { return http_get(d.http_port(), "/healthz").first == 503; }, 5s));
  CHECK(json::parse(http_get(d.http_port(), "/healthz").second)["recording"] == "failing");
  CHECK(metric(d.http_port(), "rinknav_recording_write_errors_total") >= 1);
  CHECK(metric(d.http_port(), "rinknav_recording_ok") == 0);
  // WHEN there is room again: THEN it records again and is healthy
  REQUIRE(run_program({"prlimit", "--pid", std::to_string(d.pid()), "--fsize=unlimited:unlimited"}, out, err) == 0);
  CHECK(wait_until(
      [&] {
        stream(60.0);
        return http_get(d.http_port(), "/healthz").first == 200;
      },
      5s));
  // AND the file holds whole lines only
  std::ifstream rec(d.recording());
  std::size_t lines = 0, bad_lines = 0;
  for (std::string line; std::getline(rec, line); ++lines)
    if (json::parse(line, nullptr, false).is_discarded()) ++bad_lines;
  CHECK(bad_lines == 0);
  CHECK(lines > 300);
}

TEST_CASE("rinknavd: SIGTERM stops cleanly, the recording replays bit for bit", "[server][daemon]") {
  fake_decoder dec(two_hours_us, 786640);
  std::string recording, config_path;
  std::vector<json> live;
  {
    daemon_process d(base_config(dec.port()));
    ws_client ws(d.http_port(), R"({"type":"subscribe","skaters":"*","rate_hz":0})");
    REQUIRE(wait_until([&] { return dec.get_time_requests > 0; }, 5s));
    dec.send_passing(7, ada_transponder, dec.rtc_now_us() - 500000);
    REQUIRE(ws.wait_for(is_type("passing"), 5s).is_object());  // the skater's state starts here
    for (int k = 0; k < 100; ++k) send_udp(d.udp_port(), sensorlog_record("ada-iphone", 200.0 + k * 0.01, 0.4));
    REQUIRE(wait_until([&] { return ws.count(is_type("estimate")) >= 60; }, 5s));
    std::chrono::milliseconds took{};
    CHECK(d.terminate(3s, &took) == 0);
    live = ws.messages();
    CHECK(took < 2s);
    // Keep the files past the daemon's directory cleanup.
    recording = (std::filesystem::temp_directory_path() / "rinknav-replay-test.jsonl").string();
    config_path = (std::filesystem::temp_directory_path() / "rinknav-replay-test.json").string();
    // The recording is in the config's record_dir (the harness sets it to DIR/sessions).
    CHECK(std::filesystem::path(d.recording()).parent_path() == d.dir() / "sessions");
    std::filesystem::copy_file(d.recording(), recording, std::filesystem::copy_options::overwrite_existing);
    std::filesystem::copy_file(d.dir() / "config.json", config_path, std::filesystem::copy_options::overwrite_existing);
  }
  std::string out1, out2, err;
  REQUIRE(run_program({std::string(RINKNAV_BIN_DIR) + "/rinknavd", "--config", config_path, "--replay", recording,
                       "--speed", "0"},
                      out1, err) == 0);
  REQUIRE(run_program({std::string(RINKNAV_BIN_DIR) + "/rinknavd", "--config", config_path, "--replay", recording},
                      out2, err) == 0);
  CHECK(out1 == out2);
  // Same input, same output: every estimate the live run published up to its last recorded
  // input is in the replay, byte for byte. Only 100 ms ticks after the last input (t > it,
  // published by the live timer) exist live alone.
  std::int64_t last_input_us = 0;
  {
    std::ifstream rec(recording);
    for (std::string line; std::getline(rec, line);) last_input_us = json::parse(line)["t_us"].get<std::int64_t>();
  }
  std::set<std::string> replayed;
  {
    std::istringstream lines(out1);
    for (std::string line; std::getline(lines, line);) replayed.insert(json::parse(line).dump());
  }
  std::size_t compared = 0;
  for (const auto& m : live) {
    if (m.value("type", "") != "estimate" || m["t"].get<double>() > last_input_us / 1e6) continue;
    ++compared;
    INFO(m.dump());
    CHECK(replayed.count(m.dump()) == 1);
  }
  CHECK(compared >= 60);
  // The replay re-derives what the live run published: the passing (with its aligned time) and estimates.
  CHECK(out1.find("\"passing_number\":7") != std::string::npos);
  CHECK(out1.find("\"type\":\"estimate\"") != std::string::npos);
  std::size_t lines = std::count(out1.begin(), out1.end(), '\n');
  CHECK(lines > 50);
  std::filesystem::remove(recording);
  std::filesystem::remove(config_path);
}

TEST_CASE("rinknavd: a bad config stops it with exit 2 and names the field", "[server][daemon]") {
  auto dir = std::filesystem::temp_directory_path() / "rinknav-badcfg";
  std::filesystem::create_directories(dir);
  json c = base_config(5403);
  c["skaters"][0]["transponder"] = "102758186";
  std::ofstream(dir / "bad.json") << c.dump();
  std::string out, err;
  CHECK(run_program({std::string(RINKNAV_BIN_DIR) + "/rinknavd", "--config", (dir / "bad.json").string()}, out, err) ==
        2);
  CHECK(err == "config: skaters[0].transponder: expected an integer\n");
  std::filesystem::remove_all(dir);
}

TEST_CASE("rinknavd: bridges relay raw P3 or AMMC JSON, matched to loops by decoder_id", "[server][daemon]") {
  fake_decoder dec(0, 786640);
  daemon_process d(base_config(dec.port()));
  ws_client ws(d.http_port());
  REQUIRE(ws.wait_for(is_type("hello"), 5s).is_object());
  asio::io_context ioc;
  // GIVEN a raw P3 relay carrying decoder 786641 (loop "curve"), split across writes
  tcp::socket raw(ioc);
  raw.connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), static_cast<unsigned short>(d.bridge_port())));
  const auto rtc = static_cast<std::uint64_t>(utc_now_us());
  auto frame =
      rinknav::protocol::p3::encode_passing({.passing_number = 500, .transponder = 5, .rtc_time_us = rtc}, 786641);
  asio::write(raw, asio::buffer(frame.data(), 7));
  asio::write(raw, asio::buffer(frame.data() + 7, frame.size() - 7));
  // THEN the passing is published at that loop; and the relay is asked for the decoder's time
  auto p = ws.wait_for([](const json& m) { return m.value("passing_number", 0) == 500; }, 5s);
  REQUIRE(p.is_object());
  CHECK(p["loop"] == "curve");
  CHECK(p["decoder"] == "d2");
  CHECK(p["skater"] == "s2");
  std::array<std::uint8_t, 64> back{};
  raw.non_blocking(false);
  const auto n = raw.read_some(asio::buffer(back));
  rinknav::protocol::p3::record r;
  rinknav::protocol::p3::stream_splitter sp;
  rinknav::protocol::errc st;
  sp.put(std::span<const std::uint8_t>(back.data(), n), st);
  REQUIRE(st == rinknav::protocol::errc::ok);
  REQUIRE(rinknav::protocol::p3::decode(sp.record(), r) == rinknav::protocol::errc::ok);
  CHECK(r.tor == 0x0024);
  // WHEN an AMM Converter bridge sends JSON lines (one object, then an array) for the same decoder
  tcp::socket ammc(ioc);
  ammc.connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), static_cast<unsigned short>(d.bridge_port())));
  const std::string lines =
      R"({"msg":"PASSING","decoder_id":"C00D1","passing_number":600,"transponder":102758186,"rtc_time":"2026-12-13 10:00:00.250000 +00:00"})"
      "\n"
      R"([{"msg":"STATUS","decoder_id":"C00D1"},{"msg":"PASSING","decoder_id":"C00D1","passing_number":601,"transponder":5,"rtc_time":"2026-12-13 10:00:01.0 UTC"}])"
      "\n"
      "not json\n";
  asio::write(ammc, asio::buffer(lines));
  // THEN while the relay carries that decoder the other link's records are refused, counted
  const auto metric_has = [&](const std::string& line) {
    return wait_until([&] { return http_get(d.http_port(), "/metrics").second.find(line) != std::string::npos; }, 5s);
  };
  CHECK(metric_has("port=\"bridge\",reason=\"other_link\"} 3"));  // two passings and a STATUS
  // WHEN the relay goes away, and the AMMC bridge sends again
  raw.close();
  CHECK(metric_has("rinknav_decoder_connected{decoder=\"d2\"} 0"));
  asio::write(ammc, asio::buffer(lines));
  // THEN both passings arrive with their RTC (published once), and the junk lines are counted
  auto a = ws.wait_for([](const json& m) { return m.value("passing_number", 0) == 600; }, 5s);
  REQUIRE(a.is_object());
  CHECK(a["skater"] == "s1");
  CHECK(a["rtc_time_us"] == 1797156000250000);  // 2026-12-13 10:00:00.25 UTC
  CHECK(ws.wait_for([](const json& m) { return m.value("passing_number", 0) == 601; }, 5s).is_object());
  CHECK(wait_until(
      [&] {
        return http_get(d.http_port(), "/metrics").second.find("port=\"bridge\",reason=\"json\"} 2") !=
               std::string::npos;
      },
      5s));
}

TEST_CASE("rinknavd: a bridge that says +acks is told each second how many of its passings are kept",
          "[server][daemon][bridge]") {
  fake_decoder dec(0, 786640);
  daemon_process d(base_config(dec.port()));
  ws_client ws(d.http_port());
  asio::io_context ioc;
  const tcp::endpoint bridge_at(asio::ip::make_address("127.0.0.1"), static_cast<unsigned short>(d.bridge_port()));
  const auto rtc = static_cast<std::uint64_t>(rinknav::utc_now_us());
  const auto passing = [&](std::uint32_t n) {
    const auto b =
        rinknav::protocol::p3::encode_passing({.passing_number = n, .transponder = 5, .rtc_time_us = rtc}, 786641);
    return std::string(b.begin(), b.end());
  };
  // What the server sends on a link within `how_long`, stopping once `want` is among it.
  const auto received = [](tcp::socket& s, const std::string& want, std::chrono::milliseconds how_long) {
    s.non_blocking(true);
    std::string got;
    const auto until = std::chrono::steady_clock::now() + how_long;
    while (got.find(want) == std::string::npos && std::chrono::steady_clock::now() < until) {
      std::array<char, 512> buf;
      boost::system::error_code ec;
      const auto n = s.read_some(asio::buffer(buf), ec);
      if (ec == asio::error::would_block) {
        std::this_thread::sleep_for(20ms);
        continue;
      }
      if (ec) break;
      got.append(buf.data(), n);
    }
    return got;
  };
  // GIVEN a relay without the option: its passing is published, and it is sent P3 only
  tcp::socket plain(ioc);
  plain.connect(bridge_at);
  asio::write(plain, asio::buffer(passing(1)));
  REQUIRE(ws.wait_for([](const json& m) { return m.value("passing_number", 0) == 1; }, 5s).is_object());
  CHECK(received(plain, "rinknav-ack", 2500ms).find("rinknav-ack") == std::string::npos);
  plain.close();
  // WHEN a bridge says +acks and sends two passings and a STATUS
  tcp::socket acked(ioc);
  acked.connect(bridge_at);
  const auto status = rinknav::protocol::p3::encode_status({}, 786641);
  asio::write(acked, asio::buffer(rinknav::protocol::encode_bridge_hello({.token = {}, .acks = true}) + passing(2) +
                                  passing(3) + std::string(status.begin(), status.end())));
  // THEN it is told the two passings are kept (the STATUS is no passing), once
  CHECK(ws.wait_for([](const json& m) { return m.value("passing_number", 0) == 3; }, 5s).is_object());
  const auto got = received(acked, "rinknav-ack 2\n", 5s);
  CHECK(got.find("rinknav-ack 2\n") != std::string::npos);
  CHECK(received(acked, "rinknav-ack", 2500ms).find("rinknav-ack") == std::string::npos);
  acked.close();
  // AND an AMMC bridge's lines count one each: a passing, an array, junk, and one over 64 KiB
  // (whose tail is no line of its own)
  tcp::socket ammc(ioc);
  ammc.connect(bridge_at);
  asio::write(
      ammc,
      asio::buffer(
          rinknav::protocol::encode_bridge_hello({.token = {}, .acks = true}) +
          R"({"msg":"PASSING","decoder_id":"C00D1","passing_number":4,"transponder":5,"rtc_time":"2026-12-13 10:00:00.25 UTC"})"
          "\n"
          R"([{"msg":"STATUS","decoder_id":"C00D1"},{"msg":"PASSING","decoder_id":"C00D1","passing_number":5,"transponder":5,"rtc_time":"2026-12-13 10:00:01.0 UTC"}])"
          "\nnot json\n" +
          std::string(70'000, 'x') + "\n"));
  CHECK(received(ammc, "rinknav-ack 4\n", 5s).find("rinknav-ack 4\n") != std::string::npos);
  CHECK(ws.wait_for([](const json& m) { return m.value("passing_number", 0) == 5; }, 5s).is_object());

  // WHEN a daemon cannot save its decoders' memory (a folder where its file goes)
  auto cfg = base_config(dec.port());
  const auto record_dir =
      std::filesystem::temp_directory_path() / ("rinknav-ack-" + std::to_string(rinknav::utc_now_us()));
  std::filesystem::create_directories(record_dir / "decoders.state.json");
  cfg["record_dir"] = record_dir.string();
  daemon_process unsaved(cfg);
  ws_client ws2(unsaved.http_port());
  tcp::socket waiting(ioc);
  waiting.connect(
      tcp::endpoint(asio::ip::make_address("127.0.0.1"), static_cast<unsigned short>(unsaved.bridge_port())));
  asio::write(waiting, asio::buffer(rinknav::protocol::encode_bridge_hello({.token = {}, .acks = true}) + passing(6)));
  // THEN its passings are published but not acknowledged: after a restart it would not know
  // them, so the bridge keeps them to send again
  CHECK(ws2.wait_for([](const json& m) { return m.value("passing_number", 0) == 6; }, 5s).is_object());
  CHECK(received(waiting, "rinknav-ack", 2500ms).find("rinknav-ack") == std::string::npos);
  std::filesystem::remove_all(record_dir);
}

TEST_CASE("rinknavd: with listen.token, bridges and dashboards without it are refused before any record",
          "[server][daemon][security]") {
  // GIVEN a daemon asking for a token
  fake_decoder dec(0, 786640);
  auto cfg = base_config(dec.port());
  const std::string token = "arena-token-0123456789";
  cfg["listen"]["token"] = token;
  daemon_process d(cfg);
  // WHEN a dashboard connects without it, or with a wrong one
  CHECK_THROWS(ws_client(d.http_port()));
  CHECK_THROWS(ws_client(d.http_port(), "", "/ws?token=arena-token-0123456788"));
  // THEN it is refused (401) and counted; with it, the hello comes; the page, /healthz and
  // /metrics stay open
  CHECK(metric(d.http_port(), "rinknav_websocket_rejected_total{reason=\"token\"}") == 2);
  ws_client ws(d.http_port(), "", "/ws?x=1&token=" + token);
  REQUIRE(ws.wait_for([](const json& m) { return m.value("type", "") == "hello"; }, 5s).is_object());
  CHECK(http_get(d.http_port(), "/healthz").first == 200);
  // WHEN bridges connect: one sends P3 at once, one a wrong token, one the right one
  asio::io_context ioc;
  const tcp::endpoint bridge_at(asio::ip::make_address("127.0.0.1"), static_cast<unsigned short>(d.bridge_port()));
  const auto rtc = static_cast<std::uint64_t>(rinknav::utc_now_us());
  const auto passing = [&](std::uint32_t n) {
    return rinknav::protocol::p3::encode_passing({.passing_number = n, .transponder = 5, .rtc_time_us = rtc}, 786641);
  };
  const auto closed_by_server = [](tcp::socket& s) {
    std::array<std::uint8_t, 64> buf{};
    boost::system::error_code ec;
    s.read_some(asio::buffer(buf), ec);  // the server sends GET_TIME to a link it takes
    return ec == asio::error::eof || ec == asio::error::connection_reset;
  };
  tcp::socket no_hello(ioc), wrong(ioc), right(ioc);
  no_hello.connect(bridge_at);
  asio::write(no_hello, asio::buffer(passing(700)));
  wrong.connect(bridge_at);
  const auto wrong_hello = rinknav::protocol::encode_bridge_hello({.token = "arena-token-0123456788"});
  asio::write(wrong, asio::buffer(wrong_hello));
  asio::write(wrong, asio::buffer(passing(701)));
  CHECK(closed_by_server(no_hello));
  CHECK(closed_by_server(wrong));
  right.connect(bridge_at);
  auto hello_and_passing = rinknav::protocol::encode_bridge_hello({.token = token});
  const auto p702 = passing(702);
  hello_and_passing.append(p702.begin(), p702.end());  // in one segment: the P3 after it is kept
  asio::write(right, asio::buffer(hello_and_passing));
  // THEN only the one with the token is heard: its passing is published, the others are counted
  auto p = ws.wait_for([](const json& m) { return m.value("passing_number", 0) == 702; }, 5s);
  REQUIRE(p.is_object());
  CHECK(p["decoder"] == "d2");
  CHECK(ws.count([](const json& m) {
    return m.value("passing_number", 0) == 700 || m.value("passing_number", 0) == 701;
  }) == 0);
  CHECK(metric(d.http_port(), "rinknav_bridge_refused_total{reason=\"no_hello\"}") == 1);
  CHECK(metric(d.http_port(), "rinknav_bridge_refused_total{reason=\"bad_token\"}") == 1);
  // AND the refused links never reached the recording (nor did the token)
  d.terminate(5s);
  std::ifstream rec(d.recording());
  const std::string text((std::istreambuf_iterator<char>(rec)), std::istreambuf_iterator<char>());
  std::size_t opens = 0;
  for (auto at = text.find(R"("ev":"open","src":"bridge:)"); at != std::string::npos;
       at = text.find(R"("ev":"open","src":"bridge:)", at + 1))
    ++opens;
  CHECK(opens == 1);
  CHECK(text.find("6172656e612d746f6b656e") == std::string::npos);  // "arena-token" in hex
}

TEST_CASE("rinknavd: listen.allow drops what comes from elsewhere, counted and unrecorded",
          "[server][daemon][security]") {
  // GIVEN a daemon whose phones and bridges may only be on 10.20.0.0/16 (the tests are on loopback)
  fake_decoder dec(0, 786640);
  auto cfg = base_config(dec.port());
  cfg["listen"]["allow"] = {{"imu_udp", {"10.20.0.0/16"}}, {"bridge_tcp", {"10.20.0.0/16", "fd00::/8"}}};
  daemon_process d(cfg);
  ws_client ws(d.http_port());
  // WHEN a phone sends and a bridge connects from 127.0.0.1
  asio::io_context ioc;
  for (int i = 0; i < 5; ++i) send_udp(d.udp_port(), sensorlog_record("ada-iphone", 10 + i * 0.01, 0));
  tcp::socket bridge(ioc);
  bridge.connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), static_cast<unsigned short>(d.bridge_port())));
  std::array<std::uint8_t, 16> buf{};
  boost::system::error_code ec;
  bridge.read_some(asio::buffer(buf), ec);
  // THEN the bridge is closed at once, and both are counted, not handed on
  CHECK((ec == asio::error::eof || ec == asio::error::connection_reset));
  CHECK(wait_until([&] { return metric(d.http_port(), "rinknav_not_allowed_total{port=\"imu_udp\"}") == 5; }, 5s));
  CHECK(metric(d.http_port(), "rinknav_not_allowed_total{port=\"bridge_tcp\"}") == 1);
  CHECK(metric(d.http_port(), "rinknav_imu_samples_total{device=\"ada-iphone\"}") == 0);
  d.terminate(5s);
  std::ifstream rec(d.recording());
  const std::string text((std::istreambuf_iterator<char>(rec)), std::istreambuf_iterator<char>());
  CHECK(text.find(R"("ev":"udp")") == std::string::npos);
  CHECK(text.find(R"("src":"bridge:)") == std::string::npos);
}

TEST_CASE("rinknavd: listen.allow for http closes a dashboard from elsewhere at once", "[server][daemon][security]") {
  fake_decoder dec(0, 786640);
  auto cfg = base_config(dec.port());
  cfg["listen"]["allow"] = {{"http", {"192.0.2.0/24"}}};
  daemon_process d(cfg);
  CHECK_THROWS(ws_client(d.http_port()));
  int status = 0;
  try {
    status = http_get(d.http_port(), "/healthz").first;
  } catch (const std::exception&) {
  }
  CHECK(status == 0);  // no answer: closed at accept
}

TEST_CASE("rinknavd: the system clock set back or forward an hour changes nothing it publishes",
          "[server][daemon][clock]") {
  // GIVEN a daemon whose system clock libfaketime moves (its monotonic clock untouched), a
  // decoder 2 h ahead, and a phone streaming at 100 Hz
  const std::string faketime = "/usr/lib/x86_64-linux-gnu/faketime/libfaketimeMT.so.1";
  REQUIRE(std::filesystem::exists(faketime));  // scripts/test installs libfaketime
  fake_decoder dec(two_hours_us, 786640);
  const auto offset_file =
      std::filesystem::temp_directory_path() / ("rinknav-faketime-" + std::to_string(utc_now_us()));
  const auto set_wall_offset = [&](const char* offset) { std::ofstream(offset_file) << offset << "\n"; };
  set_wall_offset("+0");
  const char* asan = std::getenv("ASAN_OPTIONS");
  daemon_process d(base_config(dec.port()), {},
                   {"LD_PRELOAD=" + faketime, "FAKETIME_TIMESTAMP_FILE=" + offset_file.string(), "FAKETIME_NO_CACHE=1",
                    "DONT_FAKE_MONOTONIC=1",
                    // the preload comes before the sanitizer runtime in the sanitized build
                    "ASAN_OPTIONS=" + std::string(asan ? asan : "") + ":verify_asan_link_order=0"});
  ws_client ws(d.http_port());
  REQUIRE(wait_until([&] { return dec.get_time_requests > 0; }, 5s));
  double sensor_s = 100.0;
  std::uint32_t passing = 0;
  int sent = 0;
  const auto stream_for = [&](std::chrono::milliseconds how_long) {
    const auto until = std::chrono::steady_clock::now() + how_long;
    while (std::chrono::steady_clock::now() < until) {
      send_udp(d.udp_port(), sensorlog_record("ada-iphone", sensor_s, 0.0));
      sensor_s += 0.01;
      ++sent;
      std::this_thread::sleep_for(10ms);
    }
  };
  // what the daemon shows, against this process's (unmoved) clock
  const auto passing_is_timed_right = [&] {
    const auto crossing_us = utc_now_us() - 200'000;
    dec.send_passing(++passing, ada_transponder, static_cast<std::uint64_t>(crossing_us + two_hours_us));
    const auto n = passing;
    auto p = ws.wait_for([n](const json& m) { return m.value("passing_number", 0u) == n; }, 5s);
    REQUIRE(p.is_object());
    return std::abs(p["t"].get<double>() - crossing_us / 1e6) < 0.05;
  };
  const auto latest_estimate_is_now = [&] {
    const auto before = utc_now_us() / 1e6;
    auto e = ws.wait_for(
        [&](const json& m) { return m.value("type", "") == "estimate" && m.value("t", 0.0) > before - 0.5; }, 3s);
    return e.is_object() && std::abs(e["t"].get<double>() - utc_now_us() / 1e6) < 1.0;
  };
  stream_for(1500ms);
  CHECK(passing_is_timed_right());
  stream_for(500ms);
  CHECK(latest_estimate_is_now());
  for (const char* step : {"-3600", "+3600"}) {
    INFO("system clock " << step << " s");
    // WHEN the system clock is set an hour away while she skates
    set_wall_offset(step);
    stream_for(1500ms);
    // THEN passings keep their decoder time, estimates keep coming at the true time, no phone
    // sample is dropped as late, and the step is reported
    CHECK(passing_is_timed_right());
    stream_for(300ms);
    CHECK(latest_estimate_is_now());
    CHECK(wait_until([&] { return metric(d.http_port(), "rinknav_imu_samples_total{device=\"ada-iphone\"}") == sent; },
                     3s));
    CHECK(std::abs(metric(d.http_port(), "rinknav_wall_clock_step_seconds") - std::atof(step)) < 1.0);
    CHECK(http_get(d.http_port(), "/healthz").first == 200);
    set_wall_offset("+0");
    stream_for(300ms);
    CHECK(metric(d.http_port(), "rinknav_wall_clock_step_seconds") == 0);
  }
  CHECK(metric(d.http_port(), "rinknav_wall_clock_steps_total") == 2);
  std::filesystem::remove(offset_file);
}

TEST_CASE("rinknavd: recordings past record_keep_days are deleted at start, the new one kept", "[server][daemon]") {
  fake_decoder dec(0, 786640);
  auto cfg = base_config(dec.port());
  const auto dir = std::filesystem::temp_directory_path() / ("rinknav-keep-" + std::to_string(rinknav::utc_now_us()));
  std::filesystem::create_directories(dir);
  const auto old_session = dir / "session-20250101-100000.jsonl", recent = dir / "session-20261201-100000.jsonl";
  std::ofstream(old_session) << "{}\n";
  std::ofstream(recent) << "{}\n";
  std::filesystem::last_write_time(old_session,
                                   std::filesystem::file_time_type::clock::now() - std::chrono::hours(24 * 40));
  cfg["record_dir"] = dir.string();
  cfg["record_keep_days"] = 30;
  {
    daemon_process d(cfg);
    CHECK(metric(d.http_port(), "rinknav_recordings_deleted_total") == 1);
    CHECK_FALSE(std::filesystem::exists(old_session));
    CHECK(std::filesystem::exists(recent));
    CHECK(std::filesystem::exists(d.recording()));
  }
  std::filesystem::remove_all(dir);
}

TEST_CASE("rinknavd: killed (SIGKILL) mid-session, its recording replays: whole lines, at most the last second lost",
          "[server][daemon]") {
  fake_decoder dec(two_hours_us, 786640);
  daemon_process d(base_config(dec.port()));
  ws_client ws(d.http_port());
  REQUIRE(wait_until([&] { return dec.get_time_requests > 0; }, 5s));
  dec.send_passing(7, ada_transponder, dec.rtc_now_us() - 500000);
  REQUIRE(ws.wait_for(is_type("passing"), 5s).is_object());
  // GIVEN a phone streaming at full rate when the daemon is killed without warning
  for (int k = 0; k < 300; ++k) {
    send_udp(d.udp_port(), sensorlog_record("ada-iphone", 200.0 + k * 0.01, 0.4));
    if (k % 10 == 0) std::this_thread::sleep_for(10ms);
  }
  std::this_thread::sleep_for(1200ms);  // a flush happened (every second)
  for (int k = 300; k < 400; ++k) send_udp(d.udp_port(), sensorlog_record("ada-iphone", 200.0 + k * 0.01, 0.4));
  kill(d.pid(), SIGKILL);
  std::this_thread::sleep_for(200ms);
  // THEN its file holds whole lines only, with the passing and the samples before the flush
  std::ifstream rec(d.recording());
  std::size_t lines = 0, bad_lines = 0, udp = 0;
  for (std::string line; std::getline(rec, line); ++lines) {
    const auto j = json::parse(line, nullptr, false);
    if (j.is_discarded())
      ++bad_lines;
    else if (j.value("ev", "") == "udp")
      ++udp;
  }
  CHECK(bad_lines == 0);
  CHECK(udp >= 300);
  // AND --replay reads it without a complaint and derives the passing and estimates again
  std::string out, err;
  REQUIRE(run_program({std::string(RINKNAV_BIN_DIR) + "/rinknavd", "--config", (d.dir() / "config.json").string(),
                       "--replay", d.recording(), "--speed", "0"},
                      out, err) == 0);
  CHECK(err.find("malformed") == std::string::npos);
  CHECK(out.find("\"passing_number\":7") != std::string::npos);
  CHECK(std::count(out.begin(), out.end(), '\n') > 100);
}

TEST_CASE("rinknavd: idle links cannot fill the bridge port: 8 per address, the 9th closed at once",
          "[server][daemon][security]") {
  fake_decoder dec(0, 786640);
  daemon_process d(base_config(dec.port()));
  asio::io_context ioc;
  const tcp::endpoint bridge_at(asio::ip::make_address("127.0.0.1"), static_cast<unsigned short>(d.bridge_port()));
  std::vector<std::unique_ptr<tcp::socket>> idle;
  for (int i = 0; i < 8; ++i) {
    idle.push_back(std::make_unique<tcp::socket>(ioc));
    idle.back()->connect(bridge_at);
  }
  CHECK(metric(d.http_port(), "rinknav_bridge_refused_total{reason=\"too_many\"}") < 1);  // all 8 taken
  tcp::socket ninth(ioc);
  ninth.connect(bridge_at);
  std::array<std::uint8_t, 16> buf{};
  boost::system::error_code ec;
  ninth.read_some(asio::buffer(buf), ec);
  CHECK((ec == asio::error::eof || ec == asio::error::connection_reset));
  CHECK(metric(d.http_port(), "rinknav_bridge_refused_total{reason=\"too_many\"}") == 1);
  // AND once one goes, a real bridge gets its place
  idle.front()->close();
  idle.erase(idle.begin());
  ws_client ws(d.http_port());
  REQUIRE(ws.wait_for(is_type("hello"), 5s).is_object());
  const auto passing = rinknav::protocol::p3::encode_passing(
      {.passing_number = 900, .transponder = 5, .rtc_time_us = static_cast<std::uint64_t>(rinknav::utc_now_us())},
      786641);
  CHECK(wait_until(
      [&] {
        tcp::socket bridge(ioc);
        bridge.connect(bridge_at);
        asio::write(bridge, asio::buffer(passing));
        return ws.wait_for([](const json& m) { return m.value("passing_number", 0) == 900; }, 1s).is_object();
      },
      5s));
}

TEST_CASE("rinknavd /review: sessions listed and reviewed over HTTP, and with listen.token /api needs it and deletes",
          "[server][daemon][review]") {
  // GIVEN a record_dir holding a session rinknav-sim wrote (60 s, two skaters)
  const auto dir = std::filesystem::temp_directory_path() / ("rinknav-review-http-" + std::to_string(utc_now_us()));
  std::filesystem::create_directories(dir / "sessions");
  const std::string sormarka = std::string(RINKNAV_SOURCE_DIR) + "/config/sormarka.json";
  std::string o, e;
  REQUIRE(run_program({std::string(RINKNAV_BIN_DIR) + "/rinknav-sim", "--config", sormarka, "--seed", "4", "--duration",
                       "60", "--skater", "s1=training:back", "--skater", "s3=race", "--session",
                       (dir / "sessions" / "session-20261201-100000.jsonl").string()},
                      o, e) == 0);
  auto cfg = load_json_file(sormarka);
  cfg["listen"] = {{"http", "127.0.0.1:0"}, {"imu_udp", "127.0.0.1:0"}, {"bridge_tcp", "127.0.0.1:0"}};
  for (auto& d : cfg["decoders"]) d.erase("host");
  cfg["record_dir"] = (dir / "sessions").string();
  const std::string token = "coach-token-0123456789";
  const std::string bearer = "Authorization: Bearer " + token + "\r\n";
  const std::string name = "session-20261201-100000.jsonl";
  std::string first_recording;
  {
    // WHEN the daemon runs without a token
    daemon_process d(cfg);
    first_recording = std::filesystem::path(d.recording()).filename().string();
    REQUIRE(wait_until([&] { return std::filesystem::file_size(d.recording()) > 0; }, 5s));  // its config line
    const auto [st, body] = http_get(d.http_port(), "/api/sessions");
    REQUIRE(st == 200);
    const auto list = json::parse(body);
    CHECK(schema_violation(load_json_file(std::string(RINKNAV_SCHEMA_DIR) + "/sessions.schema.json"), list) == "");
    // THEN the list has the session and the daemon's own recording (newest first), and no delete
    REQUIRE(list["sessions"].size() == 2);
    CHECK(list["sessions"][0]["recording"] == true);
    CHECK(list["sessions"][1]["name"] == name);
    CHECK(list["sessions"][1]["duration_s"].get<double>() == Approx(60).margin(2));
    CHECK(list["can_delete"] == false);
    CHECK(http_request(d.http_port(), "DELETE", "/api/sessions/" + name).first == 403);
    // AND the review page is served, and the review is a schema-valid review of both skaters
    const auto page = http_get(d.http_port(), "/review");
    CHECK(page.first == 200);
    CHECK(page.second.find("review.js") != std::string::npos);
    const auto review = http_get(d.http_port(), "/api/sessions/" + name + "/review");
    REQUIRE(review.first == 200);
    const auto r = json::parse(review.second);
    CHECK(schema_violation(load_json_file(std::string(RINKNAV_SCHEMA_DIR) + "/review.schema.json"), r) == "");
    CHECK(r["skaters"].size() == 2);
    CHECK(http_get(d.http_port(), "/api/sessions/nope.jsonl/review").first == 404);
    CHECK(http_get(d.http_port(), "/api/sessions/..%2F..%2Fconfig.json/review").first == 404);
    CHECK(http_get(d.http_port(), "/api/nothing").first == 404);
    CHECK(http_request(d.http_port(), "POST", "/api/sessions").first == 405);
    // AND the list now says what the review found
    const auto after = json::parse(http_get(d.http_port(), "/api/sessions").second);
    CHECK(after["sessions"][1]["reviewed"] == true);
    CHECK(after["sessions"][1]["skaters"].size() == 2);
  }
  {
    // WHEN the daemon asks for a token, at a rink renamed since
    cfg["listen"]["token"] = token;
    cfg["rink"]["name"] = "Elsewhere";
    daemon_process d(cfg);
    // THEN its recording begins with its config, without the token or the addresses
    REQUIRE(wait_until([&] { return std::filesystem::file_size(d.recording()) > 0; }, 5s));
    std::string first_line;
    std::getline(std::ifstream(d.recording()) >> std::ws, first_line);
    const auto line = json::parse(first_line);
    CHECK(line["ev"] == "config");
    std::string config_text;
    for (std::size_t i = 0; i + 1 < line["hex"].get<std::string>().size(); i += 2)
      config_text += static_cast<char>(std::stoi(line["hex"].get<std::string>().substr(i, 2), nullptr, 16));
    CHECK(config_text.find(token) == std::string::npos);
    CHECK(json::parse(config_text).contains("listen") == false);
    CHECK(json::parse(config_text)["rink"]["name"] == "Elsewhere");
    // AND the first daemon's recording is reviewed with the rink it was recorded at; the
    // simulator's session (no config in it) with this daemon's
    const auto earlier =
        json::parse(http_request(d.http_port(), "GET", "/api/sessions/" + first_recording + "/review", bearer).second);
    CHECK(earlier["config"] == "recorded");
    CHECK(earlier["rink"]["name"] == load_json_file(sormarka)["rink"]["name"]);
    const auto simulated =
        json::parse(http_request(d.http_port(), "GET", "/api/sessions/" + name + "/review", bearer).second);
    CHECK(simulated["config"] == "given");
    CHECK(simulated["rink"]["name"] == "Elsewhere");
    // THEN /api without it is refused and counted; with it (header or query) it answers
    CHECK(http_get(d.http_port(), "/api/sessions").first == 401);
    CHECK(http_request(d.http_port(), "DELETE", "/api/sessions/" + name).first == 401);
    CHECK(metric(d.http_port(), "rinknav_api_rejected_total") == 2);
    CHECK(std::filesystem::exists(dir / "sessions" / name));
    const auto list = json::parse(http_request(d.http_port(), "GET", "/api/sessions", bearer).second);
    CHECK(list["can_delete"] == true);
    CHECK(http_get(d.http_port(), "/api/sessions/" + name + "/review?token=" + token).first == 200);
    // AND the session being recorded cannot be deleted; the other one goes, with its review
    const auto recording = std::filesystem::path(d.recording()).filename().string();
    CHECK(http_request(d.http_port(), "DELETE", "/api/sessions/" + recording, bearer).first == 409);
    const auto cached = dir / "sessions" / "session-20261201-100000.review.json";
    CHECK(std::filesystem::exists(cached));
    CHECK(http_request(d.http_port(), "DELETE", "/api/sessions/" + name, bearer).first == 200);
    CHECK(!std::filesystem::exists(dir / "sessions" / name));
    CHECK(!std::filesystem::exists(cached));
    CHECK(http_request(d.http_port(), "GET", "/api/sessions/" + name + "/review", bearer).first == 404);
  }
  std::filesystem::remove_all(dir);
}
