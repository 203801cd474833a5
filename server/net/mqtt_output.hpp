#pragma once
/// The optional MQTT output (config `mqtt`): the hub's JSON messages to a broker, for a central
/// view of several rinks without chaining daemons. Topics `{topic}/{skater}/estimate` (QoS 0,
/// mqtt.rate_hz a skater), `{topic}/{skater}/passing|lap|split` (QoS 1; passings of no skater
/// under `unassigned`), `{topic}/status` (QoS 0). libmosquitto keeps the connection in its own
/// thread and reconnects (1 to 30 s); a message it cannot take is counted, never waited for.
#include <atomic>
#include <cstdint>
#include <memory>
#include <string>

#include "config/config.hpp"
#include "server/core/hub.hpp"

struct mosquitto;

namespace rinknav::net {

class mqtt_output {
 public:
  explicit mqtt_output(const config::mqtt_config& cfg);
  ~mqtt_output();
  mqtt_output(const mqtt_output&) = delete;
  mqtt_output& operator=(const mqtt_output&) = delete;

  /// A passing, lap, split (QoS 1) or status (QoS 0).
  void publish_event(core::message_kind kind, const std::string& skater, const std::string& json);
  /// Each skater's estimate of the frame, if one is due at mqtt.rate_hz.
  void publish_frame(const core::estimates_frame& frame);
  bool connected() const noexcept { return connected_.load(); }
  /// rinknav_mqtt_connected, rinknav_mqtt_messages_total{qos,outcome}.
  std::string metrics() const;

 private:
  void publish(const std::string& topic, const std::string& payload, int qos);
  static void on_connect(mosquitto*, void* self, int rc);
  static void on_disconnect(mosquitto*, void* self, int rc);

  config::mqtt_config cfg_;
  mosquitto* mosq_ = nullptr;
  std::atomic<bool> connected_{false};
  std::int64_t last_frame_slot_ = -1;
  std::uint64_t sent_[2] = {0, 0}, refused_[2] = {0, 0};  ///< by QoS 0 / 1
  bool warned_ = false;
};

}  // namespace rinknav::net
