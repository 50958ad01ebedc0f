/* What the startup code (startup.c) offers the images: the stack watermark and SysTick. */
#pragma once

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Stack: a region at the start of RAM (mps2_an500.ld), painted before main(); an overflow runs
 * off the bottom of RAM into a bus fault instead of into .data/.bss. */
uint32_t m7_stack_size_bytes(void);
uint32_t m7_stack_peak_bytes(void); /* deepest use so far: bytes below the top not still painted */

/* The end of the reset handler: m7_exit(main()). Weak, SYS_EXIT_EXTENDED by default. */
__attribute__((noreturn)) void m7_exit(int status);

/* SysTick as a free-running 24-bit down counter on the processor clock (no interrupt). */
#define M7_SYSTICK_CSR (*(volatile uint32_t*)0xE000E010u)
#define M7_SYSTICK_RVR (*(volatile uint32_t*)0xE000E014u)
#define M7_SYSTICK_CVR (*(volatile uint32_t*)0xE000E018u)
#define M7_SYSTICK_MASK 0x00FFFFFFu

static inline void m7_systick_start(void) {
  M7_SYSTICK_CSR = 0u;
  M7_SYSTICK_RVR = M7_SYSTICK_MASK;
  M7_SYSTICK_CVR = 0u;
  M7_SYSTICK_CSR = 0x5u; /* ENABLE | CLKSOURCE = processor clock */
}
static inline uint32_t m7_systick_now(void) { return M7_SYSTICK_CVR; }
/* Ticks from `start` to `end` (two m7_systick_now() values), valid below 2^24 ticks. */
static inline uint32_t m7_systick_elapsed(uint32_t start, uint32_t end) {
  return (start - end) & M7_SYSTICK_MASK;
}
/* A loop of exactly 2 instructions per iteration (subs, bne), for calibrating ticks per instruction. */
static inline void m7_spin(uint32_t iterations) {
  __asm__ volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(iterations) : : "cc");
}

#ifdef __cplusplus
}
#endif
