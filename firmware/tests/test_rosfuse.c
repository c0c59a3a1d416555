/* Host unit tests of the ROSFuse MCU library: `make -C firmware test`. */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rosfuse.h"

static int passed, failed;

#define CHECK(cond)                                                          \
  do {                                                                       \
    if (cond) {                                                              \
      passed++;                                                              \
    } else {                                                                 \
      failed++;                                                              \
      fprintf(stderr, "%s:%d: %s: CHECK(%s) failed\n", __FILE__, __LINE__, __func__, #cond); \
    }                                                                        \
  } while (0)

static rosfuse_t ctx;
static rosfuse_message_t relays, mixed, block;
static const uint8_t relay_types[] = {2, 2, 2};
static const uint8_t mixed_types[] = {0, 1, 2, 1};
static const uint8_t block_types[] = {2, 2, 2, 2, 2, 2, 2, 0, 0, 0, 0, 0, 0, 2};

static void setup(void) {
  rosfuse_init(&ctx, 0, 0, 0, 0);
  rosfuse_message_init(&relays, "relays", 3, relay_types);
  rosfuse_message_init(&mixed, "mixed", 4, mixed_types);
  rosfuse_message_init(&block, "block_1", 14, block_types);
  rosfuse_add_control(&ctx, &relays);
  rosfuse_add_control(&ctx, &mixed);
  rosfuse_add_control(&ctx, &block);
}

/* Feed bytes; return the last non-NONE event (or NONE). */
static rosfuse_event_t feed_n(const char *s, size_t n) {
  rosfuse_event_t last = ROSFUSE_NONE;
  size_t i;
  for (i = 0; i < n; i++) {
    rosfuse_event_t e = rosfuse_feed(&ctx, (uint8_t)s[i]);
    if (e != ROSFUSE_NONE) last = e;
  }
  return last;
}

static rosfuse_event_t feed(const char *s) { return feed_n(s, strlen(s)); }

static void expect_bad(const char *packet, rosfuse_error_t err) {
  uint32_t before = ctx.malformed;
  rosfuse_event_t e = feed(packet);
  CHECK(e == ROSFUSE_MALFORMED);
  CHECK(ctx.malformed == before + 1);
  CHECK(ctx.last_error == err);
  if (ctx.last_error != err)
    fprintf(stderr, "  packet %s: got %s, want %s\n", packet, rosfuse_error_name(ctx.last_error),
            rosfuse_error_name(err));
}

static void test_message_init(void) {
  rosfuse_message_t m;
  uint8_t bad_types[] = {0, 3};
  uint8_t late_string[ROSFUSE_MAX_MEMBERS];
  uint8_t k;
  memset(late_string, 2, sizeof late_string);
  CHECK(rosfuse_message_init(&m, "ok_1", 2, bad_types) == -1);
  CHECK(rosfuse_message_init(&m, "1bad", 3, relay_types) == -1);
  CHECK(rosfuse_message_init(&m, "bad-name", 3, relay_types) == -1);
  CHECK(rosfuse_message_init(&m, "", 3, relay_types) == -1);
  CHECK(rosfuse_message_init(&m, "abcdefghijabcdefghijabcdefghijab", 3, relay_types) == -1);
  CHECK(rosfuse_message_init(&m, "abcdefghijabcdefghijabcdefghija", 3, relay_types) == 0);
  CHECK(rosfuse_message_init(&m, "zero", 0, relay_types) == -1);
  /* a string member must sit below ROSFUSE_STRING_SLOTS (its index in string_members) */
  late_string[ROSFUSE_STRING_SLOTS - 1] = 1;
  CHECK(rosfuse_message_init(&m, "late", ROSFUSE_MAX_MEMBERS, late_string) == 0);
  if (ROSFUSE_STRING_SLOTS < ROSFUSE_MAX_MEMBERS) {
    late_string[ROSFUSE_STRING_SLOTS] = 1;
    CHECK(rosfuse_message_init(&m, "late", ROSFUSE_MAX_MEMBERS, late_string) == -1);
  }
  CHECK(rosfuse_message_init(&m, "mixed", 4, mixed_types) == 0);
  for (k = 0; k < ROSFUSE_MAX_MEMBERS; k++) /* every member starts at 0 / "" */
    CHECK(m.float_members[k] == 0.0f && m.int_members[k] == 0 &&
          (k >= ROSFUSE_STRING_SLOTS || m.string_members[k][0] == '\0'));
}

/* Fig. 4.12 (thesis 4.1.10): "if the 4th member of a packet is an integer, then it will be stored in
 * the 4th element of the integer member array"; the other arrays hold 0 / "" there. */
static void test_thesis_layout(void) {
  static const uint8_t types[] = {0, 1, 0, 2, 1};
  static rosfuse_message_t p;
  uint8_t k;
  setup();
  CHECK(rosfuse_message_init(&p, "p", 5, types) == 0);
  CHECK(rosfuse_add_control(&ctx, &p) == 0);
  CHECK(feed("&p,1.5,a,2.5,42,b\n") == ROSFUSE_PACKET && ctx.last_message == &p);
  CHECK(p.int_members[3] == 42);
  CHECK(p.float_members[0] == 1.5f && p.float_members[2] == 2.5f);
  CHECK(strcmp(p.string_members[1], "a") == 0 && strcmp(p.string_members[4], "b") == 0);
  for (k = 0; k < 5; k++) {
    CHECK((types[k] == ROSFUSE_INT) == (p.int_members[k] != 0));
    CHECK((types[k] == ROSFUSE_FLOAT) == (p.float_members[k] != 0.0f));
    CHECK((types[k] == ROSFUSE_STRING) == (p.string_members[k][0] != '\0'));
  }
  /* a second packet overwrites every position, the other arrays' zeros included */
  CHECK(feed("&p,0,,-0.0,7,\n") == ROSFUSE_PACKET);
  CHECK(p.int_members[3] == 7 && p.float_members[0] == 0.0f && p.string_members[1][0] == '\0');
  CHECK(p.int_members[0] == 0 && p.float_members[3] == 0.0f && p.string_members[3][0] == '\0');
  /* the block of Fig. 4.13: ints at 0-6 and 13, floats at 7-12, each array 14 long */
  CHECK(feed("&block_1,1,0,120,33,40,512,600,0.5,-1.25,90,0.01,0.02,9.81,25\n") == ROSFUSE_PACKET);
  CHECK(block.int_members[2] == 120 && block.int_members[13] == 25 && block.int_members[7] == 0);
  CHECK(block.float_members[7] == 0.5f && block.float_members[9] == 90.0f && block.float_members[13] == 0.0f);
  CHECK(block.float_members[0] == 0.0f && block.int_members[12] == 0);
}

static void test_registry(void) {
  rosfuse_message_t extra[ROSFUSE_MAX_CONTROLS];
  static char names[ROSFUSE_MAX_CONTROLS][16];
  int i, added = 0;
  setup();
  CHECK(rosfuse_add_control(&ctx, &relays) == -1);    /* name taken */
  CHECK(rosfuse_add_peripheral(&ctx, &relays) == -1); /* shared namespace */
  for (i = 0; i < ROSFUSE_MAX_CONTROLS; i++) {
    snprintf(names[i], sizeof names[i], "x%u", (unsigned)i & 0xffu);
    rosfuse_message_init(&extra[i], names[i], 3, relay_types);
    if (rosfuse_add_control(&ctx, &extra[i]) == 0) added++;
  }
  CHECK(added == ROSFUSE_MAX_CONTROLS - 3);
  CHECK(ctx.n_controls == ROSFUSE_MAX_CONTROLS);
}

static void test_valid_packets(void) {
  setup();
  CHECK(feed("&relays,1,0,-7\n") == ROSFUSE_PACKET);
  CHECK(rosfuse_get_int(&relays, 0) == 1 && rosfuse_get_int(&relays, 1) == 0);
  CHECK(rosfuse_get_int(&relays, 2) == -7);
  CHECK(ctx.last_message == &relays);
  CHECK(feed("&relays,+5,2147483647,-2147483648\r\n") == ROSFUSE_PACKET);
  CHECK(rosfuse_get_int(&relays, 0) == 5);
  CHECK(rosfuse_get_int(&relays, 1) == 2147483647);
  CHECK(rosfuse_get_int(&relays, 2) == (int32_t)(-2147483647 - 1));
  CHECK(feed("&mixed,-1.5e2,a\\cb\\ac\\\\d\\n\\r\\t,42,\n") == ROSFUSE_PACKET);
  CHECK(rosfuse_get_float(&mixed, 0) == -150.0f);
  CHECK(strcmp(rosfuse_get_string(&mixed, 1), "a,b&c\\d\n\r\t") == 0);
  CHECK(rosfuse_get_int(&mixed, 2) == 42);
  CHECK(strcmp(rosfuse_get_string(&mixed, 3), "") == 0);
  CHECK(feed("&mixed,.5,\xc3\xa9t\xc3\xa9,0,\xf0\x9f\xa4\x96\n") == ROSFUSE_PACKET);
  CHECK(rosfuse_get_float(&mixed, 0) == 0.5f);
  CHECK(strcmp(rosfuse_get_string(&mixed, 1), "\xc3\xa9t\xc3\xa9") == 0);
  CHECK(feed("&mixed,7.,x,0,y\n") == ROSFUSE_PACKET && rosfuse_get_float(&mixed, 0) == 7.0f);
  CHECK(feed("&block_1,1,0,120,33,40,512,600,0.5,-1.25,90,0.01,0.02,9.81,25\n") == ROSFUSE_PACKET);
  CHECK(rosfuse_get_int(&block, 2) == 120 && rosfuse_get_int(&block, 13) == 25);
  CHECK(fabsf(rosfuse_get_float(&block, 12) - 9.81f) < 1e-6f);
  CHECK(rosfuse_get_float(&block, 0) == 0.0f); /* wrong type: default */
  CHECK(ctx.packets == 6 && ctx.malformed == 0);
}

static void test_framing(void) {
  setup();
  CHECK(feed("noise\n\r,,xx") == ROSFUSE_NONE);
  CHECK(ctx.skipped_bytes == 11);
  CHECK(feed("&relays,1,1,1\n") == ROSFUSE_PACKET);
  /* a raw '&' cuts the packet before it short */
  CHECK(rosfuse_feed(&ctx, '&') == ROSFUSE_NONE);
  feed("relays,1");
  CHECK(rosfuse_feed(&ctx, '&') == ROSFUSE_MALFORMED && ctx.last_error == ROSFUSE_E_TRUNCATED);
  CHECK(feed("relays,2,2,2\n") == ROSFUSE_PACKET && rosfuse_get_int(&relays, 0) == 2);
  /* reset drops an open packet */
  feed("&relays,3");
  rosfuse_reset(&ctx);
  CHECK(ctx.last_error == ROSFUSE_E_TRUNCATED && ctx.malformed == 2);
  CHECK(feed(",3,3\n") == ROSFUSE_NONE && rosfuse_get_int(&relays, 0) == 2);
}

static void test_length_limit(void) {
  char pkt[400];
  size_t head, n;
  setup();
  /* &mixed,1,<pad>,2,x\n with total length exactly ROSFUSE_MAX_PACKET: accepted iff the string
   * storage allows, so use a 3-string layout of short strings plus a long float instead */
  strcpy(pkt, "&relays,1,2,");
  head = strlen(pkt);
  n = ROSFUSE_MAX_PACKET - head - 1; /* digits of the last int incl. leading zeros */
  memset(pkt + head, '0', n - 1);
  pkt[head + n - 1] = '7';
  pkt[head + n] = '\n';
  pkt[head + n + 1] = '\0';
  CHECK(strlen(pkt) == ROSFUSE_MAX_PACKET);
  CHECK(feed(pkt) == ROSFUSE_PACKET && rosfuse_get_int(&relays, 2) == 7);
  /* the same with \r\n is one byte too long */
  pkt[head + n] = '\r';
  pkt[head + n + 1] = '\n';
  pkt[head + n + 2] = '\0';
  expect_bad(pkt, ROSFUSE_E_OVERLONG);
  /* after an overlong packet the rest is skipped until the next '&' */
  memset(pkt, 'x', 300);
  pkt[0] = '&';
  pkt[300] = '\n';
  pkt[301] = '\0';
  expect_bad(pkt, ROSFUSE_E_OVERLONG);
  CHECK(ctx.in_packet == 0);
  CHECK(feed("&relays,9,9,9\n") == ROSFUSE_PACKET && rosfuse_get_int(&relays, 0) == 9);
  CHECK(ctx.len == 0);
}

static void test_malformed(void) {
  setup();
  feed("&relays,4,4,4\n");
  expect_bad("&nobody,1,2,3\n", ROSFUSE_E_UNKNOWN_LABEL);
  expect_bad("&Relays,1,2,3\n", ROSFUSE_E_UNKNOWN_LABEL);
  expect_bad("&relays\n", ROSFUSE_E_FIELD_COUNT);
  expect_bad("&relays,1,2\n", ROSFUSE_E_FIELD_COUNT);
  expect_bad("&relays,1,2,3,4\n", ROSFUSE_E_FIELD_COUNT);
  expect_bad("&relays,1,2,3,\n", ROSFUSE_E_FIELD_COUNT);
  expect_bad("&relays,1,2,x\n", ROSFUSE_E_BAD_INT);
  expect_bad("&relays,1,2,1.0\n", ROSFUSE_E_BAD_INT);
  expect_bad("&relays,1,,3\n", ROSFUSE_E_BAD_INT);
  expect_bad("&relays,1,-,3\n", ROSFUSE_E_BAD_INT);
  expect_bad("&relays,1, 2,3\n", ROSFUSE_E_BAD_INT);
  expect_bad("&relays,1,2147483648,3\n", ROSFUSE_E_INT_RANGE);
  expect_bad("&relays,1,-2147483649,3\n", ROSFUSE_E_INT_RANGE);
  expect_bad("&relays,1,99999999999999999999,3\n", ROSFUSE_E_INT_RANGE);
  expect_bad("&mixed,1e,a,1,b\n", ROSFUSE_E_BAD_FLOAT);
  expect_bad("&mixed,.,a,1,b\n", ROSFUSE_E_BAD_FLOAT);
  expect_bad("&mixed,nan,a,1,b\n", ROSFUSE_E_BAD_FLOAT);
  expect_bad("&mixed,inf,a,1,b\n", ROSFUSE_E_BAD_FLOAT);
  expect_bad("&mixed,1e39,a,1,b\n", ROSFUSE_E_BAD_FLOAT);
  expect_bad("&mixed,0x10,a,1,b\n", ROSFUSE_E_BAD_FLOAT);
  expect_bad("&mixed,,a,1,b\n", ROSFUSE_E_BAD_FLOAT);
  expect_bad("&mixed,1,a\\x,1,b\n", ROSFUSE_E_BAD_ESCAPE);
  expect_bad("&mixed,1,a,1,b\\\n", ROSFUSE_E_BAD_ESCAPE);
  expect_bad("&mixed,1,\xff,1,b\n", ROSFUSE_E_UTF8);
  expect_bad("&mixed,1,\xc0\x80,1,b\n", ROSFUSE_E_UTF8);
  expect_bad("&mixed,1,\xed\xa0\x80,1,b\n", ROSFUSE_E_UTF8);
  expect_bad("&mixed,1,\xf4\x90\x80\x80,1,b\n", ROSFUSE_E_UTF8);
  expect_bad("&mixed,1,\xc3,1,b\n", ROSFUSE_E_UTF8);
  expect_bad("&mixed,1,a\tb,1,b\n", ROSFUSE_E_CONTROL_CHAR);
  expect_bad("&mixed,1,a\rb,1,b\n", ROSFUSE_E_CONTROL_CHAR);
  expect_bad("&relays,1,2,3\r\r\n", ROSFUSE_E_CONTROL_CHAR);
  {
    const char nul[] = "&relays,1,\0002,3\n";
    uint32_t before = ctx.malformed;
    feed_n(nul, sizeof nul - 1);
    CHECK(ctx.malformed == before + 1 && ctx.last_error == ROSFUSE_E_CONTROL_CHAR);
  }
  {
    char longstr[ROSFUSE_STRING_CAP + 32];
    memset(longstr, 0, sizeof longstr);
    strcpy(longstr, "&mixed,1,");
    memset(longstr + strlen(longstr), 'y', ROSFUSE_STRING_CAP);
    strcat(longstr, ",1,b\n");
    expect_bad(longstr, ROSFUSE_E_STRING_CAP);
  }
  /* nothing above touched the stored values */
  CHECK(rosfuse_get_int(&relays, 0) == 4 && rosfuse_get_int(&relays, 2) == 4);
  CHECK(ctx.packets == 1);
  CHECK(strcmp(rosfuse_error_name(ROSFUSE_E_BAD_ESCAPE), "bad-escape") == 0);
}

static void test_format_roundtrip(void) {
  uint8_t out[ROSFUSE_MAX_PACKET];
  size_t n;
  rosfuse_message_t src;
  static const float values[] = {0.0f, -1.5f, 1e-7f, 3.4e38f, 123456.789f, -0.000123f, 1e9f, 42.0f};
  size_t i;
  setup();
  CHECK(rosfuse_message_init(&src, "mixed", 4, mixed_types) == 0);
  CHECK(rosfuse_set_string(&src, 1, "a,b&c\\d\n") == 0);
  CHECK(rosfuse_set_int(&src, 2, -2147483647 - 1) == 0);
  CHECK(rosfuse_set_string(&src, 3, "") == 0);
  CHECK(rosfuse_set_int(&src, 1, 5) == -1);
  CHECK(rosfuse_set_float(&src, 2, 1.0f) == -1);
  CHECK(rosfuse_set_string(&src, 0, "x") == -1);
  CHECK(rosfuse_set_int(&src, 9, 5) == -1);
  for (i = 0; i < sizeof values / sizeof values[0]; i++) {
    float got;
    CHECK(rosfuse_set_float(&src, 0, values[i]) == 0);
    n = rosfuse_format(&src, out, sizeof out);
    CHECK(n > 0 && out[0] == '&' && out[n - 1] == '\n');
    CHECK(feed_n((const char *)out, n) == ROSFUSE_PACKET);
    got = rosfuse_get_float(&mixed, 0);
    CHECK(fabsf(got - values[i]) <= 1e-6f * fabsf(values[i]) + 1e-12f);
    if (!(fabsf(got - values[i]) <= 1e-6f * fabsf(values[i]) + 1e-12f))
      fprintf(stderr, "  %.9g -> %.*s -> %.9g\n", (double)values[i], (int)n, out, (double)got);
    CHECK(strcmp(rosfuse_get_string(&mixed, 1), "a,b&c\\d\n") == 0);
    CHECK(rosfuse_get_int(&mixed, 2) == (int32_t)(-2147483647 - 1));
  }
  n = rosfuse_format(&src, out, sizeof out);
  CHECK(memchr(out + 1, '&', n - 1) == 0); /* escaped text holds no raw separators */
  CHECK(rosfuse_format(&src, out, 10) == 0); /* does not fit */
  rosfuse_set_float(&src, 0, (float)INFINITY);
  CHECK(rosfuse_format(&src, out, sizeof out) == 0);
  rosfuse_set_float(&src, 0, (float)NAN);
  CHECK(rosfuse_format(&src, out, sizeof out) == 0);
  rosfuse_set_float(&src, 0, 2.5f);
  n = rosfuse_format(&src, out, sizeof out);
  CHECK(n == strlen("&mixed,2.5,a\\cb\\ac\\\\d\\n,-2147483648,\n"));
  CHECK(memcmp(out, "&mixed,2.5,a\\cb\\ac\\\\d\\n,-2147483648,\n", n) == 0);
}

/* The library's own decimal conversion against the host's strtod (glibc: correctly rounded) on
 * random float fields: the same accept/reject decision, and the float within one ulp. */
static unsigned long lcg_state = 12345u;
static unsigned lcg(unsigned n) {
  lcg_state = lcg_state * 1103515245u + 12345u;
  return (unsigned)((lcg_state >> 8) % n);
}

static void test_float_conversion(void) {
  char field[96], pkt[160];
  int i, exact = 0, within = 0, cases = 0, accepted = 0, rejected = 0, in_range = 0;
  static const char *const fixed[] = {"0", "-0", "0.0000", "000123.4500", "3.4028234e38",
                                      "3.4028236e38", "-3.4028234663852886e38", "1.17549435e-38",
                                      "1.4e-45", "7e-46", "1e-47", "0.000000000000000000001e-30",
                                      "123456789012345678901234567890", "1e39", ".1e40", "9.99e38",
                                      "100000000000000000000000000000000000000e0", "1e-400", "1e+400"};
  setup();
  for (i = 0; i < 20000; i++) {
    size_t n = 0;
    unsigned k, nint, nfrac;
    if (i < (int)(sizeof fixed / sizeof fixed[0])) {
      strcpy(field, fixed[i]);
    } else {
      if (lcg(3) == 0) field[n++] = lcg(2) ? '-' : '+';
      nint = lcg(4) == 0 ? 0 : lcg(24);
      nfrac = lcg(3) == 0 ? 0 : lcg(24);
      if (nint + nfrac == 0) nint = 1;
      for (k = 0; k < nint; k++) field[n++] = (char)('0' + (k == 0 && lcg(4) ? 1 + lcg(9) : lcg(10)));
      if (nfrac || lcg(2)) field[n++] = '.';
      for (k = 0; k < nfrac; k++) field[n++] = (char)('0' + lcg(10));
      if (lcg(2)) n += (size_t)sprintf(field + n, "%c%d", lcg(2) ? 'e' : 'E', (int)lcg(100) - 60);
      field[n] = '\0';
    }
    {
      double want = strtod(field, 0);
      int ok_want = fabs(want) <= FLT_MAX;
      in_range += ok_want;
      rosfuse_event_t ev;
      snprintf(pkt, sizeof pkt, "&mixed,%s,a,1,b\n", field);
      ev = feed(pkt);
      cases++;
      if (!ok_want) {
        if (ev == ROSFUSE_MALFORMED && ctx.last_error == ROSFUSE_E_BAD_FLOAT) {
          rejected++;
        } else {
          fprintf(stderr, "  %s accepted (strtod %.17g)\n", field, want);
        }
        continue;
      }
      if (ev != ROSFUSE_PACKET) {
        fprintf(stderr, "  %s rejected (strtod %.17g)\n", field, want);
        continue;
      }
      accepted++;
      {
        float got = rosfuse_get_float(&mixed, 0), ref = (float)want;
        if (got == ref && signbit(got) == signbit(ref)) exact++;
        if (got == ref || nextafterf(ref, INFINITY) == got || nextafterf(ref, -INFINITY) == got) {
          within++;
        } else {
          fprintf(stderr, "  %s -> %.9g, strtod %.9g\n", field, (double)got, (double)ref);
        }
      }
    }
  }
  CHECK(in_range > cases / 2 && rejected == cases - in_range); /* same decisions as strtod */
  CHECK(accepted == in_range && within == accepted);
  CHECK(exact >= accepted - accepted / 1000); /* off by one ulp in at most 0.1 % */
  printf("float conversion: %d cases, %d in range, %d exact, %d within one ulp\n", cases, accepted,
         exact, within);
}

/* a byte FIFO playing the serial port */
static uint8_t fifo[1024];
static size_t fifo_head, fifo_tail;
static uint8_t sent[1024];
static size_t sent_n;
static int fifo_available(void *user) {
  (void)user;
  return (int)(fifo_tail - fifo_head);
}
static int fifo_read(void *user) {
  (void)user;
  return fifo_head < fifo_tail ? fifo[fifo_head++] : -1;
}
static size_t sink_write(void *user, const uint8_t *data, size_t n) {
  (void)user;
  if (sent_n + n > sizeof sent) return 0;
  memcpy(sent + sent_n, data, n);
  sent_n += n;
  return n;
}

static void test_port(void) {
  rosfuse_message_t peri, copy;
  static const uint8_t peri_types[] = {2, 0};
  const char *input = "&relays,1,0,1\n&relays,0,1,0\n";
  int total = 0, calls = 0;
  setup();
  ctx.available = fifo_available;
  ctx.read = fifo_read;
  ctx.write = sink_write;
  fifo_head = fifo_tail = 0;
  memcpy(fifo, input, strlen(input));
  fifo_tail = strlen(input);
  memset(fifo + fifo_tail, 'z', 200); /* noise after them */
  fifo_tail += 200;
  while (fifo_head < fifo_tail) {
    size_t before = fifo_head;
    total += rosfuse_read(&ctx);
    CHECK(fifo_head - before <= ROSFUSE_READ_BUDGET);
    calls++;
  }
  CHECK(total == 2 && calls >= (int)((fifo_tail + ROSFUSE_READ_BUDGET - 1) / ROSFUSE_READ_BUDGET));
  CHECK(rosfuse_read(&ctx) == 0);
  CHECK(rosfuse_snapshot(&relays, &copy) == 1);
  CHECK(rosfuse_get_int(&copy, 1) == 1 && (copy.seq & 1u) == 0 && copy.seq == 4);
  CHECK(rosfuse_snapshot(&relays, &copy) == 0);
  rosfuse_message_init(&peri, "status", 2, peri_types);
  CHECK(rosfuse_add_peripheral(&ctx, &peri) == 0);
  rosfuse_set_int(&peri, 0, 3);
  rosfuse_set_float(&peri, 1, 0.25f);
  sent_n = 0;
  CHECK(rosfuse_write_peripherals(&ctx) == strlen("&status,3,0.25\n"));
  CHECK(memcmp(sent, "&status,3,0.25\n", sent_n) == 0);
  CHECK(rosfuse_write_message(&ctx, &relays) == strlen("&relays,0,1,0\n"));
}

int main(void) {
  test_message_init();
  test_thesis_layout();
  test_registry();
  test_valid_packets();
  test_framing();
  test_length_limit();
  test_malformed();
  test_format_roundtrip();
  test_float_conversion();
  test_port();
  printf("firmware: %d passed, %d failed\n", passed, failed);
  return failed ? 1 : 0;
}
