/* Board support of the ROSFuse demo on an ATmega2560 (Arduino Mega) at 16 MHz, run under simavr:
 * USART0 (receive-complete interrupt runs rosfuse_read), Timer0 for milliseconds and Timer1
 * counting CPU cycles for the benchmark. */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>

#include "board.h"

static rosfuse_t *rx_ctx;
static volatile uint32_t ms;
static volatile uint16_t t1_high;

ISR(TIMER0_COMPA_vect) { ms++; }
ISR(TIMER1_OVF_vect) { t1_high++; }

/* The ISR-driven receive path of thesis 4.1.11 (as Arduino's serialEvent would, but in the ISR). */
ISR(USART0_RX_vect) {
  if (rx_ctx) rosfuse_read(rx_ctx);
}

void board_init(rosfuse_t *ctx, uint32_t baud) {
  uint16_t ubrr = (uint16_t)((F_CPU / 8u + baud / 2u) / baud - 1u); /* double speed mode */
  rx_ctx = ctx;
  TCCR0A = _BV(WGM01); /* CTC, 16 MHz / 64 / 250 = 1 kHz */
  TCCR0B = _BV(CS01) | _BV(CS00);
  OCR0A = 249;
  TIMSK0 = _BV(OCIE0A);
  TCCR1A = 0; /* normal mode, no prescaler: counts cycles */
  TCCR1B = _BV(CS10);
  TIMSK1 = _BV(TOIE1);
  UBRR0 = ubrr;
  UCSR0A = _BV(U2X0);
  UCSR0C = _BV(UCSZ01) | _BV(UCSZ00); /* 8N1 */
  UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
  set_sleep_mode(SLEEP_MODE_IDLE);
  sei();
}

int board_uart_available(void *user) {
  (void)user;
  return (UCSR0A & _BV(RXC0)) ? 1 : 0;
}

int board_uart_read(void *user) {
  (void)user;
  return (UCSR0A & _BV(RXC0)) ? (int)UDR0 : -1;
}

size_t board_uart_write(void *user, const uint8_t *data, size_t n) {
  size_t i;
  (void)user;
  for (i = 0; i < n; i++) {
    loop_until_bit_is_set(UCSR0A, UDRE0);
    UDR0 = data[i];
  }
  return n;
}

uint32_t board_millis(void) {
  uint32_t m;
  uint8_t s = SREG;
  cli();
  m = ms;
  SREG = s;
  return m;
}

uint32_t board_ticks(void) {
  uint16_t hi, lo;
  uint8_t s = SREG;
  cli();
  hi = t1_high;
  lo = TCNT1;
  if ((TIFR1 & _BV(TOV1)) && lo < 0x8000u) hi++; /* overflowed, interrupt not yet taken */
  SREG = s;
  return ((uint32_t)hi << 16) | lo;
}

uint32_t board_tick_hz(void) { return F_CPU; }

void board_idle(void) {
  /* called with interrupts off: sei; sleep is atomic on AVR, so no interrupt is missed */
  sleep_enable();
  sei();
  sleep_cpu();
  sleep_disable();
}
void board_irq_off(void) { cli(); }
void board_irq_on(void) { sei(); }
