/* Entry point of the library's unit tests (tests/test_rosfuse.c, its main renamed test_main) on the
 * Cortex-M4F under QEMU: stdio and the exit status go to the host through semihosting
 * (newlib's rdimon). Test programs may use the heap; the library still does not. */
#include <stdlib.h>

extern void initialise_monitor_handles(void);
int test_main(void);

int main(void) {
  initialise_monitor_handles();
  exit(test_main());
}
