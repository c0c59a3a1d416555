/* Run an AVR firmware under simavr with its USART0 on a pseudo-terminal (`make -C firmware
 * mcu-avr`): prints "pty /dev/pts/N" on stdout, then runs until the firmware stops or crashes.
 *   simavr_pty FIRMWARE.elf [MCU [HZ]]     (default atmega2560 at 16 MHz)
 * Like a UART with nobody on the line, output is dropped while no one has the pty open (so a host
 * that opens it sees live packets, not a stale backlog); input is fed to the USART as its receive
 * FIFO has room (simavr's XON/XOFF), and simavr delivers it at the programmed baud rate. */
#define _DEFAULT_SOURCE /* cfmakeraw */
#define _XOPEN_SOURCE 600
#include <fcntl.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <unistd.h>

#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_io.h>
#include <sim_irq.h>
#include <sim_time.h>

static int master = -1;
static int xon = 1;
static avr_irq_t *uart_in;

static int listener(void) {
  struct pollfd p = {master, POLLOUT, 0};
  return poll(&p, 1, 0) == 1 && !(p.revents & POLLHUP) && (p.revents & POLLOUT);
}

static void on_output(struct avr_irq_t *irq, uint32_t value, void *param) {
  uint8_t c = (uint8_t)value;
  (void)irq;
  (void)param;
  if (listener() && write(master, &c, 1) != 1) { /* full: dropped, as on a line nobody reads */
  }
}

static void on_xon(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq, (void)value, (void)param;
  xon = 1;
}

static void on_xoff(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq, (void)value, (void)param;
  xon = 0;
}

/* Every 100 us of simulated time: move what the host wrote into the USART's receive FIFO. */
static avr_cycle_count_t poll_input(struct avr_t *avr, avr_cycle_count_t when, void *param) {
  int k;
  (void)param;
  for (k = 0; k < 16 && xon; k++) {
    uint8_t c;
    if (read(master, &c, 1) != 1) break;
    avr_raise_irq(uart_in, c);
  }
  return when + avr_usec_to_cycles(avr, 100);
}

int main(int argc, char **argv) {
  elf_firmware_t fw;
  avr_t *avr;
  int state = cpu_Running;
  const char *mcu = argc > 2 ? argv[2] : "atmega2560";
  unsigned long hz = argc > 3 ? strtoul(argv[3], 0, 10) : 16000000ul;
  uint32_t ioctl_irq = AVR_IOCTL_UART_GETIRQ('0');
  if (argc < 2) {
    fprintf(stderr, "usage: simavr_pty FIRMWARE.elf [MCU [HZ]]\n");
    return 2;
  }
  memset(&fw, 0, sizeof fw);
  if (elf_read_firmware(argv[1], &fw) != 0) {
    fprintf(stderr, "simavr_pty: cannot read %s\n", argv[1]);
    return 2;
  }
  avr = avr_make_mcu_by_name(mcu);
  if (!avr) {
    fprintf(stderr, "simavr_pty: unknown MCU %s\n", mcu);
    return 2;
  }
  avr_init(avr);
  avr->frequency = (uint32_t)hz;
  avr_load_firmware(avr, &fw);
  master = posix_openpt(O_RDWR | O_NOCTTY);
  if (master < 0 || grantpt(master) != 0 || unlockpt(master) != 0) {
    perror("simavr_pty: pty");
    return 1;
  }
  { /* raw (no echo of what the MCU sends back into its receiver), set once on the slave side;
     * closing it again also makes the master report a hang-up until a host opens the pty */
    struct termios t;
    int slave = open(ptsname(master), O_RDWR | O_NOCTTY);
    if (slave < 0 || tcgetattr(slave, &t) != 0) {
      perror("simavr_pty: pty slave");
      return 1;
    }
    cfmakeraw(&t);
    tcsetattr(slave, TCSANOW, &t);
    close(slave);
  }
  fcntl(master, F_SETFL, fcntl(master, F_GETFL) | O_NONBLOCK);
  uart_in = avr_io_getirq(avr, ioctl_irq, UART_IRQ_INPUT);
  avr_irq_register_notify(avr_io_getirq(avr, ioctl_irq, UART_IRQ_OUTPUT), on_output, 0);
  avr_irq_register_notify(avr_io_getirq(avr, ioctl_irq, UART_IRQ_OUT_XON), on_xon, 0);
  avr_irq_register_notify(avr_io_getirq(avr, ioctl_irq, UART_IRQ_OUT_XOFF), on_xoff, 0);
  {
    uint32_t flags = 0; /* no console echo of the UART */
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)AVR_UART_FLAG_STDIO;
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  }
  avr_cycle_timer_register_usec(avr, 100, poll_input, 0);
  printf("pty %s\n", ptsname(master));
  fflush(stdout);
  while (state != cpu_Done && state != cpu_Crashed) state = avr_run(avr);
  fprintf(stderr, "simavr_pty: firmware %s\n", state == cpu_Crashed ? "crashed" : "stopped");
  return state == cpu_Crashed ? 1 : 0;
}
