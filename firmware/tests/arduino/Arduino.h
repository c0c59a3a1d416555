/* Minimal stand-in for the Arduino core, enough to compile ROSFuse.h on the host. */
#ifndef ARDUINO_STUB_H
#define ARDUINO_STUB_H
#include <stddef.h>
#include <stdint.h>

class Stream {
 public:
  virtual ~Stream() {}
  virtual int available() = 0;
  virtual int read() = 0;
  virtual size_t write(const uint8_t *buffer, size_t size) = 0;
};
#endif
