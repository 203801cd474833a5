// The hub in simulated time, fed the bytes a decoder and a phone send: what it publishes and
// what it asks of the decoders, each checked against values worked out by hand (decoder-time
// differences, the clock offset the config gives, the P3 frames of the protocol description).
#include "server/core/hub.hpp"

#include <spdlog/spdlog.h>
#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <sys/resource.h>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <set>
#include <sstream>

#include "protocol/p3.hpp"
#include "server/core/recorder.hpp"

using namespace rinknav;
using json = nlohmann::json;
using Catch::Matchers::WithinAbs;

namespace {

constexpr std::int64_t t0_us = 1'765'000'000'000'000;  ///< 2025-12-06, the session's start
constexpr std::int64_t rtc_ahead_us = 3'600'000'000;   ///< the decoders' RTC runs 1 h ahead of UTC

/// Two loops on two decoders whose clocks the config gives (1 h ahead), one skater with a
/// transponder and a phone, one with a transponder only.
config::config two_loop_rink() {
  std::string err;
  auto cfg = config::parse(R"({
    "rink": {"name": "T", "straight_m": 110.43, "inner_radius_m": 26.0, "lane_width_m": 4.0},
    "loops": [{"name": "finish", "s_m": 0.79, "decoder": "d1"}, {"name": "curve", "s_m": 152.06, "decoder": "d2"}],
    "decoders": [{"id": "d1", "host": "127.0.0.1", "port": 5403, "decoder_id": 11, "clock_offset_s": 3600},
                 {"id": "d2", "host": "127.0.0.1", "port": 5404, "decoder_id": 12, "clock_offset_s": 3600}],
    "skaters": [{"id": "s1", "name": "Ada", "transponder": 7, "imu_device": "ada-phone"},
                {"id": "s2", "name": "Bo", "transponder": 8}]
  })",
                           err);
  INFO(err);
  REQUIRE(cfg);
  return *cfg;
}

/// The same rink, d1's clock offset not in the config: its clock comes from GET_TIME only.
config::config unclocked_rink() {
  auto cfg = two_loop_rink();
  cfg.decoders[0].clock_offset_s.reset();
  return cfg;
}

struct message {
  core::message_kind kind;
  json body;
};

/// Everything the hub publishes, parsed, and every request it sends, by link.
struct recorded_outputs final : core::outputs {
  std::vector<message> published;
  std::vector<std::pair<std::string, std::vector<std::uint8_t>>> sent;
  void publish(core::message_kind kind, const std::string&, std::shared_ptr<const std::string> j) override {
    published.push_back({kind, json::parse(*j)});
  }
  void send_to(const std::string& source, std::vector<std::uint8_t> bytes) override {
    sent.emplace_back(source, std::move(bytes));
  }
  std::vector<json> of(core::message_kind kind) const {
    std::vector<json> out;
    for (const auto& m : published)
      if (m.kind == kind) out.push_back(m.body);
    return out;
  }
};

/// The two-loop rink's hub (replay mode unless `live`), its outputs recorded, the named
/// decoders' links open at the session's start.
struct rink_hub {
  explicit rink_hub(std::initializer_list<const char*> open_decoders, bool live = false, core::recorder* rec = nullptr)
      : rink_hub(two_loop_rink(), open_decoders, live, rec) {}
  rink_hub(config::config c, std::initializer_list<const char*> open_decoders, bool live, core::recorder* rec = nullptr)
      : cfg(std::move(c)), h(cfg, out, rec, live) {
    spdlog::set_level(spdlog::level::warn);
    for (const char* d : open_decoders) h.on_tcp_open(t0_us, std::string("decoder:") + d);
  }
  config::config cfg;
  recorded_outputs out;
  core::hub h;
};

std::span<const std::uint8_t> bytes_of(const std::string& s) {
  return {reinterpret_cast<const std::uint8_t*>(s.data()), s.size()};
}

std::vector<std::uint8_t> from_hex(std::string_view hex) {
  std::vector<std::uint8_t> out;
  for (std::size_t i = 0; i + 1 < hex.size(); i += 2)
    out.push_back(static_cast<std::uint8_t>(std::stoi(std::string(hex.substr(i, 2)), nullptr, 16)));
  return out;
}

/// A passing as decoder `decoder_id` sends it, crossing at UTC `crossing_us` (RTC 1 h ahead).
std::vector<std::uint8_t> passing_frame(std::uint32_t number, std::uint32_t transponder, std::int64_t crossing_us,
                                        std::uint32_t decoder_id) {
  protocol::p3::passing p;
  p.passing_number = number;
  p.transponder = transponder;
  p.rtc_time_us = static_cast<std::uint64_t>(crossing_us + rtc_ahead_us);
  return protocol::p3::encode_passing(p, decoder_id);
}

std::string sensorlog(double sensor_s) {
  char buf[512];
  std::snprintf(
      buf, sizeof buf,
      R"({"deviceID":"ada-phone","accelerometerTimestamp_sinceReboot":"%.6f","accelerometerAccelerationX":"0.0",)"
      R"("accelerometerAccelerationY":"0.0","accelerometerAccelerationZ":"-1.0","gyroTimestamp_sinceReboot":"%.6f",)"
      R"("gyroRotationX":"0.0","gyroRotationY":"0.0","gyroRotationZ":"0.0"})",
      sensor_s, sensor_s);
  return buf;
}

}  // namespace

TEST_CASE("Hub: laps and loop splits are decoder-time differences, a double read is neither", "[server][hub][laps]") {
  rink_hub r({"d1", "d2"});
  auto& [cfg, out, h] = r;
  // GIVEN Ada crossing the finish at 10 s, read a second time 0.3 s later (a double read),
  // the curve loop at 22.5 s and the finish again at 41.234 s; each passing delivered 0.4 s
  // after its crossing
  const std::int64_t finish1_us = t0_us + 10'000'000;
  const std::int64_t curve_us = finish1_us + 12'500'000, finish2_us = finish1_us + 31'234'000;
  h.on_tcp_data(finish1_us + 400'000, "decoder:d1", passing_frame(1, 7, finish1_us, 11));
  h.on_tcp_data(finish1_us + 700'000, "decoder:d1", passing_frame(2, 7, finish1_us + 300'000, 11));
  h.on_tcp_data(curve_us + 400'000, "decoder:d2", passing_frame(1, 7, curve_us, 12));
  h.on_tcp_data(finish2_us + 400'000, "decoder:d1", passing_frame(3, 7, finish2_us, 11));
  h.advance_to(finish2_us + 1'000'000);

  // THEN each passing is published at its crossing's UTC: its RTC less the configured 1 h
  const auto passings = out.of(core::message_kind::passing);
  REQUIRE(passings.size() == 4);
  CHECK(passings[0]["loop"] == "finish");
  CHECK(passings[0]["skater"] == "s1");
  CHECK(passings[0]["rtc_time_us"].get<std::int64_t>() == finish1_us + rtc_ahead_us);
  CHECK_THAT(passings[0]["t"].get<double>(), WithinAbs(static_cast<double>(finish1_us) / 1e6, 1e-6));
  CHECK_THAT(passings[2]["t"].get<double>(), WithinAbs(static_cast<double>(curve_us) / 1e6, 1e-6));
  // AND one lap, from the first read of the finish to the next crossing, to the microsecond
  const auto laps = out.of(core::message_kind::lap);
  REQUIRE(laps.size() == 1);
  CHECK(laps[0]["skater"] == "s1");
  CHECK(laps[0]["lap"] == 1);
  CHECK(laps[0]["lap_time"].get<double>() == 31.234);
  CHECK_THAT(laps[0]["t"].get<double>(), WithinAbs(static_cast<double>(finish2_us) / 1e6, 1e-6));
  // AND the loop-to-loop splits finish → curve (12.5 s) and curve → finish (18.734 s)
  std::vector<json> loop_splits;
  for (const auto& s : out.of(core::message_kind::split))
    if (s["source"] == "loops") loop_splits.push_back(s);
  REQUIRE(loop_splits.size() == 2);
  CHECK(loop_splits[0]["skater"] == "s1");
  CHECK(loop_splits[0]["from_loop"] == "finish");
  CHECK(loop_splits[0]["loop"] == "curve");
  CHECK_THAT(loop_splits[0]["split_time"].get<double>(), WithinAbs(12.5, 1e-6));
  CHECK(loop_splits[1]["from_loop"] == "curve");
  CHECK(loop_splits[1]["loop"] == "finish");
  CHECK_THAT(loop_splits[1]["split_time"].get<double>(), WithinAbs(18.734, 1e-6));
  // AND the estimates after the lap say lap 1 (before it, lap 0)
  const auto estimates = out.of(core::message_kind::estimate);
  REQUIRE_FALSE(estimates.empty());
  for (const auto& e : estimates) {
    INFO(e.dump());
    CHECK(e["lap"] == (e["t"].get<double>() >= static_cast<double>(finish2_us + 400'000) / 1e6 ? 1 : 0));
  }
  CHECK(estimates.back()["lap"] == 1);
}

TEST_CASE("Hub: a live hub asks each decoder its time at connect and every 10 s, and RESEND for a gap",
          "[server][hub][p3]") {
  // GIVEN a live hub, decoder d1's link opened at the session's start
  rink_hub r({"d1"}, true);
  auto& [cfg, out, h] = r;
  // WHEN 25 s pass
  for (std::int64_t t = t0_us; t <= t0_us + 25'000'000; t += 100'000) h.advance_to(t);
  // THEN it was sent three GET_TIME requests (0, 10 and 20 s), each the frame the protocol
  // describes (tests/protocol/test_p3.cpp has its derivation)
  const auto get_time = from_hex("8e0211004e4e000024000100040005008f");
  REQUIRE(out.sent.size() == 3);
  for (const auto& [link, frame] : out.sent) {
    CHECK(link == "decoder:d1");
    CHECK(frame == get_time);
  }
  // WHEN passings 1 and 4 arrive (2 and 3 were missed)
  out.sent.clear();
  h.on_tcp_data(t0_us + 25'100'000, "decoder:d1", passing_frame(1, 8, t0_us + 24'100'000, 11));
  h.on_tcp_data(t0_us + 25'200'000, "decoder:d1", passing_frame(4, 8, t0_us + 24'400'000, 11));
  // THEN RESEND 2..3 goes to that link: TOR 0x0004, FROM 2, UNTIL 3, length 23
  REQUIRE(out.sent.size() == 1);
  CHECK(out.sent[0].first == "decoder:d1");
  CHECK(out.sent[0].second == from_hex("8e02170085e3000004000104020000000204030000008f"));  // CRC 0xE385
  // WHEN the decoder answers with 2 and 3, and sends 1 and 4 again (a resend that overlaps:
  // the same passings, the same times)
  out.published.clear();
  for (std::uint32_t n : {1u, 2u, 3u, 4u})
    h.on_tcp_data(t0_us + 25'300'000, "decoder:d1", passing_frame(n, 8, t0_us + 24'000'000 + n * 100'000, 11));
  // THEN only 2 and 3 are published: each passing once, the repeats counted
  std::vector<int> numbers;
  for (const auto& p : out.of(core::message_kind::passing)) numbers.push_back(p["passing_number"].get<int>());
  CHECK(numbers == std::vector<int>{2, 3});
  CHECK(h.metrics_text().find("rinknav_passing_outcomes_total{outcome=\"duplicate\"} 2\n") != std::string::npos);
}

TEST_CASE("Hub: a phone gone silent leaves its skater predicted at 10 Hz from half a second on",
          "[server][hub][silent]") {
  rink_hub r({"d1"});
  auto& [cfg, out, h] = r;
  // GIVEN Ada's phone streaming at 100 Hz for 3 s and her passing of the finish at 1 s
  const std::int64_t last_imu_us = t0_us + 3'000'000;
  for (int k = 0; t0_us + k * 10'000 <= last_imu_us; ++k) {
    const std::int64_t t = t0_us + k * 10'000;
    h.on_udp(t, "udp:10.0.0.5:50000", bytes_of(sensorlog(100.0 + k * 0.01)));
    if (t == t0_us + 1'200'000) h.on_tcp_data(t, "decoder:d1", passing_frame(1, 7, t0_us + 1'000'000, 11));
  }
  REQUIRE_FALSE(out.of(core::message_kind::estimate).empty());
  out.published.clear();
  // WHEN the phone falls silent for 2 s
  for (std::int64_t t = last_imu_us + 10'000; t <= last_imu_us + 2'000'000; t += 10'000) h.advance_to(t);
  // THEN from 0.5 s after its last sample, her estimate is published on each 100 ms tick
  std::vector<double> times;
  for (const auto& e : out.of(core::message_kind::estimate))
    if (e["skater"] == "s1") times.push_back(e["t"].get<double>());
  REQUIRE(times.size() >= 14);
  CHECK(times.size() <= 16);
  CHECK(times.front() >= static_cast<double>(last_imu_us + 500'000) / 1e6 - 1e-6);
  CHECK(times.front() <= static_cast<double>(last_imu_us + 600'000) / 1e6 + 1e-6);
  for (std::size_t i = 1; i < times.size(); ++i) CHECK_THAT(times[i] - times[i - 1], WithinAbs(0.1, 1e-6));
}

TEST_CASE("Hub: the recording reaches the disk within a second of each input, not only at exit",
          "[server][hub][recording]") {
  const auto path =
      std::filesystem::temp_directory_path() / ("rinknav-flush-" + std::to_string(std::random_device{}()) + ".jsonl");
  {
    core::recorder rec(path.string());
    rink_hub r({}, false, &rec);
    auto& h = r.h;
    // GIVEN one datagram recorded at the start
    h.on_udp(t0_us, "udp:10.0.0.5:50000", bytes_of(sensorlog(100.0)));
    const auto file_size = [&] { return std::filesystem::file_size(path); };
    // WHEN 1.1 s pass with nothing else arriving (the recorder stays open)
    for (std::int64_t t = t0_us; t <= t0_us + 1'100'000; t += 100'000) h.advance_to(t);
    // THEN the line is in the file already: a crash now loses nothing before this second
    REQUIRE(file_size() > 0);
    std::ifstream in(path);
    std::string line;
    REQUIRE(std::getline(in, line));
    const auto j = json::parse(line);
    CHECK(j["t_us"] == t0_us);
    CHECK(j["ev"] == "udp");
    CHECK(j["src"] == "udp:10.0.0.5:50000");
  }
  std::filesystem::remove(path);
}

TEST_CASE("Hub: the status says when each decoder last reported, and a repeated phone sample is counted, not fused",
          "[server][hub][status]") {
  rink_hub r({"d1"});
  auto& [cfg, out, h] = r;
  // GIVEN decoder d1's STATUS record arriving at 0.7 s
  protocol::p3::status st;
  st.noise = 40;
  h.on_tcp_data(t0_us + 700'000, "decoder:d1", protocol::p3::encode_status(st, 11));
  // AND a phone datagram that arrives twice (the Wi-Fi repeats it)
  h.on_udp(t0_us + 800'000, "udp:10.0.0.5:50000", bytes_of(sensorlog(100.0)));
  h.on_udp(t0_us + 810'000, "udp:10.0.0.5:50000", bytes_of(sensorlog(100.0)));
  h.advance_to(t0_us + 2'100'000);
  // THEN the status at 2 s gives d1's last report at 0.7 s, and none for d2
  const auto status = out.of(core::message_kind::status);
  REQUIRE_FALSE(status.empty());
  const auto& decoders = status.back()["decoders"];
  REQUIRE(decoders.size() == 2);
  CHECK(decoders[0]["id"] == "d1");
  CHECK_THAT(decoders[0]["last_status"].get<double>(), WithinAbs(static_cast<double>(t0_us + 700'000) / 1e6, 1e-6));
  CHECK_FALSE(decoders[1].contains("last_status"));
  CHECK(decoders[0]["clock_source"] == "config");
  CHECK_THAT(decoders[0]["clock_offset_s"].get<double>(), WithinAbs(3600.0, 1e-9));
  // AND the repeat is counted as a duplicate, the first sample as accepted
  const auto metrics = h.metrics_text();
  CHECK(metrics.find("rinknav_imu_samples_dropped_total{reason=\"duplicate\"} 1\n") != std::string::npos);
  CHECK(metrics.find("rinknav_imu_samples_total{device=\"ada-phone\"} 1\n") != std::string::npos);
  // AND d1's link is up, d2's was never: so say the metrics and the status; when d1's link
  // closes, both say it is down
  CHECK(metrics.find("rinknav_decoder_connected{decoder=\"d1\"} 1\n") != std::string::npos);
  CHECK(metrics.find("rinknav_decoder_connected{decoder=\"d2\"} 0\n") != std::string::npos);
  CHECK(decoders[0]["connected"] == true);
  CHECK(decoders[1]["connected"] == false);
  h.on_tcp_close(t0_us + 2'200'000, "decoder:d1");
  h.advance_to(t0_us + 4'100'000);
  CHECK(h.metrics_text().find("rinknav_decoder_connected{decoder=\"d1\"} 0\n") != std::string::npos);
  CHECK(out.of(core::message_kind::status).back()["decoders"][0]["connected"] == false);
}

TEST_CASE("Hub: a skater's distance counts from where the loops first saw her", "[server][hub][distance]") {
  rink_hub r({"d1", "d2"});
  auto& [cfg, out, h] = r;
  // GIVEN Bo (no phone) first seen at the curve loop (152.06 m), then at the finish 20 s later:
  // 387.36 − 152.06 + 0.79 = 236.09 m on
  h.on_tcp_data(t0_us + 400'000, "decoder:d2", passing_frame(1, 8, t0_us, 12));
  h.advance_to(t0_us + 1'000'000);
  const auto first = out.of(core::message_kind::estimate);
  REQUIRE_FALSE(first.empty());
  h.on_tcp_data(t0_us + 20'400'000, "decoder:d1", passing_frame(1, 8, t0_us + 20'000'000, 11));
  const std::size_t before_finish = out.of(core::message_kind::estimate).size();
  h.advance_to(t0_us + 20'500'000);
  const double guessed_m = out.of(core::message_kind::estimate)[before_finish - 1]["distance_m"].get<double>();
  for (std::int64_t t = t0_us + 20'500'000; t <= t0_us + 30'000'000; t += 100'000) h.advance_to(t);
  // THEN his first estimates show the time since the curve loop at a training pace (one
  // passing: no speed measured)
  CHECK(first.front()["skater"] == "s2");
  const double since_s = first.front()["t"].get<double>() - static_cast<double>(t0_us) / 1e6;
  CHECK_THAT(first.front()["distance_m"].get<double>(), WithinAbs(cfg.fusion.loops.first_speed_mps * since_s, 0.05));
  CHECK(first.front()["distance_m"].get<double>() < 10.0);
  // AND the finish's passing, 32 m on from the guess, is taken without a step: never more
  // than 2 m a 10 Hz tick beyond his speed, and 10 s on the counter is where the loops have
  // him (the path from the curve loop is his station there, a lap on)
  const auto est = out.of(core::message_kind::estimate);
  CHECK_THAT(guessed_m, WithinAbs(cfg.fusion.loops.first_speed_mps * 20.4, 0.05));  // when it came
  for (std::size_t i = before_finish; i < est.size(); ++i) {
    const double dt_s = est[i]["t"].get<double>() - est[i - 1]["t"].get<double>();
    REQUIRE(est[i]["distance_m"].get<double>() - est[i - 1]["distance_m"].get<double>() <=
            est[i]["speed"].get<double>() * dt_s + 2.0);
  }
  CHECK(est.back()["skater"] == "s2");
  const fusion::track track(cfg.rink);
  CHECK_THAT(track.circular_diff(track.wrap(152.06 + est.back()["distance_m"].get<double>()), est.back()["s"]),
             WithinAbs(0.0, 0.3));
  CHECK(est.back()["distance_m"].get<double>() > 236.09 + 10 * 11.0);
}

TEST_CASE("Hub: a withheld loop's passings are published and counted as laps, and no estimator sees them",
          "[server][hub][holdout]") {
  // GIVEN Bo (no phone) passing the finish twice (laps) and the curve once, with the finish
  // loop withheld (rinknav-bench holdout)
  rink_hub rig({"d1", "d2"});
  rig.h.withhold_loop(0);
  const std::int64_t finish1_us = t0_us + 10'000'000, curve_us = t0_us + 22'000'000, finish2_us = t0_us + 42'000'000;
  rig.h.on_tcp_data(finish1_us + 400'000, "decoder:d1", passing_frame(1, 8, finish1_us, 11));
  for (std::int64_t t = finish1_us; t <= curve_us; t += 100'000) rig.h.advance_to(t);
  // THEN after the finish alone nothing is estimated (the loops filter never saw it)
  CHECK(rig.out.of(core::message_kind::estimate).empty());
  rig.h.on_tcp_data(curve_us + 400'000, "decoder:d2", passing_frame(1, 8, curve_us, 12));
  rig.h.on_tcp_data(finish2_us + 400'000, "decoder:d1", passing_frame(2, 8, finish2_us, 11));
  for (std::int64_t t = curve_us; t <= finish2_us + 1'000'000; t += 100'000) rig.h.advance_to(t + 400'000);
  // AND every passing is published, the lap between the two finishes counted
  CHECK(rig.out.of(core::message_kind::passing).size() == 3);
  const auto laps = rig.out.of(core::message_kind::lap);
  REQUIRE(laps.size() == 1);
  CHECK_THAT(laps[0]["lap_time"].get<double>(), WithinAbs(32.0, 1e-6));
  // AND the estimates rest on the curve's passing alone: on from the curve at a training pace
  // (one passing, no speed measured), never put back by the finish's passings
  const auto est = rig.out.of(core::message_kind::estimate);
  REQUIRE_FALSE(est.empty());
  for (const auto& e : est) {
    const double since_s = e["t"].get<double>() - static_cast<double>(curve_us) / 1e6;
    CHECK_THAT(e["distance_m"].get<double>(), WithinAbs(rig.cfg.fusion.loops.first_speed_mps * since_s, 0.05));
  }
}

TEST_CASE("Recorder: a source with quotes, backslashes or bad bytes in it still makes a whole line",
          "[server][recorder]") {
  // GIVEN a decoder id with a quote and a backslash (the config allows them) and a source
  // with a byte that is not UTF-8
  const auto dir = std::filesystem::temp_directory_path() / "rinknav-recorder-escape";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "s.jsonl").string();
  const std::uint8_t bytes[] = {0x8e, 0x02, 0x00};
  {
    core::recorder rec(path);
    rec.append(1, "data", "decoder:d\"1\\", bytes);
    rec.append(2, "udp", "udp:\xff:5", bytes);
  }
  // THEN both lines read back, the first exactly, the bad byte as U+FFFD
  std::vector<core::recorded_event> got;
  std::size_t bad_lines = 0;
  REQUIRE(core::read_session(
      path, [&](const core::recorded_event& e) { got.push_back(e); }, bad_lines));
  CHECK(bad_lines == 0);
  REQUIRE(got.size() == 2);
  CHECK(got[0].src == "decoder:d\"1\\");
  CHECK(got[0].bytes == std::string("\x8e\x02\x00", 3));
  CHECK(got[1].src == "udp:\xEF\xBF\xBD:5");
}

TEST_CASE("Hub: a device id that is not UTF-8 goes out as valid UTF-8 (a browser would drop the connection)",
          "[server][hub]") {
  rink_hub r({"d1"});
  auto& [cfg, out, h] = r;
  // GIVEN datagrams from unknown phones whose ids are Latin-1, and a UTF-8 character cut at
  // the 63-byte limit of a device id
  const std::string header =
      "gyroTimestamp_sinceReboot(s),gyroRotationX(rad/s),gyroRotationY(rad/s),gyroRotationZ(rad/s),deviceID(txt)\n";
  h.on_udp(t0_us + 100'000, "udp:10.9.0.1:5000", bytes_of(header + "1,0,0,0,S\xF8rmarka-telefon\n"));
  h.on_udp(t0_us + 200'000, "udp:10.9.0.2:5000", bytes_of(header + "1,0,0,0," + std::string(62, 'a') + "\xC3\xB8\n"));
  h.advance_to(t0_us + 2'500'000);
  // THEN the status lists both, as JSON that parses (recorded_outputs parses every message;
  // nlohmann refuses invalid UTF-8), the bad bytes replaced
  const auto st = out.of(core::message_kind::status);
  REQUIRE_FALSE(st.empty());
  std::set<std::string> names;
  for (const auto& d : st.back()["unknown_devices"]) names.insert(d["device"].get<std::string>());
  CHECK(names.count("S\xEF\xBF\xBDrmarka-telefon") == 1);
  CHECK(names.count(std::string(62, 'a') + "\xEF\xBF\xBD") == 1);
}

TEST_CASE("Hub: passings that come before the decoder's clock is known wait for its GET_TIME reply",
          "[server][hub][p3]") {
  // GIVEN a live hub that has just opened d1's link and sent GET_TIME (its RTC is 1 h ahead,
  // which the config does not say)
  rink_hub r(unclocked_rink(), {"d1"}, true);
  auto& [cfg, out, h] = r;
  REQUIRE(out.sent.size() == 1);
  // WHEN the decoder's backlog comes first: a passing that crossed 10 s ago, 5 ms after the
  // link opened, and the reply 25 ms after it
  h.on_tcp_data(t0_us + 5'000, "decoder:d1", passing_frame(1, 7, t0_us - 10'000'000, 11));
  // THEN nothing is published yet (timed by its arrival it would be 10 s late, for good)
  CHECK(out.of(core::message_kind::passing).empty());
  h.on_tcp_data(t0_us + 25'000, "decoder:d1",
                protocol::p3::encode_get_time_reply(static_cast<std::uint64_t>(t0_us + 12'500 + rtc_ahead_us), 11));
  // AND once the reply is in it is published at its crossing time, from the decoder's clock
  const auto passings = out.of(core::message_kind::passing);
  REQUIRE(passings.size() == 1);
  CHECK_THAT(passings[0]["t"].get<double>(), WithinAbs(static_cast<double>(t0_us - 10'000'000) / 1e6, 0.001));
}

TEST_CASE("Hub: a passing held for a GET_TIME reply that never comes is published after 2 s, by arrival",
          "[server][hub][p3]") {
  rink_hub r(unclocked_rink(), {"d1"}, true);
  auto& [cfg, out, h] = r;
  // GIVEN a passing right after the link opened, and no reply
  h.on_tcp_data(t0_us + 5'000, "decoder:d1", passing_frame(1, 7, t0_us, 11));
  h.advance_to(t0_us + 1'900'000);
  CHECK(out.of(core::message_kind::passing).empty());
  // THEN 2 s on it is published, nothing lost, timed by its arrival as the clock's fallback
  // does (a nominal delivery delay before it), not by its release 2 s later
  h.advance_to(t0_us + 2'100'000);
  const auto passings = out.of(core::message_kind::passing);
  REQUIRE(passings.size() == 1);
  const double arrival_s = static_cast<double>(t0_us + 5'000) / 1e6;
  CHECK(passings[0]["t"].get<double>() <= arrival_s);
  CHECK(passings[0]["t"].get<double>() >= arrival_s - 0.5);
  // AND a decoder that never answers does not hold its passings after each later request
  // (every 10 s): one 0.1 s after the request at 10 s is published at once
  h.advance_to(t0_us + 10'050'000);
  REQUIRE(out.sent.size() == 2);
  h.on_tcp_data(t0_us + 10'100'000, "decoder:d1", passing_frame(2, 7, t0_us + 10'000'000, 11));
  CHECK(out.of(core::message_kind::passing).size() == 2);
}

TEST_CASE("Hub: a decoder that reboots (numbers from 1, its clock from 0) loses no passing and no lap",
          "[server][hub][p3]") {
  rink_hub r(unclocked_rink(), {}, true);
  auto& [cfg, out, h] = r;
  const auto frame = [](std::uint32_t number, std::uint64_t rtc_us) {
    protocol::p3::passing p;
    p.passing_number = number;
    p.transponder = 7;  // Ada
    p.rtc_time_us = rtc_us;
    return protocol::p3::encode_passing(p, 11);
  };
  const auto rtc_before = [](std::int64_t utc_us) { return static_cast<std::uint64_t>(utc_us + rtc_ahead_us); };
  const std::int64_t boot_us = t0_us + 44'000'000;  // the clock after the reboot counts from here
  const auto rtc_after = [&](std::int64_t utc_us) { return static_cast<std::uint64_t>(utc_us - boot_us); };
  // GIVEN d1 (RTC 1 h ahead) timed by GET_TIME, and Ada's finish passings 1 and 2, 30 s apart
  h.on_tcp_open(t0_us, "decoder:d1");
  h.on_tcp_data(t0_us + 20'000, "decoder:d1", protocol::p3::encode_get_time_reply(rtc_before(t0_us + 10'000), 11));
  h.on_tcp_data(t0_us + 1'200'000, "decoder:d1", frame(1, rtc_before(t0_us + 1'000'000)));
  h.on_tcp_data(t0_us + 31'200'000, "decoder:d1", frame(2, rtc_before(t0_us + 31'000'000)));
  // WHEN it reboots: the link drops, comes back, its clock counts from 0 and its passings from 1
  h.on_tcp_close(t0_us + 40'000'000, "decoder:d1");
  h.on_tcp_open(t0_us + 45'000'000, "decoder:d1");
  h.on_tcp_data(t0_us + 45'020'000, "decoder:d1",
                protocol::p3::encode_get_time_reply(rtc_after(t0_us + 45'010'000), 11));
  h.on_tcp_data(t0_us + 61'200'000, "decoder:d1", frame(1, rtc_after(t0_us + 61'000'000)));
  h.on_tcp_data(t0_us + 91'200'000, "decoder:d1", frame(2, rtc_after(t0_us + 91'000'000)));
  // THEN all four passings are published (the numbers again, with other times: no duplicates),
  // each at its crossing time
  const auto passings = out.of(core::message_kind::passing);
  REQUIRE(passings.size() == 4);
  const double crossings_s[] = {1, 31, 61, 91};
  for (int i = 0; i < 4; ++i)
    CHECK_THAT(passings[i]["t"].get<double>(), WithinAbs(static_cast<double>(t0_us) / 1e6 + crossings_s[i], 0.01));
  // AND three laps of 30 s, the one across the reboot timed by UTC
  const auto laps = out.of(core::message_kind::lap);
  REQUIRE(laps.size() == 3);
  for (const auto& lap : laps) CHECK_THAT(lap["lap_time"].get<double>(), WithinAbs(30.0, 0.02));
  CHECK(h.metrics_text().find("rinknav_passing_outcomes_total{outcome=\"renumbered\"} 1\n") != std::string::npos);
}

TEST_CASE("Recorder: a full disk loses the lines it could not write, never half a line, and recording resumes",
          "[server][recorder]") {
  const auto dir = std::filesystem::temp_directory_path() / "rinknav-recorder-full";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "s.jsonl").string();
  const std::uint8_t bytes[40] = {0x8e};
  core::recorder rec(path);
  for (int i = 0; i < 10; ++i) rec.append(i, "data", "decoder:d1", bytes);
  rec.flush();
  REQUIRE(rec.ok());
  const auto size_before = std::filesystem::file_size(path);
  // GIVEN the file may grow by 1000 bytes only (a file-size limit stands for the full disk)
  struct rlimit old_limit {};
  REQUIRE(getrlimit(RLIMIT_FSIZE, &old_limit) == 0);
  std::signal(SIGXFSZ, SIG_IGN);  // EFBIG instead of the signal
  struct rlimit small = old_limit;
  small.rlim_cur = size_before + 1000;
  REQUIRE(setrlimit(RLIMIT_FSIZE, &small) == 0);
  // WHEN 100 lines (about 10 kB) are flushed
  for (int i = 0; i < 100; ++i) rec.append(100 + i, "data", "decoder:d1", bytes);
  rec.flush();
  REQUIRE(setrlimit(RLIMIT_FSIZE, &old_limit) == 0);
  // THEN the write failed, was undone to the last whole line, and was counted
  CHECK_FALSE(rec.ok());
  CHECK(rec.write_errors() == 1);
  CHECK(rec.lines_lost() == 100);
  CHECK(std::filesystem::file_size(path) == size_before);
  // WHEN the disk has room again: THEN recording goes on
  rec.append(300, "data", "decoder:d1", bytes);
  rec.flush();
  CHECK(rec.ok());
  std::vector<std::int64_t> times;
  std::size_t bad_lines = 0;
  REQUIRE(core::read_session(
      path, [&](const core::recorded_event& e) { times.push_back(e.t_us); }, bad_lines));
  CHECK(bad_lines == 0);
  REQUIRE(times.size() == 11);
  CHECK(times.back() == 300);
}

TEST_CASE("Recorder: a session that outgrows its file goes on in the next one", "[server][recorder]") {
  const auto dir = std::filesystem::temp_directory_path() / "rinknav-recorder-rotate";
  std::filesystem::remove_all(dir);
  // GIVEN a recorder whose files may hold 2000 bytes
  core::recorder rec(dir.string(), t0_us, 2000);
  const std::string first = rec.path();
  const std::uint8_t bytes[40] = {0x8e};
  // WHEN 30 lines of about 100 bytes are flushed in three bursts
  for (int burst = 0; burst < 3; ++burst) {
    for (int i = 0; i < 10; ++i) rec.append(burst * 10 + i, "data", "decoder:d1", bytes);
    rec.flush();
  }
  // THEN the first file ends where it passed its size and the next one has the rest, every
  // line whole and once
  CHECK(rec.path() != first);
  std::vector<std::int64_t> times;
  for (const auto& f : {first, rec.path()}) {
    std::size_t bad_lines = 0;
    REQUIRE(core::read_session(
        f, [&](const core::recorded_event& e) { times.push_back(e.t_us); }, bad_lines));
    CHECK(bad_lines == 0);
  }
  REQUIRE(times.size() == 30);
  for (int i = 0; i < 30; ++i) CHECK(times[i] == i);
}

TEST_CASE("Hub: samples a microsecond apart from a known phone are refused and counted, not kept", "[server][hub]") {
  rink_hub r({"d1"});
  auto& [cfg, out, h] = r;
  // GIVEN Ada's phone (a known device) sending 5000 samples 1 µs apart in its own time, then a
  // normal one 10 ms on
  for (int i = 0; i < 5000; ++i) h.on_udp(t0_us + i, "udp:10.0.0.5:50000", bytes_of(sensorlog(100.0 + i * 1e-6)));
  h.on_udp(t0_us + 10'000, "udp:10.0.0.5:50000", bytes_of(sensorlog(100.0 + 5000e-6 + 0.01)));
  // THEN one sample per millisecond of its time is fused (at 0, 1, 2, 3, 4 ms and the last),
  // the other 4995 counted as too dense
  const auto m = h.metrics_text();
  INFO(m);
  CHECK(m.find("rinknav_imu_samples_dropped_total{reason=\"too_dense\"} 4995\n") != std::string::npos);
  CHECK(m.find("rinknav_imu_samples_total{device=\"ada-phone\"} 6\n") != std::string::npos);
}

TEST_CASE("Hub: only the link that carries a decoder speaks for it: another cannot win its clock or its passings",
          "[server][hub][p3][security]") {
  // GIVEN a live hub, d2 (P3 id 12) with no clock in the config, carried by bridge A whose
  // decoder runs 1 h ahead of UTC
  auto cfg = two_loop_rink();
  cfg.decoders[1].clock_offset_s.reset();
  rink_hub r(cfg, {}, true);
  auto& [c, out, h] = r;
  const std::string a = "bridge:10.0.0.5:40000", b = "bridge:10.0.0.66:40001";
  h.on_tcp_open(t0_us, a);
  h.on_tcp_data(t0_us + 1'000, a, protocol::p3::encode_status({}, 12));
  REQUIRE(out.sent.size() == 1);  // GET_TIME to A
  h.on_tcp_data(t0_us + 21'000, a,
                protocol::p3::encode_get_time_reply(static_cast<std::uint64_t>(t0_us + 11'000 + rtc_ahead_us), 12));
  // WHEN another link says it is d2 too: answers its GET_TIME at once with a clock 1 h off
  // (the round trip shortest, so it would win) and sends passing numbers ahead of the real ones
  h.on_tcp_open(t0_us + 2'000'000, b);
  h.on_tcp_data(t0_us + 2'001'000, b, protocol::p3::encode_status({}, 12));
  REQUIRE(out.sent.size() == 2);  // GET_TIME to B
  h.on_tcp_data(t0_us + 2'001'100, b,
                protocol::p3::encode_get_time_reply(static_cast<std::uint64_t>(t0_us + 2'001'050), 12));
  for (std::uint32_t n = 1; n <= 20; ++n) h.on_tcp_data(t0_us + 2'100'000, b, passing_frame(n, 8, t0_us, 12));
  // THEN none of it is taken, and each record is counted
  CHECK(out.of(core::message_kind::passing).empty());
  CHECK(h.metrics_text().find("rinknav_rejected_total{port=\"bridge\",reason=\"other_link\"} 22\n") !=
        std::string::npos);
  // AND the real passings come through A, once, timed by A's clock (not B's, 1 h off)
  h.on_tcp_data(t0_us + 5'000'000, a, passing_frame(3, 8, t0_us + 4'900'000, 12));
  auto passings = out.of(core::message_kind::passing);
  REQUIRE(passings.size() == 1);
  CHECK(passings[0]["passing_number"] == 3);
  CHECK_THAT(passings[0]["t"].get<double>(), WithinAbs(static_cast<double>(t0_us + 4'900'000) / 1e6, 0.01));
  // AND when A falls silent for longer than silence_s (no FIN seen), another link may take over
  h.on_tcp_data(t0_us + 21'000'000, b, passing_frame(4, 8, t0_us + 20'990'000, 12));
  CHECK(out.of(core::message_kind::passing).size() == 2);
}

TEST_CASE("Hub: across a restart the decoders' memory keeps repeats out and finds the downtime's gap",
          "[server][hub][p3][restart]") {
  // GIVEN a hub that delivered d1's passings 1..3 before it stopped, and its memory saved
  std::string memory;
  {
    rink_hub before({"d1"}, true);
    for (std::uint32_t n = 1; n <= 3; ++n)
      before.h.on_tcp_data(t0_us + n * 1'000'000, "decoder:d1", passing_frame(n, 8, t0_us + n * 900'000, 11));
    REQUIRE(before.out.of(core::message_kind::passing).size() == 3);
    memory = before.h.decoder_memory_json();
  }
  const auto dir = std::filesystem::temp_directory_path() / "rinknav-hub-restart";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const std::string recording = (dir / "after.jsonl").string();
  std::vector<int> published_live;
  {
    // WHEN the next hub starts from that memory (recording), d1's link opens, the decoder
    // sends 2 and 3 again (a bridge's replay) and then 6 (4 and 5 came while it was down)
    core::recorder rec(recording);
    rink_hub after(two_loop_rink(), {}, true, &rec);
    std::string error;
    REQUIRE(after.h.restore_decoder_memory(t0_us + 60'000'000, memory, error));
    after.h.on_tcp_open(t0_us + 60'000'000, "decoder:d1");
    after.out.sent.clear();
    for (std::uint32_t n : {2u, 3u})
      after.h.on_tcp_data(t0_us + 61'000'000, "decoder:d1", passing_frame(n, 8, t0_us + n * 900'000, 11));
    after.h.on_tcp_data(t0_us + 62'000'000, "decoder:d1", passing_frame(6, 8, t0_us + 61'900'000, 11));
    // THEN 2 and 3 are no second publication, 6 is published, and 4..5 are asked for
    for (const auto& p : after.out.of(core::message_kind::passing))
      published_live.push_back(p["passing_number"].get<int>());
    CHECK(published_live == std::vector<int>{6});
    REQUIRE(after.out.sent.size() == 1);
    CHECK(after.out.sent[0].second == protocol::p3::encode_resend(4, 5));
    CHECK(after.h.metrics_text().find("rinknav_passing_outcomes_total{outcome=\"duplicate\"} 2\n") !=
          std::string::npos);
    rec.flush();
  }
  // AND a replay of that recording publishes what the live hub did (the memory is in it)
  rink_hub replayed({}, false);
  std::size_t bad_lines = 0;
  REQUIRE(replayed.h.replay(recording, bad_lines));
  CHECK(bad_lines == 0);
  std::vector<int> published_replay;
  for (const auto& p : replayed.out.of(core::message_kind::passing))
    published_replay.push_back(p["passing_number"].get<int>());
  CHECK(published_replay == published_live);
  // AND a memory that is not one is refused whole, with the reason
  rink_hub other({"d1"}, true);
  std::string error;
  CHECK_FALSE(other.h.restore_decoder_memory(t0_us, R"({"decoders":{"d1":{"last_passing_number":-1}}})", error));
  CHECK(error == "decoders.d1: expected last_passing_number and recent");
  CHECK_FALSE(other.h.restore_decoder_memory(t0_us, "{\"decoders\":{\"d1\":{\"last_passing_number\":3,", error));
  CHECK(error == "not JSON with a \"decoders\" object");
  other.h.on_tcp_data(t0_us + 1'000'000, "decoder:d1", passing_frame(2, 8, t0_us, 11));
  CHECK(other.out.of(core::message_kind::passing).size() == 1);
  std::filesystem::remove_all(dir);
}

TEST_CASE("Hub: a RESEND that does not bring everything is asked again for what is missing, then given up",
          "[server][hub][p3]") {
  rink_hub r({"d1"}, true);
  auto& [cfg, out, h] = r;
  const auto resends = [&] {
    std::vector<std::pair<std::uint32_t, std::uint32_t>> got;
    for (const auto& [link, frame] : out.sent) {
      protocol::p3::stream_splitter sp;
      protocol::errc st;
      sp.put(frame, st);
      protocol::p3::record rec;
      if (st != protocol::errc::ok || protocol::p3::decode(sp.record(), rec) != protocol::errc::ok) continue;
      if (const auto* rs = std::get_if<protocol::p3::resend>(&rec.body))
        got.emplace_back(rs->from_passing.value_or(0), rs->until_passing.value_or(0));
    }
    return got;
  };
  // GIVEN passings 1 and 6 (2..5 missed), and the RESEND for them
  h.on_tcp_data(t0_us + 1'000'000, "decoder:d1", passing_frame(1, 8, t0_us + 900'000, 11));
  h.on_tcp_data(t0_us + 2'000'000, "decoder:d1", passing_frame(6, 8, t0_us + 1'900'000, 11));
  REQUIRE(resends() == std::vector<std::pair<std::uint32_t, std::uint32_t>>{{2, 5}});
  // WHEN only 2 and 3 come back
  for (std::uint32_t n : {2u, 3u})
    h.on_tcp_data(t0_us + 2'100'000, "decoder:d1", passing_frame(n, 8, t0_us + 1'000'000 + n * 10'000, 11));
  // THEN 3 s after the request 4..5 are asked again; nothing earlier
  h.advance_to(t0_us + 4'900'000);
  CHECK(resends().size() == 1);
  h.advance_to(t0_us + 5'100'000);
  REQUIRE(resends().size() == 2);
  CHECK(resends()[1] == std::pair<std::uint32_t, std::uint32_t>{4, 5});
  // AND once they come nothing more is asked
  for (std::uint32_t n : {4u, 5u})
    h.on_tcp_data(t0_us + 5'200'000, "decoder:d1", passing_frame(n, 8, t0_us + 1'000'000 + n * 10'000, 11));
  for (std::int64_t t = t0_us + 5'200'000; t < t0_us + 60'000'000; t += 100'000) h.advance_to(t);
  CHECK(resends().size() == 2);
  CHECK(out.of(core::message_kind::passing).size() == 6);
  const auto m = h.metrics_text();
  CHECK(m.find("rinknav_resend_requests_total{outcome=\"sent\"} 1\n") != std::string::npos);
  CHECK(m.find("rinknav_resend_requests_total{outcome=\"retried\"} 1\n") != std::string::npos);
  CHECK(m.find("rinknav_resend_requests_total{outcome=\"filled\"} 1\n") != std::string::npos);
  // WHEN a gap is never filled (the decoder no longer has those passings)
  out.sent.clear();
  h.on_tcp_data(t0_us + 60'000'000, "decoder:d1", passing_frame(9, 8, t0_us + 59'900'000, 11));
  for (std::int64_t t = t0_us + 60'000'000; t < t0_us + 200'000'000; t += 100'000) h.advance_to(t);
  // THEN it is asked 4 times in all (3, 6 and 12 s apart), then given up and counted
  const auto asked = resends();
  CHECK(asked.size() == 4);
  for (const auto& a : asked) CHECK(a == std::pair<std::uint32_t, std::uint32_t>{7, 8});
  CHECK(h.metrics_text().find("rinknav_resend_requests_total{outcome=\"abandoned\"} 1\n") != std::string::npos);
}

TEST_CASE(
    "Recorder: retention deletes the oldest sessions over the size limit and those past the age, never the current",
    "[server][recorder]") {
  namespace fs = std::filesystem;
  const auto dir = fs::temp_directory_path() / "rinknav-retention";
  fs::remove_all(dir);
  fs::create_directories(dir);
  // GIVEN five sessions of 1000 bytes written a day apart (the newest being written now), and
  // files that are not sessions
  const auto now = fs::file_time_type::clock::now();
  std::vector<fs::path> sessions;
  for (int age_days = 4; age_days >= 0; --age_days) {
    const auto p = dir / ("session-2026120" + std::to_string(5 - age_days) + "-100000.jsonl");
    std::ofstream(p) << std::string(1000, 'x');
    fs::last_write_time(p, now - std::chrono::hours(24 * age_days));
    sessions.push_back(p);
  }
  std::ofstream(dir / "decoders.state.json") << std::string(5000, 'y');
  std::ofstream(dir / "notes.txt") << std::string(5000, 'z');
  fs::last_write_time(dir / "notes.txt", now - std::chrono::hours(24 * 30));
  const std::string current = sessions.back().string();
  // WHEN they may total 2500 bytes
  auto deleted = core::prune_recordings(dir.string(), 2500, 0, current);
  // THEN the three oldest go, oldest first; the rest stays
  CHECK(deleted == std::vector<std::string>{sessions[0].string(), sessions[1].string(), sessions[2].string()});
  CHECK(fs::exists(sessions[3]));
  CHECK(fs::exists(sessions[4]));
  CHECK(fs::exists(dir / "decoders.state.json"));
  CHECK(fs::exists(dir / "notes.txt"));
  // AND with no size limit and 12 hours' age, the day-old one goes; the current one stays
  // even when it alone is over the limit
  deleted = core::prune_recordings(dir.string(), 0, 12LL * 3600 * 1'000'000, current);
  CHECK(deleted == std::vector<std::string>{sessions[3].string()});
  CHECK(core::prune_recordings(dir.string(), 10, 1, current).empty());
  CHECK(fs::exists(sessions[4]));
  fs::remove_all(dir);
}

TEST_CASE("Hub: a phone that stalls 5 s and then restarts (its clock from 0) is followed again at once",
          "[server][hub][imu]") {
  rink_hub r({"d1"});
  auto& [cfg, out, h] = r;
  const std::string src = "udp:10.0.0.5:50000";
  // GIVEN Ada's phone streaming 2 s at 100 Hz, its clock at 1000 s
  std::int64_t t = t0_us;
  for (int k = 0; k < 200; ++k, t += 10'000) h.on_udp(t, src, bytes_of(sensorlog(1000.0 + k * 0.01)));
  // WHEN it stalls 5 s (Wi-Fi gone), then comes back having restarted: its clock at 3 s, and
  // two of its datagrams repeated and one late, as Wi-Fi does
  t += 5'000'000;
  h.advance_to(t);
  const std::int64_t back_us = t;
  for (int k = 0; k < 200; ++k, t += 10'000) {
    h.on_udp(t, src, bytes_of(sensorlog(3.0 + k * 0.01)));
    if (k == 50 || k == 120) h.on_udp(t + 2'000, src, bytes_of(sensorlog(3.0 + k * 0.01)));
  }
  h.on_udp(t, src, bytes_of(sensorlog(3.0 + 100 * 0.01)));  // late, already had
  h.advance_to(t + 2'100'000);
  // THEN every new sample is taken, the repeats and the late one counted (not taken for a
  // restart of its clock), and the phone's clock is the new one
  const auto metrics = h.metrics_text();
  CHECK(metrics.find("rinknav_imu_samples_total{device=\"ada-phone\"} 400\n") != std::string::npos);
  CHECK(metrics.find("rinknav_imu_samples_dropped_total{reason=\"duplicate\"} 2\n") != std::string::npos);
  CHECK(metrics.find("rinknav_imu_samples_dropped_total{reason=\"late\"} 1\n") != std::string::npos);
  const auto status = out.of(core::message_kind::status);
  REQUIRE_FALSE(status.empty());
  const auto& device = status.back()["devices"][0];
  CHECK(device["device"] == "ada-phone");
  CHECK_THAT(device["clock_offset_s"].get<double>(), WithinAbs(static_cast<double>(back_us) / 1e6 - 3.0, 0.05));
  // AND it says she streams from the first sample (holdout scores a phone from then), not the
  // restart; and when it came last
  CHECK_THAT(device["first_seen"].get<double>(), WithinAbs(static_cast<double>(t0_us) / 1e6, 1e-6));
  CHECK_THAT(device["last_seen"].get<double>(),
             WithinAbs(static_cast<double>(t - 10'000) / 1e6, 1e-6));  // the late one is no sample
}
