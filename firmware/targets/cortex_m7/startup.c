/* Vector table, reset and fault handlers for the Cortex-M7 images (mps2-an500 under QEMU). */
#include <stdint.h>
#include <string.h>

#include "cortex_m7.h"
#include "semihosting.h"

extern uint32_t __stack_bottom[], __stack_top[];
extern uint32_t __data_load[], __data_start[], __data_end[];
extern uint32_t __bss_start[], __bss_end[];
extern void __libc_init_array(void);
extern int main(void);
/* librdimon's stdio set-up; absent (null) in images linked without it. */
extern void initialise_monitor_handles(void) __attribute__((weak));

/* How main()'s status leaves: SYS_EXIT_EXTENDED directly, unless the image defines m7_exit (the
 * tests image calls exit() to flush stdio; in a stdio-free image newlib's exit() would drag
 * stdio and malloc in through librdimon's _exit). */
__attribute__((weak, noreturn)) void m7_exit(int status) { sh_exit(status); }

#define M7_PAINT 0xA5A5A5A5u

void Reset_Handler(void);
void Fault_Handler(void);
__attribute__((noreturn, used)) void m7_reset_c(void);
__attribute__((noreturn, used)) void m7_fault_report(const uint32_t* frame, uint32_t exc_return);

/* First instruction: enable CP10/CP11 (CPACR bits 20-23) before any compiler-generated FP code. */
__attribute__((naked)) void Reset_Handler(void) {
  __asm__ volatile(
      "ldr r0, =0xE000ED88\n\t"
      "ldr r1, [r0]\n\t"
      "orr r1, r1, #0x00F00000\n\t"
      "str r1, [r0]\n\t"
      "dsb\n\t"
      "isb\n\t"
      "b m7_reset_c\n\t");
}

void m7_reset_c(void) {
  uint32_t sp;
  __asm__ volatile("mov %0, sp" : "=r"(sp));
  /* Paint the stack below this frame (volatile: kept as a plain loop, before memset exists). */
  for (volatile uint32_t* p = __stack_bottom; (uint32_t)p < sp - 64u; ++p) *p = M7_PAINT;
  memcpy(__data_start, __data_load, (size_t)((char*)__data_end - (char*)__data_start));
  memset(__bss_start, 0, (size_t)((char*)__bss_end - (char*)__bss_start));
  if (initialise_monitor_handles) initialise_monitor_handles();
  __libc_init_array();
  m7_exit(main());
}

uint32_t m7_stack_size_bytes(void) { return (uint32_t)((char*)__stack_top - (char*)__stack_bottom); }

uint32_t m7_stack_peak_bytes(void) {
  const volatile uint32_t* p = __stack_bottom;
  while (p < __stack_top && *p == M7_PAINT) ++p;
  return (uint32_t)((const char*)__stack_top - (const char*)p);
}

/* Every other exception: report what and where over semihosting, exit 128 + exception number. */
__attribute__((naked)) void Fault_Handler(void) {
  __asm__ volatile(
      "tst lr, #4\n\t"
      "ite eq\n\t"
      "mrseq r0, msp\n\t"
      "mrsne r0, psp\n\t"
      "mov r1, lr\n\t"
      "b m7_fault_report\n\t");
}

void m7_fault_report(const uint32_t* frame, uint32_t exc_return) {
  uint32_t ipsr;
  __asm__ volatile("mrs %0, ipsr" : "=r"(ipsr));
  const uint32_t exception = ipsr & 0x1FFu;
  sh_write0("\nilvs-m7: fault: exception ");
  sh_write_u32(exception);
  sh_write0(" PC ");
  sh_write_hex(frame[6]);
  sh_write0(" LR ");
  sh_write_hex(frame[5]);
  sh_write0(" EXC_RETURN ");
  sh_write_hex(exc_return);
  sh_write0(" CFSR ");
  sh_write_hex(*(volatile uint32_t*)0xE000ED28u);
  sh_write0(" HFSR ");
  sh_write_hex(*(volatile uint32_t*)0xE000ED2Cu);
  sh_write0(" MMFAR ");
  sh_write_hex(*(volatile uint32_t*)0xE000ED34u);
  sh_write0(" BFAR ");
  sh_write_hex(*(volatile uint32_t*)0xE000ED38u);
  sh_write0("\n");
  sh_exit(128 + (int)(exception & 0x7Fu));
}

/* A pure virtual call: report it without libstdc++'s verbose terminate handler (it allocates). */
void __cxa_pure_virtual(void) {
  sh_write0("\nilvs-m7: pure virtual call\n");
  sh_exit(127);
}

/* __libc_init_array calls these; crti/crtn are not linked (-nostartfiles). */
void _init(void) {}
void _fini(void) {}

/* Initial SP, then the 15 system exceptions and 64 external interrupts (more than AN500 uses). */
typedef void (*m7_handler)(void);
struct m7_vector_table {
  uint32_t* initial_sp;
  m7_handler system[15];
  m7_handler irq[64];
};
#define M7_F4 Fault_Handler, Fault_Handler, Fault_Handler, Fault_Handler
#define M7_F16 M7_F4, M7_F4, M7_F4, M7_F4
__attribute__((section(".vectors"), used)) const struct m7_vector_table m7_vectors = {
    __stack_top,
    {
        Reset_Handler,
        Fault_Handler, /* NMI */
        Fault_Handler, /* HardFault */
        Fault_Handler, /* MemManage */
        Fault_Handler, /* BusFault */
        Fault_Handler, /* UsageFault */
        0, 0, 0, 0,
        Fault_Handler, /* SVCall */
        Fault_Handler, /* DebugMonitor */
        0,
        Fault_Handler, /* PendSV */
        Fault_Handler, /* SysTick (never enabled with TICKINT) */
    },
    {M7_F16, M7_F16, M7_F16, M7_F16},
};
