/* Host program built on the ROSFuse C library (`make -C firmware host`).
 *
 *   rosfuse_host parse NAME:TYPES...
 *       Feed stdin to the parser with these labels declared as controls (TYPES is a string of type
 *       codes, e.g. relays:222) and print one line per event:
 *         ok NAME f=F0,F1,... s=S0,S1,... i=I0,I1,...    (the message's three arrays, Fig. 4.12)
 *         bad REASON
 *       Fk is float_members[k] (%.9g), Sk string_members[k] (hex bytes), Ik int_members[k], read
 *       from the struct itself for every member position k.
 *       then "end packets=N malformed=M skipped=S". Used to test the C and Python parsers against
 *       each other.
 *
 *   rosfuse_host mcu --fd N [--blocks B] [--rate HZ] [--count N] [--pad L] [--linger S]
 *       Play the MCU on file descriptor N (the master side of a pseudo-terminal): B peripherals
 *       block_1..block_B with the 14 readings of thesis Fig. 4.13, each sent at HZ packets per second
 *       until N rounds were sent; control "relays" (3 ints) is parsed and answered with peripheral
 *       "relays_state" carrying the same values. With --pad L it instead sends latency probes
 *       "&lat,SEQ,SEC,NSEC,xxx..." (L bytes of padding, CLOCK_MONOTONIC send time). After the last
 *       round it keeps answering controls for S seconds. Prints "sent=N dropped=D controls=C
 *       malformed=M" on stderr. A write that would block is a dropped packet (a full UART FIFO).
 */
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "rosfuse.h"

static int parse_decl(const char *arg, rosfuse_message_t *m, char *name_store, size_t cap) {
  const char *colon = strchr(arg, ':');
  uint8_t types[ROSFUSE_MAX_MEMBERS];
  size_t n, k;
  if (!colon || (size_t)(colon - arg) >= cap) return -1;
  memcpy(name_store, arg, (size_t)(colon - arg));
  name_store[colon - arg] = '\0';
  n = strlen(colon + 1);
  if (n > ROSFUSE_MAX_MEMBERS) return -1;
  for (k = 0; k < n; k++) types[k] = (uint8_t)(colon[1 + k] - '0');
  return rosfuse_message_init(m, name_store, (uint8_t)n, types);
}

static int cmd_parse(int argc, char **argv) {
  static rosfuse_t ctx;
  static rosfuse_message_t msgs[ROSFUSE_MAX_CONTROLS];
  static char names[ROSFUSE_MAX_CONTROLS][ROSFUSE_MAX_NAME + 1];
  int i, c;
  rosfuse_init(&ctx, 0, 0, 0, 0);
  for (i = 0; i < argc && i < ROSFUSE_MAX_CONTROLS; i++) {
    if (parse_decl(argv[i], &msgs[i], names[i], sizeof names[i]) != 0 ||
        rosfuse_add_control(&ctx, &msgs[i]) != 0) {
      fprintf(stderr, "bad declaration %s\n", argv[i]);
      return 2;
    }
  }
  while ((c = getchar()) != EOF) {
    rosfuse_event_t ev = rosfuse_feed(&ctx, (uint8_t)c);
    if (ev == ROSFUSE_MALFORMED) {
      printf("bad %s\n", rosfuse_error_name(ctx.last_error));
    } else if (ev == ROSFUSE_PACKET) {
      const rosfuse_message_t *m = ctx.last_message;
      uint8_t k;
      printf("ok %s f=", m->name);
      for (k = 0; k < m->number_members; k++) printf("%s%.9g", k ? "," : "", (double)m->float_members[k]);
      printf(" s=");
      for (k = 0; k < m->number_members; k++) {
        const unsigned char *s = (const unsigned char *)m->string_members[k];
        if (k) printf(",");
        for (; *s; s++) printf("%02x", *s);
      }
      printf(" i=");
      for (k = 0; k < m->number_members; k++) printf("%s%ld", k ? "," : "", (long)m->int_members[k]);
      printf("\n");
    }
  }
  printf("end packets=%lu malformed=%lu skipped=%lu\n", (unsigned long)ctx.packets,
         (unsigned long)ctx.malformed, (unsigned long)ctx.skipped_bytes);
  return 0;
}

/* ---- mcu ---------------------------------------------------------------------------------- */

static int port_fd = -1;
static unsigned long dropped;

static int fd_available(void *user) {
  struct pollfd p;
  (void)user;
  p.fd = port_fd;
  p.events = POLLIN;
  return poll(&p, 1, 0) > 0 && (p.revents & POLLIN) ? 1 : 0;
}

static int fd_read(void *user) {
  unsigned char c;
  (void)user;
  return read(port_fd, &c, 1) == 1 ? c : -1;
}

/* Whole packet or nothing: a write that would block drops the packet, as a full UART FIFO does. */
static size_t fd_write(void *user, const uint8_t *data, size_t n) {
  size_t done = 0;
  (void)user;
  while (done < n) {
    ssize_t w = write(port_fd, data + done, n - done);
    if (w > 0) {
      done += (size_t)w;
    } else if (w < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
      struct pollfd p;
      if (done == 0) {
        dropped++;
        return 0;
      }
      p.fd = port_fd; /* finish a packet once begun, so the stream stays framed */
      p.events = POLLOUT;
      poll(&p, 1, 50);
    } else {
      return done;
    }
  }
  return done;
}

static double now_s(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + (double)t.tv_nsec * 1e-9;
}

static const uint8_t BLOCK_TYPES[14] = {2, 2, 2, 2, 2, 2, 2, 0, 0, 0, 0, 0, 0, 2};
static const uint8_t RELAY_TYPES[3] = {2, 2, 2};
static const uint8_t LAT_TYPES[4] = {2, 2, 2, 1};

static int cmd_mcu(int argc, char **argv) {
  static rosfuse_t ctx;
  static rosfuse_message_t blocks[ROSFUSE_MAX_PERIPHERALS - 2], relays, state, lat;
  static char names[ROSFUSE_MAX_PERIPHERALS][16];
  int blocks_n = 4, pad = -1, i;
  long count = 100, round = 0;
  double rate = 100.0, linger = 0.5, next, end_at = -1.0;
  unsigned long sent = 0, controls = 0;
  for (i = 0; i < argc; i++) {
    const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : "";
    if (!strcmp(a, "--fd")) port_fd = atoi(v), i++;
    else if (!strcmp(a, "--blocks")) blocks_n = atoi(v), i++;
    else if (!strcmp(a, "--rate")) rate = atof(v), i++;
    else if (!strcmp(a, "--count")) count = atol(v), i++;
    else if (!strcmp(a, "--pad")) pad = atoi(v), i++;
    else if (!strcmp(a, "--linger")) linger = atof(v), i++;
    else {
      fprintf(stderr, "unknown option %s\n", a);
      return 2;
    }
  }
  if (port_fd < 0 || blocks_n < 0 || blocks_n > ROSFUSE_MAX_PERIPHERALS - 2 || rate <= 0 ||
      pad > ROSFUSE_STRING_CAP - 1) {
    fprintf(stderr, "bad options (need --fd; --blocks <= %d; --pad <= %d)\n",
            ROSFUSE_MAX_PERIPHERALS - 2, ROSFUSE_STRING_CAP - 1);
    return 2;
  }
  fcntl(port_fd, F_SETFL, fcntl(port_fd, F_GETFL) | O_NONBLOCK);
  rosfuse_init(&ctx, fd_available, fd_read, fd_write, 0);
  rosfuse_message_init(&relays, "relays", 3, RELAY_TYPES);
  rosfuse_message_init(&state, "relays_state", 3, RELAY_TYPES);
  rosfuse_add_control(&ctx, &relays);
  for (i = 0; i < blocks_n; i++) {
    snprintf(names[i], sizeof names[i], "block_%d", (i + 1) % 100);
    rosfuse_message_init(&blocks[i], names[i], 14, BLOCK_TYPES);
  }
  rosfuse_message_init(&lat, "lat", 4, LAT_TYPES);
  next = now_s();
  for (;;) {
    double t = now_s();
    struct pollfd p;
    int wait_ms;
    while (fd_available(0)) { /* byte by byte so that every control gets its answer */
      int c = fd_read(0);
      if (c < 0) break;
      if (rosfuse_feed(&ctx, (uint8_t)c) == ROSFUSE_PACKET && ctx.last_message == &relays) {
        rosfuse_message_t copy;
        uint8_t k;
        rosfuse_snapshot(&relays, &copy);
        controls++;
        for (k = 0; k < 3; k++) rosfuse_set_int(&state, k, rosfuse_get_int(&copy, k));
        rosfuse_write_message(&ctx, &state);
      }
    }
    if (round < count && t >= next) {
      if (pad >= 0) {
        static char padding[ROSFUSE_STRING_CAP];
        struct timespec ts;
        memset(padding, 'x', (size_t)pad);
        padding[pad] = '\0';
        clock_gettime(CLOCK_MONOTONIC, &ts);
        rosfuse_set_int(&lat, 0, (int32_t)round);
        rosfuse_set_int(&lat, 1, (int32_t)ts.tv_sec);
        rosfuse_set_int(&lat, 2, (int32_t)ts.tv_nsec);
        rosfuse_set_string(&lat, 3, padding);
        if (rosfuse_write_message(&ctx, &lat)) sent++;
      } else {
        for (i = 0; i < blocks_n; i++) {
          uint8_t k;
          for (k = 0; k < 14; k++) {
            if (BLOCK_TYPES[k] == ROSFUSE_INT)
              rosfuse_set_int(&blocks[i], k, (int32_t)((round * 7 + k * 13 + i) % 1024));
            else
              rosfuse_set_float(&blocks[i], k, (float)(round % 1000) * 0.01f - (float)k);
          }
          if (rosfuse_write_message(&ctx, &blocks[i])) sent++;
        }
      }
      round++;
      next += 1.0 / rate;
      if (round == count) end_at = t + linger;
    }
    if (round >= count && end_at >= 0 && t >= end_at) break;
    wait_ms = round < count ? (int)((next - now_s()) * 1000.0) : (int)((end_at - now_s()) * 1000.0);
    if (wait_ms < 0) wait_ms = 0;
    if (wait_ms > 50) wait_ms = 50;
    p.fd = port_fd;
    p.events = POLLIN;
    if (poll(&p, 1, wait_ms) > 0 && (p.revents & (POLLHUP | POLLERR)) && !(p.revents & POLLIN)) {
      if (round >= count) break;
      { struct timespec ms = {0, 1000000L}; nanosleep(&ms, 0); } /* no reader on the other side yet */
    }
  }
  fprintf(stderr, "sent=%lu dropped=%lu controls=%lu malformed=%lu\n", sent, dropped, controls,
          (unsigned long)ctx.malformed);
  return 0;
}

int main(int argc, char **argv) {
  if (argc >= 2 && !strcmp(argv[1], "parse")) return cmd_parse(argc - 2, argv + 2);
  if (argc >= 2 && !strcmp(argv[1], "mcu")) return cmd_mcu(argc - 2, argv + 2);
  fprintf(stderr, "usage: rosfuse_host parse NAME:TYPES... | rosfuse_host mcu --fd N [...]\n");
  return 2;
}
