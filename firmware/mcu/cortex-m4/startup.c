/* Minimal Cortex-M4F startup for the QEMU mps2-an386 board: vector table, reset handler (.data
 * copy, .bss clear, FPU on), default handlers. No C library start-up code is linked. */
#include <stdint.h>

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);

void Reset_Handler(void);
void Default_Handler(void);
void NMI_Handler(void) __attribute__((weak, alias("Default_Handler")));
void HardFault_Handler(void) __attribute__((weak, alias("Default_Handler")));
void MemManage_Handler(void) __attribute__((weak, alias("Default_Handler")));
void BusFault_Handler(void) __attribute__((weak, alias("Default_Handler")));
void UsageFault_Handler(void) __attribute__((weak, alias("Default_Handler")));
void SVC_Handler(void) __attribute__((weak, alias("Default_Handler")));
void PendSV_Handler(void) __attribute__((weak, alias("Default_Handler")));
void SysTick_Handler(void) __attribute__((weak, alias("Default_Handler")));
void UART0_RX_Handler(void) __attribute__((weak, alias("Default_Handler")));
void UART0_TX_Handler(void) __attribute__((weak, alias("Default_Handler")));

typedef void (*vector_t)(void);

/* 16 system exceptions, then the board's interrupts (mps2-an386: UART0 RX = 0, TX = 1). The
 * first word is the initial stack pointer, which the core loads on reset. */
__attribute__((section(".isr_vector"), used)) const vector_t vectors[16 + 32] = {
    (vector_t)(uintptr_t)&_estack,
    Reset_Handler,
    NMI_Handler,
    HardFault_Handler,
    MemManage_Handler,
    BusFault_Handler,
    UsageFault_Handler,
    0, 0, 0, 0,
    SVC_Handler,
    0, /* debug monitor */
    0,
    PendSV_Handler,
    SysTick_Handler,
    UART0_RX_Handler, /* IRQ 0 */
    UART0_TX_Handler, /* IRQ 1 */
};

#define SCB_CPACR (*(volatile uint32_t *)0xE000ED88u)

void Reset_Handler(void) {
  uint32_t *src = &_sidata, *dst = &_sdata;
  while (dst < &_edata) *dst++ = *src++;
  for (dst = &_sbss; dst < &_ebss;) *dst++ = 0;
  SCB_CPACR |= 0xFu << 20; /* full access to CP10/CP11, the single-precision FPU */
  __asm volatile("dsb\n\tisb" ::: "memory");
  main();
  for (;;) __asm volatile("wfi");
}

/* A fault or an unexpected interrupt parks the core: the host sees the link go quiet. */
void Default_Handler(void) {
  for (;;) __asm volatile("wfi");
}
