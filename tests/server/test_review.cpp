// The after-session review (server/analysis): a lap measured on the smoothed track against
// figures worked out by hand, the review's JSON, and the catalog of record_dir behind /review
// on a session rinknav-sim wrote (list, review, cache, delete, names that leave the folder).
#include <catch2/catch.hpp>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <future>
#include <sstream>

#include <nlohmann/json.hpp>

#include "config/config.hpp"
#include "server/analysis/session_catalog.hpp"
#include "server/analysis/session_review.hpp"
#include "server/core/recorder.hpp"
#include "server/daemon_harness.hpp"

using namespace rinknav;
using Catch::Matchers::WithinAbs;
namespace fs = std::filesystem;

namespace {

const config::rink_config rink{"T", 111.945, 26.0, 4.0};

/// A skater on the measurement line at speed_at(station) m/s from station s_start for
/// duration_s, sampled at 10 Hz as the smoother gives it (station unwrapped).
template <typename Speed>
std::vector<analysis::track_sample> skate(double s_start, double duration_s, Speed speed_at,
                                          std::optional<double> stroke_straight = {},
                                          std::optional<double> stroke_curve = {}) {
  const fusion::track track(rink);
  std::vector<analysis::track_sample> out;
  double s = s_start;
  const double dt = 0.001;  // integrated finely, sampled at 10 Hz
  for (int k = 0; k <= static_cast<int>(duration_s / dt); ++k) {
    const double t = 1000 + k * dt;
    if (k % 100 == 0) {
      const bool curve = track.segment_at(s).curve;
      out.push_back({t, s, speed_at(s), 0, curve ? stroke_curve : stroke_straight});
    }
    s += speed_at(s) * dt;
  }
  return out;
}

/// The UTC time the samples reach station s (linear between samples).
double time_at(const std::vector<analysis::track_sample>& v, double s) {
  for (std::size_t i = 1; i < v.size(); ++i)
    if (v[i].station_m >= s)
      return v[i - 1].t + (s - v[i - 1].station_m) / (v[i].station_m - v[i - 1].station_m) * (v[i].t - v[i - 1].t);
  return v.back().t;
}

}  // namespace

TEST_CASE("review: a lap at 12 m/s has 100 m in 8.33 s, equal curve entry and exit, fastest = slowest", "[review]") {
  const fusion::track track(rink);
  const double finish = 20, lap = track.lap_m();
  // GIVEN a skater at a steady 12 m/s from 30 m before the finish line, for two laps
  const auto samples = skate(
      finish - 30, 2.5 * lap / 12, [](double) { return 12.0; }, 1.4, 1.2);
  const double start_t = time_at(samples, finish), end_t = time_at(samples, finish + lap);
  // WHEN the lap between her finish crossings is measured (decoder lap time a little off)
  const auto r = analysis::measure_lap(track, finish, samples, {}, {end_t, end_t - start_t + 0.01, 1});
  // THEN the profile covers the lap, and the figures are those of 12 m/s
  REQUIRE(r.has_profile());
  CHECK(r.lap_time_s == Approx(end_t - start_t + 0.01));  // the decoder's, not the track's
  REQUIRE(r.elapsed_s.size() == analysis::lap_grid_m(lap).size());
  CHECK(r.elapsed_s.back() == Approx(r.lap_time_s));  // the lap's times pinned to its crossings
  REQUIRE(r.splits_100m.size() == 4);
  for (int i = 0; i < 3; ++i) CHECK_THAT(r.splits_100m[i].time_s, WithinAbs(100.0 / 12, 0.01));
  CHECK_THAT(r.splits_100m[3].to_m - r.splits_100m[3].from_m, WithinAbs(lap - 300, 1e-9));
  REQUIRE(r.curves.size() == 2);
  for (const auto& c : r.curves) {
    CHECK_THAT(c.entry_mps, WithinAbs(12, 1e-6));
    CHECK_THAT(c.exit_mps, WithinAbs(12, 1e-6));
    CHECK_THAT(c.to_m - c.from_m, WithinAbs(track.curve_m(), 1e-9));
  }
  // The first curve starts where the bottom straight ends, measured from the finish line.
  CHECK_THAT(r.curves[0].from_m, WithinAbs(track.straight_m() - finish, 1e-9));
  CHECK_THAT(r.fastest_50m.time_s, WithinAbs(50.0 / 12, 0.01));
  CHECK_THAT(r.slowest_50m.time_s, WithinAbs(50.0 / 12, 0.01));
  REQUIRE(r.stroke_rate_straights_hz);
  REQUIRE(r.stroke_rate_curves_hz);
  // (a metre at a curve's end takes the rate of the 10 Hz sample nearest it: within 0.005)
  CHECK_THAT(*r.stroke_rate_straights_hz, WithinAbs(1.4, 0.005));
  CHECK_THAT(*r.stroke_rate_curves_hz, WithinAbs(1.2, 0.005));
  // AND the profile's points lie on the measurement line where the grid says
  const auto p = track.at(finish + 100);
  CHECK_THAT(r.x_m[100], WithinAbs(p.x_m, 0.01));
  CHECK_THAT(r.y_m[100], WithinAbs(p.y_m, 0.01));
}

TEST_CASE("review: the slowest 50 m is found where the skater slowed, the fastest where she sped up", "[review]") {
  const fusion::track track(rink);
  const double lap = track.lap_m();
  // GIVEN 12 m/s, but 9 m/s between 200 and 250 m after the finish (at 0) and 14 m/s from 300 to 350
  const auto speed = [&](double s) {
    const double m = track.wrap(s);
    return m >= 200 && m < 250 ? 9.0 : m >= 300 && m < 350 ? 14.0 : 12.0;
  };
  // (and the decoder's crossings 0.25 s before the track has her at the line, 3 m: the lap is
  // measured from the line, not from where the track was at the crossing)
  const auto samples = skate(-20, 2.2 * lap / 12, speed);
  const double start_t = time_at(samples, 0) - 0.25, end_t = time_at(samples, lap) - 0.25;
  const auto r = analysis::measure_lap(track, 0, samples, {}, {end_t, end_t - start_t, 3});
  REQUIRE(r.has_profile());
  // THEN the stretches are those 50 m (to the metre), and their times those speeds'
  CHECK_THAT(r.slowest_50m.from_m, WithinAbs(200, 1.0));
  CHECK_THAT(r.slowest_50m.time_s, WithinAbs(50.0 / 9, 0.05));
  CHECK_THAT(r.fastest_50m.from_m, WithinAbs(300, 1.0));
  CHECK_THAT(r.fastest_50m.time_s, WithinAbs(50.0 / 14, 0.05));
  // AND the 200–300 m split holds the slow 50 m
  CHECK_THAT(r.splits_100m[2].time_s, WithinAbs(50.0 / 9 + 50.0 / 12, 0.05));
  CHECK(!r.stroke_rate_straights_hz);  // no phone: no stroke rate, not a zero
}

TEST_CASE("review: the loops pin the lap's times, the smoothed track gives the shape between them", "[review]") {
  const fusion::track track(rink);
  const double lap = track.lap_m();
  // GIVEN a smoothed track at 12 m/s, and her passings: the finish at the lap's ends, a loop at
  // 150 m crossed 0.2 s later than the track has it, a loop at 300 m as the track has it, and a
  // read 2 s off at 250 m (another lap's, or a misread)
  const auto samples = skate(-20, 2.2 * lap / 12, [](double) { return 12.0; });
  const double start_t = time_at(samples, 0), end_t = time_at(samples, lap);
  const std::vector<analysis::passing_at> passings{{start_t, 0},
                                                   {time_at(samples, 150) + 0.2, 150},
                                                   {time_at(samples, 250) + 2.0, 250},
                                                   {time_at(samples, 300), 300},
                                                   {end_t, 0}};
  const auto r = analysis::measure_lap(track, 0, samples, passings, {end_t, end_t - start_t, 1});
  REQUIRE(r.has_profile());
  // THEN at each believed loop the lap's time is the decoder's; between, the offset is shared
  CHECK_THAT(r.elapsed_s[150], WithinAbs(150.0 / 12 + 0.2, 1e-6));
  CHECK_THAT(r.elapsed_s[300], WithinAbs(300.0 / 12, 1e-6));
  CHECK_THAT(r.elapsed_s[75], WithinAbs(75.0 / 12 + 0.1, 1e-6));
  CHECK_THAT(r.elapsed_s[225], WithinAbs(225.0 / 12 + 0.1, 1e-6));  // the read 2 s off is no anchor
  CHECK(r.elapsed_s.back() == Approx(end_t - start_t));
  // AND the splits add up to the decoder's lap time
  double sum = 0;
  for (const auto& sp : r.splits_100m) sum += sp.time_s;
  CHECK_THAT(sum, WithinAbs(r.lap_time_s, 1e-9));
  // AND speeds are the track's, not bent by the anchors
  CHECK_THAT(r.speed_mps[200], WithinAbs(12, 1e-9));
}

TEST_CASE("review: a lap the smoothed track does not cover keeps its decoder time and has no profile", "[review]") {
  const fusion::track track(rink);
  // GIVEN a track that starts 100 m after the finish line (the phone joined mid-lap)
  const auto samples = skate(100, 60, [](double) { return 12.0; });
  const double end_t = time_at(samples, track.lap_m());
  const auto r = analysis::measure_lap(track, 0, samples, {}, {end_t, 33.3, 1});
  CHECK(!r.has_profile());
  CHECK(r.lap_time_s == 33.3);
  CHECK(r.start_t == Approx(end_t - 33.3));
  CHECK(r.splits_100m.empty());
}

TEST_CASE("review JSON: straights and curves cover the lap from the finish line, loops placed after it", "[review]") {
  const fusion::track track(rink);
  analysis::session_review r;
  r.file = "s.jsonl";
  r.rink = rink;
  r.lap_m = track.lap_m();
  r.finish_s_m = 20;
  r.loops = {{"finish", 20, "d1"}, {"L2", 10, "d2"}};
  const auto j = nlohmann::json::parse(analysis::review_json(r));
  CHECK(j["type"] == "review");
  CHECK(j["version"] == analysis::review_version);
  double at = 0;
  int curves = 0;
  for (const auto& seg : j["segments"]) {
    CHECK_THAT(seg["from_m"].get<double>(), WithinAbs(at, 0.01));
    at = seg["to_m"];
    curves += seg["kind"] == "curve";
  }
  CHECK_THAT(at, WithinAbs(track.lap_m(), 0.01));
  CHECK(curves == 2);
  CHECK(j["segments"].size() == 5);  // the finish is on the bottom straight: it is cut in two
  CHECK(j["loops"][0]["at_m"] == 0.0);
  CHECK_THAT(j["loops"][1]["at_m"].get<double>(), WithinAbs(track.lap_m() - 10, 0.01));
  CHECK(j["grid_m"].back() == Approx(track.lap_m()).margin(0.001));
}

namespace {
struct catalog_fixture {
  fs::path dir = fs::temp_directory_path() / ("rinknav-review-" + std::to_string(test::utc_now_us()));
  std::string cfg_path = std::string(RINKNAV_SOURCE_DIR) + "/config/sormarka.json";
  config::config cfg;
  catalog_fixture() {
    fs::create_directories(dir / "sessions");
    std::string err, o, e;
    cfg = *config::load(cfg_path, err);
    // 80 s of training: two skaters with phones, one without
    REQUIRE(test::run_program({std::string(RINKNAV_BIN_DIR) + "/rinknav-sim", "--config", cfg_path, "--seed", "3",
                               "--duration", "80", "--skater", "s1=training:back", "--skater", "s4=training:nophone",
                               "--session", (dir / "sessions" / "session-a.jsonl").string()},
                              o, e) == 0);
  }
  ~catalog_fixture() { fs::remove_all(dir); }
  std::pair<unsigned, std::string> review(analysis::session_catalog& c, const std::string& name,
                                          const std::string& recording = "") {
    std::promise<std::pair<unsigned, std::string>> p;
    auto f = p.get_future();
    c.review(name, recording, [&](unsigned st, std::string body) { p.set_value({st, std::move(body)}); });
    REQUIRE(f.wait_for(std::chrono::seconds(60)) == std::future_status::ready);
    return f.get();
  }
};
}  // namespace

TEST_CASE_METHOD(catalog_fixture, "review catalog: a session listed, reviewed once, then from its cache",
                 "[review][catalog]") {
  analysis::session_catalog catalog(cfg, (dir / "sessions").string(), "config text");
  // WHEN listing: the session with its times from its first and last lines, not yet reviewed
  auto list = nlohmann::json::parse(catalog.list_json("", false));
  REQUIRE(list["sessions"].size() == 1);
  auto row = list["sessions"][0];
  CHECK(row["name"] == "session-a.jsonl");
  CHECK_THAT(row["duration_s"].get<double>(), WithinAbs(80, 2));
  CHECK(row["reviewed"] == false);
  CHECK(row["laps"].is_null());
  CHECK(list["can_delete"] == false);
  // WHEN reviewing it
  const auto [status, body] = review(catalog, "session-a.jsonl");
  REQUIRE(status == 200);
  const auto j = nlohmann::json::parse(body);
  REQUIRE(j["skaters"].size() == 2);
  std::size_t laps = 0;
  for (const auto& sk : j["skaters"]) {
    laps += sk["laps"].size();
    for (const auto& l : sk["laps"])
      if (l["profile"]) CHECK(l["speed_mps"].size() == j["grid_m"].size());
  }
  CHECK(laps >= 3);
  // THEN it is kept beside the recording, and the list now names skaters and counts laps
  const auto cache = core::review_cache_path((dir / "sessions" / "session-a.jsonl").string());
  REQUIRE(fs::exists(cache));
  row = nlohmann::json::parse(catalog.list_json("", true))["sessions"][0];
  CHECK(row["reviewed"] == true);
  CHECK(row["laps"] == laps);
  CHECK(row["skaters"].size() == 2);
  // AND the cache's first line says what the list shows and what it is valid for
  std::string header_line;
  {
    std::ifstream in(cache);
    std::getline(in, header_line);
  }
  auto header = nlohmann::json::parse(header_line);
  CHECK(header["version"] == analysis::review_version);
  CHECK(header["bytes"] == fs::file_size(dir / "sessions" / "session-a.jsonl"));
  CHECK(header["laps"] == laps);
  // AND a second review is the cached file (a marked copy is what comes back)
  auto marked = j;
  marked["file"] = "from-the-cache";
  std::ofstream(cache) << header.dump() << "\n" << marked.dump();
  CHECK(nlohmann::json::parse(review(catalog, "session-a.jsonl").second)["file"] == "from-the-cache");
  // AND a cache of another version, or of the recording at another size, is not taken
  for (const auto& [key, value] : {std::pair<std::string, nlohmann::json>{"version", analysis::review_version + 1},
                                   {"bytes", header["bytes"].get<std::uint64_t>() - 1}}) {
    auto stale = header;
    stale[key] = value;
    std::ofstream(cache) << stale.dump() << "\n" << marked.dump();
    CHECK(nlohmann::json::parse(review(catalog, "session-a.jsonl").second)["file"] == "session-a.jsonl");
  }
}

TEST_CASE_METHOD(catalog_fixture, "review catalog: names outside the folder are no session, the recording stays",
                 "[review][catalog]") {
  analysis::session_catalog catalog(cfg, (dir / "sessions").string(), "config text");
  std::ofstream(dir / "secret.jsonl") << "{}\n";
  fs::create_symlink(dir / "secret.jsonl", dir / "sessions" / "link.jsonl");
  for (const auto* name : {"../secret.jsonl", "link.jsonl", ".hidden.jsonl", "config.json", "", "a/b.jsonl"}) {
    INFO(name);
    CHECK(analysis::session_catalog::valid_name(name) == (std::string(name) == "link.jsonl"));  // a link: no file
    CHECK(review(catalog, name).first == 404);
    CHECK(catalog.remove(name, "") == analysis::session_catalog::removal::not_found);
  }
  CHECK(fs::exists(dir / "secret.jsonl"));
  // The listing has neither the link nor anything outside.
  CHECK(nlohmann::json::parse(catalog.list_json("", true))["sessions"].size() == 1);
  // The file being recorded is never deleted; another is, with its review.
  const auto session = (dir / "sessions" / "session-a.jsonl").string();
  CHECK(catalog.remove("session-a.jsonl", session) == analysis::session_catalog::removal::recording);
  // The recording is reviewed as far as it goes, and not kept (it grows).
  REQUIRE(review(catalog, "session-a.jsonl", session).first == 200);
  CHECK(!fs::exists(core::review_cache_path(session)));
  REQUIRE(review(catalog, "session-a.jsonl").first == 200);
  REQUIRE(fs::exists(core::review_cache_path(session)));
  CHECK(catalog.remove("session-a.jsonl", "") == analysis::session_catalog::removal::deleted);
  CHECK(!fs::exists(session));
  CHECK(!fs::exists(core::review_cache_path(session)));
  CHECK(nlohmann::json::parse(catalog.list_json("", true))["sessions"].empty());
}
