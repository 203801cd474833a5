// The hub's outputs: estimates, splits and status to the subscribers, the hello, /metrics.
#include "server/core/hub.hpp"

#include <cmath>

#include "protocol/messages.hpp"
#include "protocol/units.hpp"

namespace rinknav::core {

namespace p3 = protocol::p3;
using protocol::errc;
using protocol::errc_name;

namespace {
constexpr const char* drop_reason_names[] = {"unknown_device", "unknown_device_cap", "duplicate",
                                             "incomplete",     "too_dense",          "late"};

/// A Prometheus label value, escaped.
std::string label(std::string_view v) {
  std::string s;
  for (char c : v) {
    if (c == '"' || c == '\\') s.push_back('\\');
    if (c == '\n') {
      s += "\\n";
      continue;
    }
    s.push_back(c);
  }
  return s;
}

void metric_line(std::string& o, const std::string& name_and_labels, double v) {
  o += name_and_labels;
  o.push_back(' ');
  protocol::msg::append_json_number(o, v);
  o.push_back('\n');
}
}  // namespace

// ---- outputs --------------------------------------------------------------------------------

void hub::publish_estimate(skater& sk, std::int64_t t_us) {
  auto& in = sk.latest;
  in.st = sk.pipeline->state_at(t_us);
  in.lap = sk.splits.laps();
  in.distance_m = sk.odometer.show(in.st.t_us, in.st.speed_mps, std::max(0.0, in.st.path_m - sk.origin_distance_m));
  in.arrival_clock_only = sk.arrival_clock_only;
  in.recent_loop = sk.pipeline->last_passing_us() && in.st.t_us - *sk.pipeline->last_passing_us() < 60'000'000;
  in.stroke_rate_hz = in.st.imu ? sk.pipeline->stroke_rate_hz() : std::nullopt;
  ++sk.latest_seq;
  sk.latest_at_us = now_us_;
  // Serialised only if someone takes it now (or a frame later): at 100 Hz a skater, most
  // estimates of a 25 Hz dashboard's skaters are never sent.
  if (out_.wants_estimate(sk.cfg->id, in.st.t_us)) out_.publish_estimate(sk.cfg->id, in.st.t_us, latest_json(sk));
  auto& speeds = sk.recent_speeds;
  const double t_s = seconds(in.st.t_us);
  if (speeds.empty() || t_s >= speeds.back().first + 0.25 || t_s < speeds.back().first - 1) {
    if (!speeds.empty() && t_s < speeds.back().first) speeds.clear();  // time went back: a new clock
    speeds.emplace_back(t_s, in.st.speed_mps);
    while (speeds.back().first - speeds.front().first > speeds_kept_s) speeds.pop_front();
  }
  for (const auto& split : sk.splits.on_state(in.st)) publish_split(sk, split);
}

protocol::msg::estimate hub::estimate_of(const skater& sk) const {
  const auto& in = sk.latest;
  const auto& st = in.st;
  const auto pt = track_.at(st.station_m, st.lateral_m);
  protocol::msg::estimate e;
  e.skater = sk.cfg->id;
  e.t = seconds(st.t_us);
  e.x = pt.x_m;
  e.y = pt.y_m;
  e.s = track_.wrap(st.station_m);
  e.lap = in.lap;
  e.distance_m = in.distance_m;
  e.speed = st.speed_mps;
  e.heading = pt.heading_rad;
  e.vx = st.speed_mps * std::cos(pt.heading_rad);
  e.vy = st.speed_mps * std::sin(pt.heading_rad);
  e.sigma_pos = st.sigma_pos_m;
  e.sigma_speed = st.sigma_speed_mps;
  e.src = st.imu ? (in.recent_loop ? protocol::msg::source::fused : protocol::msg::source::imu)
                 : protocol::msg::source::loops;
  e.stroke_rate_hz = in.stroke_rate_hz;
  if (in.arrival_clock_only)
    e.sigma_pos = std::hypot(e.sigma_pos, 0.4 * st.speed_mps);  // clock from arrival times only
  return e;
}

const std::shared_ptr<const std::string>& hub::latest_json(skater& sk) {
  if (sk.latest_json_seq != sk.latest_seq) {
    scratch_.clear();
    protocol::msg::write(scratch_, estimate_of(sk));
    sk.latest_json = std::make_shared<const std::string>(scratch_);
    sk.latest_json_seq = sk.latest_seq;
  }
  return sk.latest_json;
}

void hub::publish_frame(std::int64_t t_us) {
  estimates_frame f;
  f.t_us = t_us;
  std::vector<std::string_view> parts;
  for (auto& sk : skaters_) {
    if (sk.latest_seq == 0 || t_us - sk.latest_at_us > frame_keep_us) continue;
    f.estimates.emplace_back(&sk.cfg->id, latest_json(sk));
    parts.emplace_back(*f.estimates.back().second);
  }
  scratch_.clear();
  protocol::msg::write_estimates_frame(scratch_, seconds(t_us), parts);
  f.json = std::make_shared<const std::string>(scratch_);
  out_.publish_frame(f);
}

void hub::publish_split(skater& sk, const protocol::msg::split& m) {
  scratch_.clear();
  protocol::msg::write(scratch_, m);
  out_.publish(message_kind::split, sk.cfg->id, std::make_shared<const std::string>(scratch_));
}

std::string hub::history_json() const {
  std::string out = "{\"type\":\"history\",\"t\":";
  protocol::msg::append_json_fixed(out, seconds(now_us_), 6);
  out += ",\"skaters\":[";
  bool first = true;
  for (const auto& sk : skaters_) {
    if (sk.splits.kept_size() == 0 && sk.recent_speeds.empty()) continue;
    if (!first) out += ',';
    first = false;
    out += "{\"skater\":";
    protocol::msg::append_json_string(out, sk.cfg->id);
    out += ",\"speeds\":[";
    for (std::size_t i = 0; i < sk.recent_speeds.size(); ++i) {
      out += i ? ",[" : "[";
      protocol::msg::append_json_fixed(out, sk.recent_speeds[i].first, 6);  // as the estimate's t
      out += ',';
      protocol::msg::append_json_fixed(out, sk.recent_speeds[i].second, 3);
      out += ']';
    }
    out += "],\"events\":[";
    sk.splits.write_kept(out);  // each a whole lap or split message, as it was sent
    out += "]}";
  }
  out += "]}";
  return out;
}

void hub::publish_status(std::int64_t now_us) {
  protocol::msg::status st;
  st.t = seconds(now_us);
  for (const auto& d : decoders_) {
    protocol::msg::decoder_status ds;
    ds.id = d.cfg->id;
    ds.connected = d.connected;
    ds.clock_offset_s = d.clock.offset_s();
    if (d.last_status_us) ds.last_status = seconds(*d.last_status_us);
    switch (d.clock.current_source()) {
      case fusion::decoder_clock::source::get_time: ds.clock_source = "get_time"; break;
      case fusion::decoder_clock::source::config: ds.clock_source = "config"; break;
      case fusion::decoder_clock::source::arrival: ds.clock_source = "arrival"; break;
      case fusion::decoder_clock::source::none: ds.clock_source = "none"; break;
    }
    st.decoders.push_back(std::move(ds));
  }
  for (const auto& sk : skaters_) {
    if (!sk.cfg->imu_device || sk.last_seen_us == 0) continue;
    const bool silent = now_us - sk.last_seen_us > 2'000'000;
    st.devices.push_back({*sk.cfg->imu_device, sk.cfg->id, silent ? 0.0 : sk.rate_hz, seconds(sk.first_seen_us),
                          seconds(sk.last_seen_us), sk.clock ? sk.clock->offset_s() : std::nullopt});
  }
  for (const auto& [name, u] : unknown_devices_)
    st.unknown_devices.push_back({name, seconds(u.last_seen_us), u.datagrams});
  scratch_.clear();
  protocol::msg::write(scratch_, st);
  out_.publish(message_kind::status, "", std::make_shared<const std::string>(scratch_));
}

std::string hub::hello_json() const {
  protocol::msg::hello h;
  h.server = std::string("rinknavd ") + RINKNAV_VERSION;
  h.rink = {cfg_.rink.name, cfg_.rink.straight_m, cfg_.rink.inner_radius_m, cfg_.rink.lane_width_m, track_.lap_m()};
  for (const auto& l : cfg_.loops) h.loops.push_back({l.name, l.s_m});
  for (const auto& s : cfg_.skaters) h.skaters.push_back({s.id, s.name});
  std::string out;
  protocol::msg::write(out, h);
  return out;
}

std::string hub::metrics_text() const {
  std::string o;
  const auto line = [&o](const std::string& name_and_labels, double v) { metric_line(o, name_and_labels, v); };
  o += "# HELP rinknav_imu_samples_total IMU samples accepted into a pipeline.\n# TYPE rinknav_imu_samples_total "
       "counter\n";
  for (const auto& sk : skaters_)
    if (sk.cfg->imu_device)
      line("rinknav_imu_samples_total{device=\"" + label(*sk.cfg->imu_device) + "\"}",
           static_cast<double>(sk.imu_samples));
  o += "# HELP rinknav_imu_samples_dropped_total IMU samples not fused, by reason.\n# TYPE "
       "rinknav_imu_samples_dropped_total counter\n";
  static_assert(std::size(drop_reason_names) == drop_reason_count, "one name per drop_reason");
  for (std::size_t r = 0; r < drop_reason_count; ++r)
    line(std::string("rinknav_imu_samples_dropped_total{reason=\"") + drop_reason_names[r] + "\"}",
         static_cast<double>(imu_dropped_[r]));
  o += "# HELP rinknav_passings_total Passings received, by decoder.\n# TYPE rinknav_passings_total counter\n";
  for (const auto& d : decoders_) {
    auto it = passings_.find(d.cfg->id);
    line("rinknav_passings_total{decoder=\"" + label(d.cfg->id) + "\"}",
         it == passings_.end() ? 0.0 : static_cast<double>(it->second));
  }
  o += "# HELP rinknav_resend_requests_total RESEND requests for missed passings: sent, retried (not all came), "
       "filled (all came), abandoned (after the last try).\n# TYPE rinknav_resend_requests_total counter\n";
  for (const char* outcome : {"sent", "retried", "filled", "abandoned"}) {
    const auto it = resend_outcomes_.find(outcome);
    line(std::string("rinknav_resend_requests_total{outcome=\"") + outcome + "\"}",
         static_cast<double>(it == resend_outcomes_.end() ? 0 : it->second));
  }
  o += "# HELP rinknav_passing_outcomes_total What the filter did with passings.\n# TYPE "
       "rinknav_passing_outcomes_total counter\n";
  for (const auto& [r, n] : passing_outcomes_)
    line("rinknav_passing_outcomes_total{outcome=\"" + label(r) + "\"}", static_cast<double>(n));
  o += "# HELP rinknav_rejected_total Malformed input, counted and skipped.\n# TYPE rinknav_rejected_total counter\n";
  for (const auto& [k, n] : rejected_)
    line("rinknav_rejected_total{port=\"" + label(k.first) + "\",reason=\"" + label(k.second) + "\"}",
         static_cast<double>(n));
  o += "# HELP rinknav_decoder_connected 1 while the decoder's link is up.\n# TYPE rinknav_decoder_connected gauge\n";
  for (const auto& d : decoders_)
    line("rinknav_decoder_connected{decoder=\"" + label(d.cfg->id) + "\"}", d.connected ? 1 : 0);
  o += "# HELP rinknav_decoder_clock_offset_seconds Decoder RTC minus UTC.\n# TYPE "
       "rinknav_decoder_clock_offset_seconds gauge\n";
  for (const auto& d : decoders_)
    if (auto off = d.clock.offset_s())
      line("rinknav_decoder_clock_offset_seconds{decoder=\"" + label(d.cfg->id) + "\"}", *off);
  o += "# HELP rinknav_unknown_devices IMU devices seen that no skater has.\n# TYPE rinknav_unknown_devices gauge\n";
  line("rinknav_unknown_devices", static_cast<double>(unknown_devices_.size()));
  o += "# HELP rinknav_websocket_clients Connected dashboard clients.\n# TYPE rinknav_websocket_clients gauge\n";
  line("rinknav_websocket_clients", static_cast<double>(ws_clients_));
  o += "# HELP rinknav_websocket_frame_clients Of them, those whose subscription takes frames.\n# TYPE "
       "rinknav_websocket_frame_clients gauge\n";
  line("rinknav_websocket_frame_clients", static_cast<double>(ws_frame_clients_));
  o += "# HELP rinknav_queue_drops_total Estimates dropped or replaced in slow clients' queues.\n# TYPE "
       "rinknav_queue_drops_total counter\n";
  line("rinknav_queue_drops_total", static_cast<double>(queue_drops_));
  o += "# HELP rinknav_filter_step_seconds Time spent in the per-skater filter per IMU sample (one sample in 16 "
       "timed).\n# TYPE "
       "rinknav_filter_step_seconds summary\n";
  line("rinknav_filter_step_seconds_sum", filter_step_seconds_sum_);
  line("rinknav_filter_step_seconds_count", static_cast<double>(filter_steps_));
  if (rec_) {
    o += "# HELP rinknav_recording_ok 1 while the recording's writes succeed.\n# TYPE rinknav_recording_ok gauge\n";
    line("rinknav_recording_ok", rec_->ok() ? 1.0 : 0.0);
    o += "# HELP rinknav_recording_write_errors_total Failed writes of the recording (a full disk).\n# TYPE "
         "rinknav_recording_write_errors_total counter\n";
    line("rinknav_recording_write_errors_total", static_cast<double>(rec_->write_errors()));
    o += "# HELP rinknav_recording_lines_lost_total Inputs that could not be recorded.\n# TYPE "
         "rinknav_recording_lines_lost_total counter\n";
    line("rinknav_recording_lines_lost_total", static_cast<double>(rec_->lines_lost()));
  }
  append_skater_metrics(o);
  return o;
}

std::vector<std::pair<std::string, bool>> hub::decoder_links() const {
  std::vector<std::pair<std::string, bool>> out;
  for (const auto& d : decoders_) out.emplace_back(d.cfg->id, d.connected);
  return out;
}

void hub::append_skater_metrics(std::string& o) const {
  // One counter per skater with a phone (the others have no EKF).
  const auto per_phone = [&](const char* name, const char* help, auto value) {
    o += std::string("# HELP ") + name + " " + help + "\n# TYPE " + name + " counter\n";
    for (const auto& sk : skaters_)
      if (sk.cfg->imu_device)
        metric_line(o, std::string(name) + "{skater=\"" + label(sk.cfg->id) + "\"}",
                    static_cast<double>(value(sk.pipeline->metrics())));
  };
  per_phone("rinknav_ekf_restarts_total", "Times a skater's EKF disagreed with the loops and restarted from them.",
            [](const fusion::pipeline_metrics& m) { return m.ekf_restarts; });
  per_phone("rinknav_curve_landmarks_total", "Curve starts and ends found in a skater's yaw rate and fused as lines.",
            [](const fusion::pipeline_metrics& m) { return m.curve_landmarks; });
  per_phone("rinknav_prediction_checks_total",
            "Passings at which a skater's EKF and loops-only predictions were both checked before fusing it.",
            [](const fusion::pipeline_metrics& m) { return m.checked_passings; });
  o += "# HELP rinknav_prediction_rms_meters A skater's recent RMS along-track error at the loops, before each was "
       "fused, by estimator: what is shown weighs them by it.\n# TYPE rinknav_prediction_rms_meters gauge\n";
  for (const auto& sk : skaters_) {
    if (!sk.cfg->imu_device) continue;
    const auto m = sk.pipeline->metrics();
    const std::string skater = "rinknav_prediction_rms_meters{skater=\"" + label(sk.cfg->id) + "\",estimator=\"";
    metric_line(o, skater + "ekf\"}", m.ekf_rms_m);
    metric_line(o, skater + "loops\"}", m.loops_rms_m);
  }
  o +=
      "# HELP rinknav_ekf_gate_total A skater's EKF measurements by kind, passed or refused by their innovation gate.\n"
      "# TYPE rinknav_ekf_gate_total counter\n";
  for (const auto& sk : skaters_) {
    if (!sk.cfg->imu_device) continue;
    const auto gates = sk.pipeline->metrics().gates;
    for (std::size_t k = 0; k < fusion::measurement_names.size(); ++k)
      for (const bool passed : {true, false})
        metric_line(o,
                    "rinknav_ekf_gate_total{skater=\"" + label(sk.cfg->id) + "\",measurement=\"" +
                        fusion::measurement_names[k] + "\",result=\"" + (passed ? "accepted" : "rejected") + "\"}",
                    static_cast<double>((passed ? gates.accepted : gates.rejected)[k]));
  }
}

}  // namespace rinknav::core
