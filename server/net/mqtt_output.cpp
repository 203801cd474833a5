#include "server/net/mqtt_output.hpp"

#include <mosquitto.h>
#include <spdlog/spdlog.h>

#include <mutex>

namespace rinknav::net {

namespace {
/// libmosquitto's process-wide setup, once.
void init_library() {
  static std::once_flag once;
  std::call_once(once, [] { mosquitto_lib_init(); });
}
}  // namespace

mqtt_output::mqtt_output(const config::mqtt_config& cfg) : cfg_(cfg) {
  init_library();
  mosq_ = mosquitto_new(cfg_.client_id.c_str(), true, this);
  if (!mosq_) {
    spdlog::error("mqtt: cannot create a client (out of memory?): no MQTT output");
    return;
  }
  mosquitto_connect_callback_set(mosq_, &mqtt_output::on_connect);
  mosquitto_disconnect_callback_set(mosq_, &mqtt_output::on_disconnect);
  mosquitto_reconnect_delay_set(mosq_, 1, 30, true);
  // A broker that stops acknowledging holds at most this many QoS 1 messages in flight.
  mosquitto_max_inflight_messages_set(mosq_, 100);
  // Asynchronous: the daemon starts whether or not the broker is there, and the loop thread
  // keeps trying. The thread first: libmosquitto 2.0 never retries a first connect that
  // failed before its thread ran (eclipse-mosquitto/mosquitto#1903, #2576).
  if (mosquitto_loop_start(mosq_) != MOSQ_ERR_SUCCESS) spdlog::error("mqtt: cannot start its thread: no MQTT output");
  const int rc = mosquitto_connect_async(mosq_, cfg_.host.c_str(), cfg_.port, 30);
  if (rc != MOSQ_ERR_SUCCESS) spdlog::warn("mqtt: {}:{}: {} (retrying)", cfg_.host, cfg_.port, mosquitto_strerror(rc));
  spdlog::info("mqtt: publishing to {}:{} under {}/", cfg_.host, cfg_.port, cfg_.topic);
}

mqtt_output::~mqtt_output() {
  if (!mosq_) return;
  mosquitto_disconnect(mosq_);
  mosquitto_loop_stop(mosq_, true);
  mosquitto_destroy(mosq_);
}

void mqtt_output::on_connect(mosquitto*, void* self, int rc) {
  auto* me = static_cast<mqtt_output*>(self);
  me->connected_ = rc == 0;
  if (rc == 0)
    spdlog::info("mqtt: connected to {}:{}", me->cfg_.host, me->cfg_.port);
  else
    spdlog::warn("mqtt: {}:{} refused the connection: {}", me->cfg_.host, me->cfg_.port, mosquitto_connack_string(rc));
}

void mqtt_output::on_disconnect(mosquitto*, void* self, int rc) {
  auto* me = static_cast<mqtt_output*>(self);
  me->connected_ = false;
  if (rc != 0) spdlog::warn("mqtt: lost {}:{} (reconnecting)", me->cfg_.host, me->cfg_.port);
}

void mqtt_output::publish(const std::string& topic, const std::string& payload, int qos) {
  if (!mosq_) return;
  const int rc =
      mosquitto_publish(mosq_, nullptr, topic.c_str(), static_cast<int>(payload.size()), payload.data(), qos, false);
  if (rc == MOSQ_ERR_SUCCESS) {
    ++sent_[qos];
    return;
  }
  ++refused_[qos];
  if (!warned_) {  // once: a broker away for an hour must not fill the log
    warned_ = true;
    spdlog::warn("mqtt: a message not taken ({}); counted in rinknav_mqtt_messages_total", mosquitto_strerror(rc));
  }
}

void mqtt_output::publish_event(core::message_kind kind, const std::string& skater, const std::string& json) {
  switch (kind) {
    case core::message_kind::status: return publish(cfg_.topic + "/status", json, 0);
    case core::message_kind::passing:
      return publish(cfg_.topic + "/" + (skater.empty() ? std::string("unassigned") : skater) + "/passing", json, 1);
    case core::message_kind::lap: return publish(cfg_.topic + "/" + skater + "/lap", json, 1);
    case core::message_kind::split: return publish(cfg_.topic + "/" + skater + "/split", json, 1);
    case core::message_kind::estimate: return;  // from the frames, at mqtt.rate_hz
  }
}

void mqtt_output::publish_frame(const core::estimates_frame& frame) {
  const std::int64_t slot = frame.t_us / static_cast<std::int64_t>(1e6 / cfg_.rate_hz);
  if (slot == last_frame_slot_) return;
  last_frame_slot_ = slot;
  for (const auto& [id, json] : frame.estimates) publish(cfg_.topic + "/" + *id + "/estimate", *json, 0);
}

std::string mqtt_output::metrics() const {
  std::string o =
      "# HELP rinknav_mqtt_connected Whether the MQTT broker (config mqtt.url) is connected.\n"
      "# TYPE rinknav_mqtt_connected gauge\nrinknav_mqtt_connected " +
      std::string(connected_ ? "1" : "0") + "\n";
  o += "# HELP rinknav_mqtt_messages_total Messages given to the MQTT client, or refused by it (not connected, "
       "too many in flight), by QoS.\n# TYPE rinknav_mqtt_messages_total counter\n";
  for (int q = 0; q < 2; ++q) {
    o += "rinknav_mqtt_messages_total{qos=\"" + std::to_string(q) + "\",outcome=\"sent\"} " + std::to_string(sent_[q]) +
         "\n";
    o += "rinknav_mqtt_messages_total{qos=\"" + std::to_string(q) + "\",outcome=\"refused\"} " +
         std::to_string(refused_[q]) + "\n";
  }
  return o;
}

}  // namespace rinknav::net
