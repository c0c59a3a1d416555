// ROSFuse example (thesis 4.1.13): one sensor block of 14 readings and a 3-relay control, over USB
// serial. Host side: `vaplan rosfuse echo robot.cfg` with the Fig. 4.13 configuration file.
#include <ROSFuse.h>

static const uint8_t RELAY_TYPES[] = {2, 2, 2};
static const uint8_t BLOCK_TYPES[] = {2, 2, 2, 2, 2, 2, 2, 0, 0, 0, 0, 0, 0, 2};
static const uint8_t RELAY_PINS[] = {5, 6, 7};

ROSFuse bridge(Serial);
ROSFuseMessage relays("relays", 3, RELAY_TYPES);
ROSFuseMessage block1("block_1", 14, BLOCK_TYPES);

void setup() {
  Serial.begin(115200);
  for (uint8_t i = 0; i < 3; i++) pinMode(RELAY_PINS[i], OUTPUT);
  bridge.addControl(relays);
  bridge.addPeripheral(block1);
}

void serialEvent() { bridge.read(); }  // bounded work: safe here or in a timer interrupt

void loop() {
  rosfuse_message_t now;
  if (relays.snapshot(now))
    for (uint8_t i = 0; i < 3; i++) digitalWrite(RELAY_PINS[i], rosfuse_get_int(&now, i) ? HIGH : LOW);
  block1.setInt(0, digitalRead(2));          // bumper contacts
  block1.setInt(1, digitalRead(3));
  block1.setInt(2, analogRead(A0));          // ultrasonic ranges (raw)
  block1.setInt(3, analogRead(A1));
  block1.setInt(4, analogRead(A2));
  block1.setInt(5, analogRead(A3));          // IR cliff sensors
  block1.setInt(6, analogRead(A4));
  for (uint8_t k = 7; k < 13; k++) block1.setFloat(k, 0.0f);  // IMU roll..accz: fill from your IMU
  block1.setInt(13, 25);                     // temperature
  bridge.publish();
  delay(10);                                 // 100 Hz
}
