/*
 * Arduino / Teensy wrapper of the ROSFuse C library: binds a rosfuse_t to a Stream (Serial,
 * Serial1, SerialUSB, ...). Thesis 4.1.11: each message is declared with its channel, name, and the
 * number and types of its members; the read routine needs only the handler, so it may run in
 * serialEvent() or a timer interrupt.
 *
 *   #include <ROSFuse.h>
 *   static const uint8_t RELAY_TYPES[] = {2, 2, 2};
 *   ROSFuse bridge(Serial);
 *   ROSFuseMessage relays("relays", 3, RELAY_TYPES);
 *   void setup() { Serial.begin(115200); bridge.addControl(relays); }
 *   void loop()  { bridge.read(); digitalWrite(5, relays.getInt(0)); }
 */
#ifndef ROSFUSE_ARDUINO_H
#define ROSFUSE_ARDUINO_H

#include <Arduino.h>

#include "rosfuse.h"

class ROSFuseMessage {
 public:
  ROSFuseMessage(const char *name, uint8_t number_members, const uint8_t *data_types) {
    ok_ = rosfuse_message_init(&msg_, name, number_members, data_types) == 0;
  }
  bool ok() const { return ok_; }
  bool setFloat(uint8_t member, float v) { return rosfuse_set_float(&msg_, member, v) == 0; }
  bool setInt(uint8_t member, int32_t v) { return rosfuse_set_int(&msg_, member, v) == 0; }
  bool setString(uint8_t member, const char *v) { return rosfuse_set_string(&msg_, member, v) == 0; }
  float getFloat(uint8_t member) const { return rosfuse_get_float(&msg_, member); }
  int32_t getInt(uint8_t member) const { return rosfuse_get_int(&msg_, member); }
  const char *getString(uint8_t member) const { return rosfuse_get_string(&msg_, member); }
  /* Consistent copy for the main loop while an interrupt may be receiving; true if new. */
  bool snapshot(rosfuse_message_t &out) { return rosfuse_snapshot(&msg_, &out) == 1; }
  bool updated() const { return msg_.updated != 0; }
  rosfuse_message_t &raw() { return msg_; }

 private:
  rosfuse_message_t msg_;
  bool ok_;
};

class ROSFuse {
 public:
  explicit ROSFuse(Stream &port) : port_(port) {
    rosfuse_init(&ctx_, available_, read_, write_, &port_);
  }
  bool addControl(ROSFuseMessage &m) { return m.ok() && rosfuse_add_control(&ctx_, &m.raw()) == 0; }
  bool addPeripheral(ROSFuseMessage &m) {
    return m.ok() && rosfuse_add_peripheral(&ctx_, &m.raw()) == 0;
  }
  /* Alg. 4.6, receive half: parse what the port holds (bounded); returns packets completed. */
  int read() { return rosfuse_read(&ctx_); }
  /* Alg. 4.6, transmit half: write every peripheral; returns bytes written. */
  size_t publish() { return rosfuse_write_peripherals(&ctx_); }
  size_t write(ROSFuseMessage &m) { return rosfuse_write_message(&ctx_, &m.raw()); }
  uint32_t packets() const { return ctx_.packets; }
  uint32_t malformed() const { return ctx_.malformed; }
  rosfuse_t &context() { return ctx_; }

 private:
  static int available_(void *u) { return static_cast<Stream *>(u)->available(); }
  static int read_(void *u) { return static_cast<Stream *>(u)->read(); }
  static size_t write_(void *u, const uint8_t *d, size_t n) {
    return static_cast<Stream *>(u)->write(d, n);
  }
  Stream &port_;
  rosfuse_t ctx_;
};

#endif /* ROSFUSE_ARDUINO_H */
