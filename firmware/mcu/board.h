/* What the ROSFuse demo program needs from a board: a UART whose receive interrupt calls
 * rosfuse_read(), a millisecond clock, a fine clock for the benchmark, and a way to idle.
 * Implemented per target in <target>/board.c (cortex-m4/: QEMU mps2-an386, CMSDK APB UART). */
#ifndef ROSFUSE_BOARD_H
#define ROSFUSE_BOARD_H

#include <stddef.h>
#include <stdint.h>

#include "rosfuse.h"

/* Start the clocks and the UART (8N1 at baud); from then on the UART receive interrupt runs
 * rosfuse_read(ctx). ctx must already be initialised with board_uart_available/_read/_write. */
void board_init(rosfuse_t *ctx, uint32_t baud);

/* Port callbacks for rosfuse_init(): bytes waiting in the receiver (0 or 1), the next byte or -1,
 * and a blocking write of n bytes (returns n). */
int board_uart_available(void *user);
int board_uart_read(void *user);
size_t board_uart_write(void *user, const uint8_t *data, size_t n);

/* Milliseconds since board_init() (wraps after 49 days). */
uint32_t board_millis(void);

/* A free-running tick counter for measuring short code paths, and its rate in Hz. */
uint32_t board_ticks(void);
uint32_t board_tick_hz(void);

/* Called with interrupts masked (board_irq_off): sleep until the next interrupt (WFI / AVR idle
 * mode), returning at once if one is already pending, so a wake-up cannot be missed between the
 * caller's last check and the sleep. The interrupt's handler runs before or after the return. */
void board_idle(void);

/* Mask / unmask interrupts around a short critical section. */
void board_irq_off(void);
void board_irq_on(void);

#endif
