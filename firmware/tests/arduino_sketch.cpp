// A sketch-shaped host program: drives ROSFuse.h through a fake Stream.
#include <cstdio>
#include <cstring>

#include "ROSFuse.h"

class FakeSerial : public Stream {
 public:
  const char *in = "";
  size_t pos = 0;
  char out[512];
  size_t out_n = 0;
  int available() override { return (int)(std::strlen(in) - pos); }
  int read() override { return in[pos] ? (unsigned char)in[pos++] : -1; }
  size_t write(const uint8_t *b, size_t n) override {
    if (out_n + n > sizeof out) return 0;
    std::memcpy(out + out_n, b, n);
    out_n += n;
    return n;
  }
};

static const uint8_t RELAY_TYPES[] = {2, 2, 2};
static const uint8_t BLOCK_TYPES[] = {2, 2, 0, 1};

int main() {
  FakeSerial serial;
  ROSFuse bridge(serial);
  ROSFuseMessage relays("relays", 3, RELAY_TYPES);
  ROSFuseMessage block("block_1", 4, BLOCK_TYPES);
  if (!bridge.addControl(relays) || !bridge.addPeripheral(block)) return 1;
  serial.in = "xx&relays,1,0,1\n";
  while (serial.available()) bridge.read();
  rosfuse_message_t copy;
  if (!relays.snapshot(copy) || rosfuse_get_int(&copy, 2) != 1) return 2;
  block.setInt(0, 1);
  block.setInt(1, 0);
  block.setFloat(2, 0.5f);
  block.setString(3, "ok");
  bridge.publish();
  const char *want = "&block_1,1,0,0.5,ok\n";
  if (serial.out_n != std::strlen(want) || std::memcmp(serial.out, want, serial.out_n) != 0) return 3;
  std::printf("arduino wrapper: ok (%u packet, %u malformed)\n", bridge.packets(), bridge.malformed());
  return 0;
}
