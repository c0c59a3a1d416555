/* ROSFuse MCU library (thesis Algorithm 4.6); see rosfuse.h and docs/rosfuse.md. No malloc.
 * Of the C library it uses only memcpy, memset, strcmp and strlen (no strtod: newlib's allocates). */
#include "rosfuse.h"

#include <float.h>
#include <string.h>

static const char *const error_names[] = {
    "ok",          "overlong",  "truncated", "utf8",      "control-char", "unknown-label",
    "field-count", "bad-float", "bad-int",   "int-range", "bad-escape",   "string-cap"};

const char *rosfuse_error_name(rosfuse_error_t err) {
  if ((unsigned)err >= sizeof(error_names) / sizeof(error_names[0])) return "unknown";
  return error_names[err];
}

void rosfuse_init(rosfuse_t *ctx, rosfuse_available_fn available, rosfuse_read_fn read,
                  rosfuse_write_fn write, void *user) {
  memset(ctx, 0, sizeof(*ctx));
  ctx->available = available;
  ctx->read = read;
  ctx->write = write;
  ctx->user = user;
}

static int valid_name(const char *name) {
  size_t i;
  if (!name) return 0;
  for (i = 0; name[i]; i++) {
    char c = name[i];
    int alpha = (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || c == '_';
    int digit = c >= '0' && c <= '9';
    if (i >= ROSFUSE_MAX_NAME) return 0;
    if (!(alpha || (digit && i > 0))) return 0;
  }
  return i > 0;
}

int rosfuse_message_init(rosfuse_message_t *msg, const char *name, uint8_t number_members,
                         const uint8_t *data_types) {
  uint8_t i;
  if (!msg || !valid_name(name) || !data_types || number_members < 1 ||
      number_members > ROSFUSE_MAX_MEMBERS)
    return -1;
  memset(msg, 0, sizeof(*msg));
  msg->name = name;
  msg->number_members = number_members;
  for (i = 0; i < number_members; i++) {
    uint8_t t = data_types[i];
    if (t > ROSFUSE_INT) return -1;
    if (t == ROSFUSE_STRING && i >= ROSFUSE_STRING_SLOTS) return -1;
    msg->data_types[i] = t;
  }
  return 0;
}

static int name_taken(const rosfuse_t *ctx, const char *name) {
  uint8_t i;
  for (i = 0; i < ctx->n_controls; i++)
    if (strcmp(ctx->controls[i]->name, name) == 0) return 1;
  for (i = 0; i < ctx->n_peripherals; i++)
    if (strcmp(ctx->peripherals[i]->name, name) == 0) return 1;
  return 0;
}

int rosfuse_add_control(rosfuse_t *ctx, rosfuse_message_t *msg) {
  if (!msg || !msg->name || ctx->n_controls >= ROSFUSE_MAX_CONTROLS || name_taken(ctx, msg->name))
    return -1;
  ctx->controls[ctx->n_controls++] = msg;
  return 0;
}

int rosfuse_add_peripheral(rosfuse_t *ctx, rosfuse_message_t *msg) {
  if (!msg || !msg->name || ctx->n_peripherals >= ROSFUSE_MAX_PERIPHERALS ||
      name_taken(ctx, msg->name))
    return -1;
  ctx->peripherals[ctx->n_peripherals++] = msg;
  return 0;
}

/* ---- parsing ---------------------------------------------------------------------------- */

/* Strict UTF-8 (no overlongs, surrogates or code points past U+10FFFF), like Python's decoder. */
static int valid_utf8(const uint8_t *s, size_t n) {
  size_t i = 0;
  while (i < n) {
    uint8_t c = s[i];
    size_t need;
    uint32_t cp;
    if (c < 0x80) {
      i++;
      continue;
    } else if (c >= 0xC2 && c <= 0xDF) {
      need = 1;
      cp = c & 0x1F;
    } else if (c >= 0xE0 && c <= 0xEF) {
      need = 2;
      cp = c & 0x0F;
    } else if (c >= 0xF0 && c <= 0xF4) {
      need = 3;
      cp = c & 0x07;
    } else {
      return 0;
    }
    if (i + need >= n) return 0; /* the continuation bytes must all be there */
    {
      size_t k;
      for (k = 1; k <= need; k++) {
        if ((s[i + k] & 0xC0) != 0x80) return 0;
        cp = (cp << 6) | (s[i + k] & 0x3F);
      }
    }
    if ((need == 2 && (cp < 0x800 || (cp >= 0xD800 && cp <= 0xDFFF))) ||
        (need == 3 && (cp < 0x10000 || cp > 0x10FFFF)))
      return 0;
    i += need + 1;
  }
  return 1;
}

static int is_digit(uint8_t c) { return c >= '0' && c <= '9'; }

/* [+-]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][+-]?[0-9]+)? over the whole field */
static int float_grammar(const char *s) {
  size_t i = 0, digits = 0;
  if (s[i] == '+' || s[i] == '-') i++;
  while (is_digit((uint8_t)s[i])) i++, digits++;
  if (s[i] == '.') {
    i++;
    while (is_digit((uint8_t)s[i])) i++, digits++;
  }
  if (digits == 0) return 0;
  if (s[i] == 'e' || s[i] == 'E') {
    size_t ed = 0;
    i++;
    if (s[i] == '+' || s[i] == '-') i++;
    while (is_digit((uint8_t)s[i])) i++, ed++;
    if (ed == 0) return 0;
  }
  return s[i] == '\0';
}

/* Value of a field that passed float_grammar(), as a float, without strtod (newlib's strtod
 * allocates from the heap and pulls in stdio and locale code). Up to 19 significant digits are kept
 * exactly in a 64-bit integer and scaled by powers of ten in double, so the result is within a few
 * double ulps of the correctly rounded value, far below the float it is stored in (on AVR, where
 * double is float, within a few float ulps). Returns 0 if the value is past +-FLT_MAX (by more than
 * 2^-50 relative, the scaling error); values below the smallest float come out as a signed zero. */
static int decimal_to_float(const char *s, float *out) {
  static const double p10[] = {1e1, 1e2, 1e4, 1e8, 1e16};
  uint64_t mant = 0;
  int digits = 0, neg = 0, i;
  long exp10 = 0, e = 0, k;
  double v, scale = 1.0;
  if (*s == '+' || *s == '-') neg = *s++ == '-';
  for (; is_digit((uint8_t)*s); s++) {
    if (digits < 19) {
      mant = mant * 10u + (uint64_t)(*s - '0');
      if (mant) digits++;
    } else {
      exp10++; /* digits past the 19th significant one only scale */
    }
  }
  if (*s == '.') {
    for (s++; is_digit((uint8_t)*s); s++) {
      if (digits < 19) {
        mant = mant * 10u + (uint64_t)(*s - '0');
        if (mant) digits++;
        exp10--;
      }
    }
  }
  if (*s == 'e' || *s == 'E') {
    int eneg = 0;
    s++;
    if (*s == '+' || *s == '-') eneg = *s++ == '-';
    for (; is_digit((uint8_t)*s); s++)
      if (e < 100000L) e = e * 10 + (*s - '0');
    exp10 += eneg ? -e : e;
  }
  /* mant < 10^digits, so the value lies in [10^(exp10+digits-1), 10^(exp10+digits)) */
  if (mant == 0 || exp10 + digits < -46) { /* below half the smallest float: rounds to zero */
    *out = neg ? -0.0f : 0.0f;
    return 1;
  }
  if (exp10 + digits > 39) return 0; /* at least 1e39 */
  v = (double)mant;
  k = exp10 < 0 ? -exp10 : exp10;
  for (; k >= 32; k -= 32) v = exp10 < 0 ? v / 1e32 : v * 1e32;
  for (i = 0; k; i++, k >>= 1)
    if (k & 1) scale *= p10[i];
  v = exp10 < 0 ? v / scale : v * scale;
  /* the scaling may land a few double ulps above a text meaning exactly FLT_MAX */
  if (!(v <= (double)FLT_MAX * (1.0 + 1.0 / 1125899906842624.0))) return 0; /* 1 + 2^-50 */
  *out = v > (double)FLT_MAX ? FLT_MAX : (float)v;
  if (neg) *out = -*out;
  return 1;
}

/* [+-]?[0-9]+ within int32; returns ROSFUSE_OK, _E_BAD_INT or _E_INT_RANGE */
static rosfuse_error_t parse_int(const char *s, int32_t *out) {
  size_t i = 0;
  int neg = 0;
  uint32_t limit, v = 0;
  int overflow = 0;
  if (s[i] == '+' || s[i] == '-') neg = s[i++] == '-';
  if (!is_digit((uint8_t)s[i])) return ROSFUSE_E_BAD_INT;
  limit = neg ? 2147483648u : 2147483647u;
  for (; s[i]; i++) {
    uint32_t d;
    if (!is_digit((uint8_t)s[i])) return ROSFUSE_E_BAD_INT;
    d = (uint32_t)(s[i] - '0');
    if (!overflow && (v > (limit - d) / 10u)) overflow = 1;
    if (!overflow) v = v * 10u + d;
  }
  if (overflow) return ROSFUSE_E_INT_RANGE;
  *out = neg ? (int32_t)(0u - v) : (int32_t)v;
  return ROSFUSE_OK;
}

/* Undo the escapes of docs/rosfuse.md into out (cap bytes, NUL included). */
static rosfuse_error_t unescape(const char *s, char *out, size_t cap) {
  size_t i, o = 0;
  for (i = 0; s[i]; i++) {
    char c = s[i];
    if (c == '\\') {
      switch (s[++i]) {
        case '\\': c = '\\'; break;
        case 'c': c = ','; break;
        case 'a': c = '&'; break;
        case 'n': c = '\n'; break;
        case 'r': c = '\r'; break;
        case 't': c = '\t'; break;
        default: return ROSFUSE_E_BAD_ESCAPE; /* also a dangling backslash (NUL) */
      }
    }
    if (o + 1 >= cap) return ROSFUSE_E_STRING_CAP;
    out[o++] = c;
  }
  out[o] = '\0';
  return ROSFUSE_OK;
}

/* Parse the packet body held in ctx->buf[1..len) (the '&' at buf[0]); commit on success. */
static rosfuse_error_t parse_body(rosfuse_t *ctx) {
  char *body = (char *)ctx->buf + 1;
  size_t n = (size_t)ctx->len - 1, i;
  const char *fields[ROSFUSE_MAX_MEMBERS];
  size_t n_fields = 0;
  rosfuse_message_t *msg = 0;
  uint8_t m;

  if (n > 0 && body[n - 1] == '\r') n--;
  if (!valid_utf8((const uint8_t *)body, n)) return ROSFUSE_E_UTF8;
  for (i = 0; i < n; i++)
    if ((uint8_t)body[i] < 0x20 || (uint8_t)body[i] == 0x7F) return ROSFUSE_E_CONTROL_CHAR;
  body[n] = '\0'; /* buf has room: len <= ROSFUSE_MAX_PACKET - 1 */
  for (i = 0; i < n; i++) {
    if (body[i] == ',') {
      body[i] = '\0';
      if (n_fields < ROSFUSE_MAX_MEMBERS) fields[n_fields] = body + i + 1;
      n_fields++;
    }
  }
  for (m = 0; m < ctx->n_controls; m++) {
    if (strcmp(ctx->controls[m]->name, body) == 0) {
      msg = ctx->controls[m];
      break;
    }
  }
  if (!msg) return ROSFUSE_E_UNKNOWN_LABEL;
  if (n_fields != msg->number_members) return ROSFUSE_E_FIELD_COUNT;
  /* into scratch storage, member m at index m of its type's array and 0 / "" in the others */
  for (m = 0; m < msg->number_members; m++) {
    const char *f = fields[m];
    rosfuse_error_t e;
    ctx->s_floats[m] = 0.0f;
    ctx->s_ints[m] = 0;
    if (m < ROSFUSE_STRING_SLOTS) ctx->s_strings[m][0] = '\0';
    switch (msg->data_types[m]) {
      case ROSFUSE_FLOAT:
        if (!float_grammar(f) || !decimal_to_float(f, &ctx->s_floats[m])) return ROSFUSE_E_BAD_FLOAT;
        break;
      case ROSFUSE_INT:
        e = parse_int(f, &ctx->s_ints[m]);
        if (e != ROSFUSE_OK) return e;
        break;
      default: /* rosfuse_message_init() keeps string members below ROSFUSE_STRING_SLOTS */
        e = unescape(f, ctx->s_strings[m], ROSFUSE_STRING_CAP);
        if (e != ROSFUSE_OK) return e;
        break;
    }
  }
  /* commit under the sequence lock */
  m = msg->number_members;
  msg->seq++;
  memcpy(msg->float_members, ctx->s_floats, sizeof(float) * m);
  memcpy(msg->int_members, ctx->s_ints, sizeof(int32_t) * m);
  memcpy(msg->string_members, ctx->s_strings,
         sizeof(ctx->s_strings[0]) * (m < ROSFUSE_STRING_SLOTS ? m : ROSFUSE_STRING_SLOTS));
  msg->updated = 1;
  msg->seq++;
  ctx->last_message = msg;
  return ROSFUSE_OK;
}

static rosfuse_event_t bad(rosfuse_t *ctx, rosfuse_error_t err) {
  ctx->malformed++;
  ctx->last_error = err;
  return ROSFUSE_MALFORMED;
}

rosfuse_event_t rosfuse_feed(rosfuse_t *ctx, uint8_t byte) {
  if (byte == '&') {
    rosfuse_event_t ev = ctx->in_packet ? bad(ctx, ROSFUSE_E_TRUNCATED) : ROSFUSE_NONE;
    ctx->in_packet = 1;
    ctx->buf[0] = '&';
    ctx->len = 1;
    return ev;
  }
  if (!ctx->in_packet) {
    ctx->skipped_bytes++;
    return ROSFUSE_NONE;
  }
  if (byte == '\n') {
    rosfuse_error_t err;
    ctx->in_packet = 0;
    err = parse_body(ctx);
    ctx->len = 0;
    if (err != ROSFUSE_OK) return bad(ctx, err);
    ctx->packets++;
    ctx->last_error = ROSFUSE_OK;
    return ROSFUSE_PACKET;
  }
  /* the packet so far plus this byte plus the '\n' must fit in ROSFUSE_MAX_PACKET */
  if ((size_t)ctx->len + 2 > ROSFUSE_MAX_PACKET) {
    ctx->in_packet = 0;
    ctx->len = 0;
    return bad(ctx, ROSFUSE_E_OVERLONG);
  }
  ctx->buf[ctx->len++] = byte;
  return ROSFUSE_NONE;
}

int rosfuse_read(rosfuse_t *ctx) {
  int packets = 0, budget = ROSFUSE_READ_BUDGET;
  if (!ctx->read) return 0;
  while (budget-- > 0) {
    int c;
    if (ctx->available && ctx->available(ctx->user) <= 0) break;
    c = ctx->read(ctx->user);
    if (c < 0) break;
    if (rosfuse_feed(ctx, (uint8_t)c) == ROSFUSE_PACKET) packets++;
  }
  return packets;
}

void rosfuse_reset(rosfuse_t *ctx) {
  if (ctx->in_packet) bad(ctx, ROSFUSE_E_TRUNCATED);
  ctx->in_packet = 0;
  ctx->len = 0;
}

/* ---- members -------------------------------------------------------------------------------- */

int rosfuse_set_float(rosfuse_message_t *msg, uint8_t member, float value) {
  if (member >= msg->number_members || msg->data_types[member] != ROSFUSE_FLOAT) return -1;
  msg->float_members[member] = value;
  return 0;
}

int rosfuse_set_int(rosfuse_message_t *msg, uint8_t member, int32_t value) {
  if (member >= msg->number_members || msg->data_types[member] != ROSFUSE_INT) return -1;
  msg->int_members[member] = value;
  return 0;
}

int rosfuse_set_string(rosfuse_message_t *msg, uint8_t member, const char *value) {
  size_t n;
  if (member >= msg->number_members || msg->data_types[member] != ROSFUSE_STRING || !value)
    return -1;
  n = strlen(value);
  if (n >= ROSFUSE_STRING_CAP) return -1;
  memcpy(msg->string_members[member], value, n + 1);
  return 0;
}

float rosfuse_get_float(const rosfuse_message_t *msg, uint8_t member) {
  if (member >= msg->number_members || msg->data_types[member] != ROSFUSE_FLOAT) return 0.0f;
  return msg->float_members[member];
}

int32_t rosfuse_get_int(const rosfuse_message_t *msg, uint8_t member) {
  if (member >= msg->number_members || msg->data_types[member] != ROSFUSE_INT) return 0;
  return msg->int_members[member];
}

const char *rosfuse_get_string(const rosfuse_message_t *msg, uint8_t member) {
  if (member >= msg->number_members || msg->data_types[member] != ROSFUSE_STRING) return "";
  return msg->string_members[member];
}

/* The flag is taken and cleared before the copy, and a commit that lands in between shows as a
 * changed sequence number, so a packet received while the main loop snapshots is never lost (at
 * worst reported twice). */
int rosfuse_snapshot(rosfuse_message_t *msg, rosfuse_message_t *out) {
  uint32_t start = msg->seq, before, after;
  int fresh = msg->updated ? 1 : 0;
  msg->updated = 0;
  do {
    before = msg->seq;
    memcpy(out, (const void *)msg, sizeof(*out));
    after = msg->seq;
  } while ((before & 1u) || before != after);
  out->updated = 0;
  return fresh || after != start;
}

/* ---- writing -------------------------------------------------------------------------------- */

typedef struct {
  uint8_t *p;
  size_t n, cap;
  int ok;
} sink_t;

static void put(sink_t *s, char c) {
  if (s->n >= s->cap) {
    s->ok = 0;
    return;
  }
  s->p[s->n++] = (uint8_t)c;
}

static void put_uint(sink_t *s, uint32_t v) {
  char d[10];
  int k = 0;
  do {
    d[k++] = (char)('0' + v % 10u);
    v /= 10u;
  } while (v);
  while (k) put(s, d[--k]);
}

static void put_int(sink_t *s, int32_t v) {
  if (v < 0) {
    put(s, '-');
    put_uint(s, 0u - (uint32_t)v);
  } else {
    put_uint(s, (uint32_t)v);
  }
}

/* Decimal text of a finite float with 7 significant digits (what a float holds); no printf, no
 * libm. Fixed notation for exponents -4..6, else d.dddddde[-]x. Scaling runs in double (float on
 * AVR, where the last digit may be off by one). */
static void put_float(sink_t *s, float value) {
  int exp10 = 0, k, last, point;
  uint32_t digits;
  char d[7];
  double v = value;
  if (!(value <= FLT_MAX && value >= -FLT_MAX)) {
    s->ok = 0;
    return;
  }
  if (v < 0) {
    put(s, '-');
    v = -v;
  }
  if (v == 0.0) {
    put(s, '0');
    return;
  }
  while (v >= 10.0) v /= 10.0, exp10++;
  while (v < 1.0) v *= 10.0, exp10--;
  digits = (uint32_t)(v * 1e6 + 0.5);
  if (digits >= 10000000u) digits /= 10u, exp10++;
  for (k = 6; k >= 0; k--) d[k] = (char)('0' + digits % 10u), digits /= 10u;
  last = 6;
  while (last > 0 && d[last] == '0') last--;
  if (exp10 >= 0 && exp10 <= 6) {
    point = exp10; /* digits d[0..point] before the point */
    for (k = 0; k <= point; k++) put(s, d[k]);
    if (last > point) {
      put(s, '.');
      for (k = point + 1; k <= last; k++) put(s, d[k]);
    }
  } else if (exp10 < 0 && exp10 >= -4) {
    put(s, '0');
    put(s, '.');
    for (k = -1; k > exp10; k--) put(s, '0');
    for (k = 0; k <= last; k++) put(s, d[k]);
  } else {
    put(s, d[0]);
    if (last > 0) {
      put(s, '.');
      for (k = 1; k <= last; k++) put(s, d[k]);
    }
    put(s, 'e');
    put_int(s, exp10);
  }
}

static void put_escaped(sink_t *s, const char *str) {
  for (; *str; str++) {
    switch (*str) {
      case '\\': put(s, '\\'); put(s, '\\'); break;
      case ',': put(s, '\\'); put(s, 'c'); break;
      case '&': put(s, '\\'); put(s, 'a'); break;
      case '\n': put(s, '\\'); put(s, 'n'); break;
      case '\r': put(s, '\\'); put(s, 'r'); break;
      case '\t': put(s, '\\'); put(s, 't'); break;
      default:
        if ((uint8_t)*str < 0x20 || (uint8_t)*str == 0x7F) s->ok = 0; /* cannot be carried */
        put(s, *str);
    }
  }
}

size_t rosfuse_format(const rosfuse_message_t *msg, uint8_t *out, size_t cap) {
  sink_t s;
  const char *c;
  uint8_t m;
  s.p = out;
  s.n = 0;
  s.cap = cap < ROSFUSE_MAX_PACKET ? cap : ROSFUSE_MAX_PACKET;
  s.ok = 1;
  put(&s, '&');
  for (c = msg->name; *c; c++) put(&s, *c);
  for (m = 0; m < msg->number_members; m++) {
    put(&s, ',');
    switch (msg->data_types[m]) {
      case ROSFUSE_FLOAT: put_float(&s, msg->float_members[m]); break;
      case ROSFUSE_INT: put_int(&s, msg->int_members[m]); break;
      default: put_escaped(&s, msg->string_members[m]); break;
    }
  }
  put(&s, '\n');
  return s.ok ? s.n : 0;
}

size_t rosfuse_write_message(rosfuse_t *ctx, const rosfuse_message_t *msg) {
  size_t n;
  if (!ctx->write) return 0;
  n = rosfuse_format(msg, ctx->tx, sizeof(ctx->tx));
  if (!n) return 0;
  return ctx->write(ctx->user, ctx->tx, n);
}

size_t rosfuse_write_peripherals(rosfuse_t *ctx) {
  size_t total = 0;
  uint8_t i;
  for (i = 0; i < ctx->n_peripherals; i++) total += rosfuse_write_message(ctx, ctx->peripherals[i]);
  return total;
}
