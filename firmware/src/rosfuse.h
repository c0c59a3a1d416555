/*
 * ROSFuse MCU library: parser and writer of the ROSFuse packet protocol (thesis 4.1.8-4.1.11,
 * Algorithm 4.6). The protocol is specified in docs/rosfuse.md; the Python reference implementation
 * is vaplan.rosfuse.protocol and this library accepts exactly the same packets (up to the MCU
 * storage limits below, which are compile-time options).
 *
 *   - no dynamic allocation: every buffer lives in a rosfuse_t or rosfuse_message_t the caller owns;
 *   - bounded buffers: a packet longer than ROSFUSE_MAX_PACKET bytes is dropped and counted;
 *   - interrupt safety: rosfuse_feed() / rosfuse_read() do a bounded amount of work, never block,
 *     never allocate and publish a received control into its message under a sequence lock, so the
 *     main loop reads a consistent copy with rosfuse_snapshot();
 *   - Arduino/Teensy: plain C99 with function-pointer ports; ROSFuse.h wraps it around a Stream.
 */
#ifndef ROSFUSE_H
#define ROSFUSE_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Protocol constants (docs/rosfuse.md). Changing them leaves the protocol; the storage limits
 * further down may be lowered for small MCUs. */
#define ROSFUSE_MAX_PACKET 256 /* bytes from '&' to '\n' inclusive */
#define ROSFUSE_MAX_MEMBERS 32 /* fields after the label */
#define ROSFUSE_MAX_NAME 31    /* characters of a label */

/* Storage limits of this library (an MCU choice, not part of the protocol). */
#ifndef ROSFUSE_STRING_SLOTS
#define ROSFUSE_STRING_SLOTS 8 /* member positions 0 .. SLOTS-1 can hold a string */
#endif
#if ROSFUSE_STRING_SLOTS < 1 || ROSFUSE_STRING_SLOTS > ROSFUSE_MAX_MEMBERS
#error "ROSFUSE_STRING_SLOTS must be 1 .. ROSFUSE_MAX_MEMBERS"
#endif
#ifndef ROSFUSE_STRING_CAP
#define ROSFUSE_STRING_CAP 64 /* bytes per string member, NUL included */
#endif
#ifndef ROSFUSE_MAX_CONTROLS
#define ROSFUSE_MAX_CONTROLS 8
#endif
#ifndef ROSFUSE_MAX_PERIPHERALS
#define ROSFUSE_MAX_PERIPHERALS 8
#endif
#ifndef ROSFUSE_READ_BUDGET
#define ROSFUSE_READ_BUDGET 64 /* most bytes one rosfuse_read() call consumes */
#endif

/* Type codes of Fig. 4.13 (0 and 2 by its example; 1 = string is inferred from Fig. 4.12's order). */
enum { ROSFUSE_FLOAT = 0, ROSFUSE_STRING = 1, ROSFUSE_INT = 2 };

/* Results of rosfuse_feed(). */
typedef enum {
  ROSFUSE_NONE = 0,      /* byte consumed, nothing completed */
  ROSFUSE_PACKET = 1,    /* a valid packet was stored into its message */
  ROSFUSE_MALFORMED = 2  /* a packet was dropped; see rosfuse_t.last_error */
} rosfuse_event_t;

/* Why a packet was dropped (same codes as the Python reasons). */
typedef enum {
  ROSFUSE_OK = 0,
  ROSFUSE_E_OVERLONG,
  ROSFUSE_E_TRUNCATED,
  ROSFUSE_E_UTF8,
  ROSFUSE_E_CONTROL_CHAR,
  ROSFUSE_E_UNKNOWN_LABEL,
  ROSFUSE_E_FIELD_COUNT,
  ROSFUSE_E_BAD_FLOAT,
  ROSFUSE_E_BAD_INT,
  ROSFUSE_E_INT_RANGE,
  ROSFUSE_E_BAD_ESCAPE,
  ROSFUSE_E_STRING_CAP /* an MCU storage limit, not a protocol error */
} rosfuse_error_t;

/* The Control / Peripheral message of Fig. 4.12 (thesis 4.1.10): member i sits at index i of the
 * array its data_types[i] selects ("if the 4th member of a packet is an integer, then it will be
 * stored in the 4th element of the integer member array"); the other arrays hold 0 / "" at index
 * i. string_members has ROSFUSE_STRING_SLOTS entries, so a string member must sit at a position
 * below it (rosfuse_message_init() refuses others): the default keeps the string storage at 8 x 64
 * bytes, ROSFUSE_STRING_SLOTS=ROSFUSE_MAX_MEMBERS allows a string anywhere. */
typedef struct rosfuse_message {
  const char *name;
  uint8_t number_members;
  uint8_t data_types[ROSFUSE_MAX_MEMBERS];
  float float_members[ROSFUSE_MAX_MEMBERS];
  char string_members[ROSFUSE_STRING_SLOTS][ROSFUSE_STRING_CAP];
  int32_t int_members[ROSFUSE_MAX_MEMBERS];
  volatile uint32_t seq;     /* odd while the reader is writing; +2 per received packet */
  volatile uint8_t updated;  /* set on receipt; cleared by rosfuse_snapshot() */
} rosfuse_message_t;

/* Port callbacks: available() returns how many bytes can be read without blocking, read() returns
 * the next byte (0-255) or -1, write() sends n bytes. user is passed back untouched. */
typedef int (*rosfuse_available_fn)(void *user);
typedef int (*rosfuse_read_fn)(void *user);
typedef size_t (*rosfuse_write_fn)(void *user, const uint8_t *data, size_t n);

typedef struct rosfuse {
  rosfuse_message_t *controls[ROSFUSE_MAX_CONTROLS]; /* inbound: parsed from the port */
  uint8_t n_controls;
  rosfuse_message_t *peripherals[ROSFUSE_MAX_PERIPHERALS]; /* outbound: written to the port */
  uint8_t n_peripherals;
  rosfuse_available_fn available;
  rosfuse_read_fn read;
  rosfuse_write_fn write;
  void *user;
  /* receive state */
  uint8_t buf[ROSFUSE_MAX_PACKET];
  uint16_t len;          /* bytes in buf, the '&' included */
  uint8_t in_packet;
  /* scratch for a packet being parsed, committed to the message only when valid */
  float s_floats[ROSFUSE_MAX_MEMBERS];
  int32_t s_ints[ROSFUSE_MAX_MEMBERS];
  char s_strings[ROSFUSE_STRING_SLOTS][ROSFUSE_STRING_CAP];
  uint8_t tx[ROSFUSE_MAX_PACKET];
  /* counters */
  uint32_t packets, malformed, skipped_bytes;
  rosfuse_error_t last_error;
  rosfuse_message_t *last_message; /* the message the last valid packet went to */
} rosfuse_t;

/* Set up a context. Any callback may be NULL (rosfuse_feed() needs none). */
void rosfuse_init(rosfuse_t *ctx, rosfuse_available_fn available, rosfuse_read_fn read,
                  rosfuse_write_fn write, void *user);

/* Declare a message: name (kept by pointer; must outlive msg), member count and type codes; every
 * member starts at 0 / "". Returns 0, or -1 if the name, count or types are invalid or a string
 * member sits at a position >= ROSFUSE_STRING_SLOTS. */
int rosfuse_message_init(rosfuse_message_t *msg, const char *name, uint8_t number_members,
                         const uint8_t *data_types);

/* Register an initialised message as a control (parsed when received) or a peripheral (written by
 * rosfuse_write_peripherals()). Returns 0, or -1 when the list is full or the name is taken. */
int rosfuse_add_control(rosfuse_t *ctx, rosfuse_message_t *msg);
int rosfuse_add_peripheral(rosfuse_t *ctx, rosfuse_message_t *msg);

/* Consume one received byte (Alg. 4.6 framing and parsing). Interrupt safe, O(ROSFUSE_MAX_PACKET). */
rosfuse_event_t rosfuse_feed(rosfuse_t *ctx, uint8_t byte);

/* Read up to ROSFUSE_READ_BUDGET available bytes from the port and feed them. Needs only the
 * context, so it can run in a serial interrupt or serialEvent(). Returns packets completed. */
int rosfuse_read(rosfuse_t *ctx);

/* Drop a half-received packet (e.g. after the link was lost); counts as malformed if one was open. */
void rosfuse_reset(rosfuse_t *ctx);

/* Setters and getters by member index (packet position), the same as msg->int_members[member] and
 * so on, with checks. Setters return -1 on a type mismatch; getters then return 0 / "". */
int rosfuse_set_float(rosfuse_message_t *msg, uint8_t member, float value);
int rosfuse_set_int(rosfuse_message_t *msg, uint8_t member, int32_t value);
int rosfuse_set_string(rosfuse_message_t *msg, uint8_t member, const char *value);
float rosfuse_get_float(const rosfuse_message_t *msg, uint8_t member);
int32_t rosfuse_get_int(const rosfuse_message_t *msg, uint8_t member);
const char *rosfuse_get_string(const rosfuse_message_t *msg, uint8_t member);

/* Copy a message consistently even while an interrupt may be writing it; clears msg->updated.
 * Returns 1 if the copy holds a packet not seen by a previous snapshot, else 0 (a packet that
 * arrives during the call may be reported by this call and the next). */
int rosfuse_snapshot(rosfuse_message_t *msg, rosfuse_message_t *out);

/* Format msg as a packet into out (cap bytes). Returns the length, or 0 if it does not fit in
 * min(cap, ROSFUSE_MAX_PACKET) or a float is not finite. */
size_t rosfuse_format(const rosfuse_message_t *msg, uint8_t *out, size_t cap);

/* Format and write one message / every peripheral (Alg. 4.6, transmit half). Return bytes written,
 * 0 on a format error or with no write callback. */
size_t rosfuse_write_message(rosfuse_t *ctx, const rosfuse_message_t *msg);
size_t rosfuse_write_peripherals(rosfuse_t *ctx);

/* Text of an error code, e.g. "overlong". */
const char *rosfuse_error_name(rosfuse_error_t err);

#ifdef __cplusplus
}
#endif
#endif /* ROSFUSE_H */
