/* Direct ARM semihosting calls (bkpt 0xAB) and tiny number formatting: output and exit status
 * without newlib's stdio, usable from the fault handlers and from the control image. */
#pragma once

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

void sh_write0(const char* text);                /* SYS_WRITE0: a NUL-terminated string */
void sh_write_u32(uint32_t value);               /* decimal */
void sh_write_i32(int32_t value);
void sh_write_hex(uint32_t value);               /* 0x%08X */
void sh_write_fixed(double value, int decimals); /* [-]integer.fraction, rounded; "nan"/"inf" */
/* SYS_EXIT_EXTENDED: QEMU exits with `code` as its status. */
__attribute__((noreturn)) void sh_exit(int code);

#ifdef __cplusplus
}
#endif
