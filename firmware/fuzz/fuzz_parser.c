/* libFuzzer harness of the ROSFuse C parser: `make -C firmware fuzz`.
 * Feeds arbitrary bytes and checks, besides what ASan/UBSan catch, that
 *   - the receive buffer never passes ROSFUSE_MAX_PACKET and the counters add up;
 *   - every accepted packet re-formats to a packet that parses back to the same members, both held
 *     in the Fig. 4.12 layout (member k at index k of its type's array, 0 / "" in the others). */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "rosfuse.h"

static const uint8_t relay_types[] = {2, 2, 2};
static const uint8_t mixed_types[] = {0, 1, 2, 1};
static const uint8_t block_types[] = {2, 2, 2, 2, 2, 2, 2, 0, 0, 0, 0, 0, 0, 2};

static void declare(rosfuse_t *ctx, rosfuse_message_t *m) {
  rosfuse_init(ctx, 0, 0, 0, 0);
  rosfuse_message_init(&m[0], "relays", 3, relay_types);
  rosfuse_message_init(&m[1], "mixed", 4, mixed_types);
  rosfuse_message_init(&m[2], "block_1", 14, block_types);
  rosfuse_add_control(ctx, &m[0]);
  rosfuse_add_control(ctx, &m[1]);
  rosfuse_add_control(ctx, &m[2]);
}

/* The same members, and the Fig. 4.12 layout in both: member k at index k of its type's array,
 * 0 / "" at index k of the others. */
static void same_members(const rosfuse_message_t *a, const rosfuse_message_t *b) {
  uint8_t k;
  if (strcmp(a->name, b->name) != 0 || a->number_members != b->number_members) abort();
  for (k = 0; k < a->number_members; k++) {
    uint8_t t = a->data_types[k];
    float x = a->float_members[k], y = b->float_members[k];
    float d = x > y ? x - y : y - x, ax = x < 0 ? -x : x;
    if (a->int_members[k] != b->int_members[k] || d > 1e-6f * ax + 1e-30f) abort();
    if (t != ROSFUSE_INT && (a->int_members[k] != 0 || b->int_members[k] != 0)) abort();
    if (t != ROSFUSE_FLOAT && (x != 0.0f || y != 0.0f)) abort();
    if (k < ROSFUSE_STRING_SLOTS) {
      if (strcmp(a->string_members[k], b->string_members[k]) != 0) abort();
      if (t != ROSFUSE_STRING && a->string_members[k][0] != '\0') abort();
    }
  }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  static rosfuse_t ctx, echo;
  static rosfuse_message_t msgs[3], echo_msgs[3];
  static uint8_t out[ROSFUSE_MAX_PACKET];
  uint32_t packets = 0, malformed = 0;
  size_t i;
  declare(&ctx, msgs);
  declare(&echo, echo_msgs);
  for (i = 0; i < size; i++) {
    rosfuse_event_t ev = rosfuse_feed(&ctx, data[i]);
    if (ctx.len >= ROSFUSE_MAX_PACKET) abort();
    if (ev == ROSFUSE_PACKET) {
      size_t n, j;
      rosfuse_event_t back = ROSFUSE_NONE;
      packets++;
      n = rosfuse_format(ctx.last_message, out, sizeof out);
      /* re-formatting may lengthen a packet (escapes, float digits) past the limit; else it must
       * parse back */
      if (n) {
        for (j = 0; j < n; j++) back = rosfuse_feed(&echo, out[j]);
        if (back != ROSFUSE_PACKET) abort();
        same_members(ctx.last_message, echo.last_message);
      }
    } else if (ev == ROSFUSE_MALFORMED) {
      malformed++;
      if (ctx.last_error == ROSFUSE_OK) abort();
    }
  }
  if (ctx.packets != packets || ctx.malformed != malformed) abort();
  return 0;
}
