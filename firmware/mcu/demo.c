/* ROSFuse demo firmware: the sensor blocks of thesis 4.1.13/4.1.15 on a bare-metal MCU.
 *
 * Peripherals (MCU -> host), Fig. 4.13 layout unless noted:
 *   block_1 .. block_DEMO_BLOCKS  14 readings every period_ms (simulated sensors, see reading());
 *   relays_state (3 ints)         the relay outputs, sent whenever a relays control is applied;
 *   mcu_stats (8 ints)            uptime_ms, round, packets, malformed, skipped_bytes, controls,
 *                                 period_ms, last_error: sent every 10 rounds and after a control;
 *   bench_result (5 ints)         n, format_ticks, parse_ticks, tick_hz, packet_bytes.
 * Controls (host -> MCU), parsed in the UART receive interrupt (rosfuse_read in the ISR):
 *   relays (3 ints)   set the relay outputs;
 *   rate (1 int)      period_ms between rounds (0: back to back, bounded by the UART);
 *   bench (1 int)     time n formats and n parses of a block_1 packet with the board's tick counter.
 * The main loop takes controls with rosfuse_snapshot() and sleeps (WFI) between rounds. */
#include "board.h"

#ifndef DEMO_BLOCKS
#define DEMO_BLOCKS 2
#endif
#ifndef DEMO_BAUD
#define DEMO_BAUD 115200u
#endif

static const uint8_t BLOCK_TYPES[14] = {2, 2, 2, 2, 2, 2, 2, 0, 0, 0, 0, 0, 0, 2};
static const uint8_t RELAY_TYPES[3] = {2, 2, 2};
static const uint8_t INT1[1] = {2};
static const uint8_t STATS_TYPES[8] = {2, 2, 2, 2, 2, 2, 2, 2};
static const uint8_t BENCH_TYPES[5] = {2, 2, 2, 2, 2};
static const char *const BLOCK_NAMES[] = {"block_1", "block_2", "block_3", "block_4"};

static rosfuse_t ctx;
static rosfuse_message_t blocks[DEMO_BLOCKS], relays_state, stats, bench_result; /* peripherals */
static rosfuse_message_t relays, rate, bench;                                   /* controls */
static rosfuse_message_t copy;
static int32_t relay_out[3];
static uint32_t round_no, controls, period_ms = 10, next_round;

/* The simulated reading of member k of block b in round r: ints are bumpers, ranges and cliff
 * sensors as small counts, member 13 (temperature in Fig. 4.13) carries the round so the host can
 * check every value; floats (IMU) are r % 1000 * 0.01 - k, computed in single precision. */
static void fill_block(rosfuse_message_t *m, uint32_t b, uint32_t r) {
  uint8_t k;
  for (k = 0; k < 13; k++) {
    if (BLOCK_TYPES[k] == ROSFUSE_INT)
      rosfuse_set_int(m, k, (int32_t)((r * 7u + k * 13u + b) % 1024u));
    else
      rosfuse_set_float(m, k, (float)(r % 1000u) * 0.01f - (float)k);
  }
  rosfuse_set_int(m, 13, (int32_t)(r & 0x7FFFFFFFu));
}

static void send_stats(void) {
  rosfuse_set_int(&stats, 0, (int32_t)board_millis());
  rosfuse_set_int(&stats, 1, (int32_t)round_no);
  rosfuse_set_int(&stats, 2, (int32_t)ctx.packets);
  rosfuse_set_int(&stats, 3, (int32_t)ctx.malformed);
  rosfuse_set_int(&stats, 4, (int32_t)ctx.skipped_bytes);
  rosfuse_set_int(&stats, 5, (int32_t)controls);
  rosfuse_set_int(&stats, 6, (int32_t)period_ms);
  rosfuse_set_int(&stats, 7, (int32_t)ctx.last_error);
  rosfuse_write_message(&ctx, &stats);
}

/* n formats of block_1 into a buffer, then n parses of those bytes by a second context (so the
 * live one is untouched), timed with the board's tick counter. */
static void run_bench(int32_t n) {
  static rosfuse_t rx;
  static rosfuse_message_t rx_block;
  static uint8_t pkt[ROSFUSE_MAX_PACKET];
  size_t len = 0, j;
  uint32_t t0, t1, t2;
  int32_t i, ok = 0;
  if (n < 1) n = 1;
  if (n > 100000) n = 100000;
  rosfuse_init(&rx, 0, 0, 0, 0);
  rosfuse_message_init(&rx_block, "block_1", 14, BLOCK_TYPES);
  rosfuse_add_control(&rx, &rx_block);
  fill_block(&blocks[0], 0, 123u);
  t0 = board_ticks();
  for (i = 0; i < n; i++) len = rosfuse_format(&blocks[0], pkt, sizeof pkt);
  t1 = board_ticks();
  for (i = 0; i < n; i++)
    for (j = 0; j < len; j++) ok += rosfuse_feed(&rx, pkt[j]) == ROSFUSE_PACKET;
  t2 = board_ticks();
  rosfuse_set_int(&bench_result, 0, ok == n ? n : -ok); /* negative: a parse failed */
  rosfuse_set_int(&bench_result, 1, (int32_t)(t1 - t0));
  rosfuse_set_int(&bench_result, 2, (int32_t)(t2 - t1));
  rosfuse_set_int(&bench_result, 3, (int32_t)board_tick_hz());
  rosfuse_set_int(&bench_result, 4, (int32_t)len);
  rosfuse_write_message(&ctx, &bench_result);
}

static void take_controls(void) {
  if (relays.updated && rosfuse_snapshot(&relays, &copy)) {
    uint8_t k;
    for (k = 0; k < 3; k++) {
      relay_out[k] = rosfuse_get_int(&copy, k); /* a real board drives its relay pins here */
      rosfuse_set_int(&relays_state, k, relay_out[k]);
    }
    controls++;
    rosfuse_write_message(&ctx, &relays_state);
    send_stats();
  }
  if (rate.updated && rosfuse_snapshot(&rate, &copy)) {
    int32_t p = rosfuse_get_int(&copy, 0);
    period_ms = p < 0 ? 0u : p > 10000 ? 10000u : (uint32_t)p;
    next_round = board_millis(); /* the new period starts now, with no backlog to catch up */
    controls++;
    send_stats();
  }
  if (bench.updated && rosfuse_snapshot(&bench, &copy)) {
    controls++;
    run_bench(rosfuse_get_int(&copy, 0));
  }
}

int main(void) {
  uint32_t b;
  rosfuse_init(&ctx, board_uart_available, board_uart_read, board_uart_write, 0);
  for (b = 0; b < DEMO_BLOCKS; b++) {
    rosfuse_message_init(&blocks[b], BLOCK_NAMES[b], 14, BLOCK_TYPES);
    rosfuse_add_peripheral(&ctx, &blocks[b]);
  }
  rosfuse_message_init(&relays_state, "relays_state", 3, RELAY_TYPES);
  rosfuse_message_init(&stats, "mcu_stats", 8, STATS_TYPES);
  rosfuse_message_init(&bench_result, "bench_result", 5, BENCH_TYPES);
  rosfuse_add_peripheral(&ctx, &relays_state);
  rosfuse_add_peripheral(&ctx, &stats);
  rosfuse_add_peripheral(&ctx, &bench_result);
  rosfuse_message_init(&relays, "relays", 3, RELAY_TYPES);
  rosfuse_message_init(&rate, "rate", 1, INT1);
  rosfuse_message_init(&bench, "bench", 1, INT1);
  rosfuse_add_control(&ctx, &relays);
  rosfuse_add_control(&ctx, &rate);
  rosfuse_add_control(&ctx, &bench);
  board_init(&ctx, DEMO_BAUD);
  next_round = board_millis();
  for (;;) {
    uint32_t now;
    take_controls();
    now = board_millis();
    if (period_ms == 0 || (int32_t)(now - next_round) >= 0) {
      for (b = 0; b < DEMO_BLOCKS; b++) {
        fill_block(&blocks[b], b, round_no);
        rosfuse_write_message(&ctx, &blocks[b]);
      }
      round_no++;
      if (round_no % 10u == 0) send_stats();
      next_round += period_ms;
      if ((int32_t)(now - next_round) > (int32_t)(10u * period_ms)) next_round = now + period_ms; /* behind */
      continue;
    }
    board_irq_off(); /* sleep only if no control came in since take_controls() */
    if (!relays.updated && !rate.updated && !bench.updated) board_idle();
    board_irq_on();
  }
}
