#include "semihosting.h"

enum {
  kSysWrite0 = 0x04,
  kSysExitExtended = 0x20,
  kAdpStoppedApplicationExit = 0x20026,
};

static uint32_t sh_call(uint32_t op, const void* arg) {
  register uint32_t r0 __asm__("r0") = op;
  register const void* r1 __asm__("r1") = arg;
  __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
  return r0;
}

void sh_write0(const char* text) { sh_call(kSysWrite0, text); }

void sh_write_u32(uint32_t value) {
  char text[11];
  int at = 10;
  text[at] = '\0';
  do {
    text[--at] = (char)('0' + value % 10u);
    value /= 10u;
  } while (value != 0u);
  sh_write0(&text[at]);
}

void sh_write_i32(int32_t value) {
  if (value < 0) {
    sh_write0("-");
    sh_write_u32(0u - (uint32_t)value);
  } else {
    sh_write_u32((uint32_t)value);
  }
}

void sh_write_hex(uint32_t value) {
  char text[11] = "0x";
  for (int i = 0; i < 8; ++i) text[2 + i] = "0123456789ABCDEF"[(value >> (28 - 4 * i)) & 0xFu];
  text[10] = '\0';
  sh_write0(text);
}

void sh_write_fixed(double value, int decimals) {
  if (value != value) {
    sh_write0("nan");
    return;
  }
  if (value < 0) {
    sh_write0("-");
    value = -value;
  }
  if (value > 4.0e9) {
    sh_write0(value > 1.0e308 ? "inf" : "(out of range)");
    return;
  }
  if (decimals > 9) decimals = 9;
  uint32_t scale = 1;
  for (int i = 0; i < decimals && i < 9; ++i) scale *= 10u;
  /* Integer and fraction rounded together, so 0.9999996 at 6 decimals prints 1.000000. */
  const double scaled = value * scale + 0.5;
  const uint32_t whole = (uint32_t)(scaled / scale);
  uint32_t fraction = (uint32_t)(scaled - (double)whole * scale);
  if (fraction >= scale) fraction = scale - 1u;
  sh_write_u32(whole);
  if (decimals <= 0) return;
  char text[11];
  text[decimals] = '\0';
  for (int i = decimals - 1; i >= 0; --i) {
    text[i] = (char)('0' + fraction % 10u);
    fraction /= 10u;
  }
  sh_write0(".");
  sh_write0(text);
}

void sh_exit(int code) {
  const uint32_t block[2] = {kAdpStoppedApplicationExit, (uint32_t)code};
  sh_call(kSysExitExtended, block);
  for (;;) {
  }
}
