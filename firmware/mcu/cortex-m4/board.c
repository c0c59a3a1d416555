/* Board support of the ROSFuse demo on QEMU's mps2-an386: ARM CMSDK APB UART0 (0x40004000,
 * receive interrupt = IRQ 0) and SysTick, both clocked at the board's 25 MHz system clock. */
#include "board.h"

#define SYSCLK_HZ 25000000u

/* CMSDK APB UART registers (ARM DDI 0479C, 4.2) */
#define UART0_BASE 0x40004000u
#define UART_DATA (*(volatile uint32_t *)(UART0_BASE + 0x00u))
#define UART_STATE (*(volatile uint32_t *)(UART0_BASE + 0x04u))
#define UART_CTRL (*(volatile uint32_t *)(UART0_BASE + 0x08u))
#define UART_INT (*(volatile uint32_t *)(UART0_BASE + 0x0Cu)) /* status on read, clear on write */
#define UART_BAUDDIV (*(volatile uint32_t *)(UART0_BASE + 0x10u))
#define STATE_TXFULL 0x1u
#define STATE_RXFULL 0x2u
#define STATE_RXOVERRUN 0x8u
#define CTRL_TX_EN 0x1u
#define CTRL_RX_EN 0x2u
#define CTRL_RX_INTEN 0x8u
#define INT_RX 0x2u

/* Cortex-M4 system timer and interrupt controller */
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define NVIC_ISER0 (*(volatile uint32_t *)0xE000E100u)
#define IRQ_UART0_RX 0u

#define TICKS_PER_MS (SYSCLK_HZ / 1000u)

static rosfuse_t *rx_ctx;
static volatile uint32_t ms;
volatile uint32_t board_rx_overruns;

void SysTick_Handler(void) { ms++; }

/* The ISR-driven receive path of thesis 4.1.11: the interrupt hands the context to the parser,
 * which reads what the UART holds (bounded by ROSFUSE_READ_BUDGET) and commits complete controls. */
void UART0_RX_Handler(void) {
  UART_INT = INT_RX;
  if (UART_STATE & STATE_RXOVERRUN) {
    board_rx_overruns++;
    UART_STATE = STATE_RXOVERRUN;
  }
  if (rx_ctx) rosfuse_read(rx_ctx);
}

void board_init(rosfuse_t *ctx, uint32_t baud) {
  rx_ctx = ctx;
  SYST_RVR = TICKS_PER_MS - 1u;
  SYST_CVR = 0;
  SYST_CSR = 0x7u; /* processor clock, interrupt, enable */
  UART_BAUDDIV = SYSCLK_HZ / baud;
  UART_CTRL = CTRL_TX_EN | CTRL_RX_EN | CTRL_RX_INTEN;
  NVIC_ISER0 = 1u << IRQ_UART0_RX;
}

int board_uart_available(void *user) {
  (void)user;
  return (UART_STATE & STATE_RXFULL) ? 1 : 0;
}

int board_uart_read(void *user) {
  (void)user;
  return (UART_STATE & STATE_RXFULL) ? (int)(UART_DATA & 0xFFu) : -1;
}

size_t board_uart_write(void *user, const uint8_t *data, size_t n) {
  size_t i;
  (void)user;
  for (i = 0; i < n; i++) {
    while (UART_STATE & STATE_TXFULL) {
    }
    UART_DATA = data[i];
  }
  return n;
}

uint32_t board_millis(void) { return ms; }

uint32_t board_ticks(void) {
  uint32_t m, c;
  do {
    m = ms;
    c = SYST_CVR;
  } while (m != ms); /* the SysTick interrupt came in between: read again */
  return m * TICKS_PER_MS + (TICKS_PER_MS - 1u - c);
}

uint32_t board_tick_hz(void) { return SYSCLK_HZ; }

void board_idle(void) { __asm volatile("wfi" ::: "memory"); }
void board_irq_off(void) { __asm volatile("cpsid i" ::: "memory"); }
void board_irq_on(void) { __asm volatile("cpsie i" ::: "memory"); }
