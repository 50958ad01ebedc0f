/* Arm MPS2 AN500 (Cortex-M7) as QEMU's mps2-an500 models it: 4 MiB at 0x0 (code, read-only data,
 * the .data image, the link key slot), 4 MiB at 0x20000000. RAM from its start: stack (so an
 * overflow faults below RAM instead of corrupting data), .data, .bss, .measure, heap.
 * Sizes: --defsym=__stack_size=N, --defsym=__heap_size=N (0 in the control image). */
MEMORY
{
  FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

__stack_size = DEFINED(__stack_size) ? __stack_size : 8K;
__heap_size = DEFINED(__heap_size) ? __heap_size : 0;

ENTRY(Reset_Handler)

SECTIONS
{
  .vectors :
  {
    KEEP(*(.vectors))
  } > FLASH

  .text :
  {
    *(.text .text.* .gnu.linkonce.t.*)
    *(.glue_7) *(.glue_7t) *(.vfp11_veneer) *(.v4_bx)
    KEEP(*(.init)) KEEP(*(.fini))
  } > FLASH

  /* Recorded test data, reported apart from code and model tables: the replayed frames and the
   * K = 11 timing tables. Matched before .rodata, so they are not counted there. */
  .replay_data :
  {
    __replay_data_start = .;
    *(.rodata.*kSimilarStartFrames*)
    *(.rodata.*kIlvsPlusSpeedStepFrames*)
    *(.test_data .test_data.*)
    __replay_data_end = .;
  } > FLASH

  .rodata :
  {
    *(.rodata .rodata.* .gnu.linkonce.r.*)
  } > FLASH

  .ARM.extab : { *(.ARM.extab* .gnu.linkonce.armextab.*) } > FLASH
  .ARM.exidx :
  {
    __exidx_start = .;
    *(.ARM.exidx* .gnu.linkonce.armexidx.*)
    __exidx_end = .;
  } > FLASH

  .preinit_array :
  {
    PROVIDE_HIDDEN(__preinit_array_start = .);
    KEEP(*(.preinit_array*))
    PROVIDE_HIDDEN(__preinit_array_end = .);
  } > FLASH
  .init_array :
  {
    PROVIDE_HIDDEN(__init_array_start = .);
    KEEP(*(SORT(.init_array.*)))
    KEEP(*(.init_array*))
    PROVIDE_HIDDEN(__init_array_end = .);
  } > FLASH
  .fini_array :
  {
    PROVIDE_HIDDEN(__fini_array_start = .);
    KEEP(*(SORT(.fini_array.*)))
    KEEP(*(.fini_array*))
    PROVIDE_HIDDEN(__fini_array_end = .);
  } > FLASH

  .stack (NOLOAD) : ALIGN(8)
  {
    __stack_bottom = .;
    . += __stack_size;
    . = ALIGN(8);
    __stack_top = .;
  } > RAM

  .data : ALIGN(4)
  {
    __data_start = .;
    *(.data .data.* .gnu.linkonce.d.*)
    . = ALIGN(4);
    __data_end = .;
  } > RAM AT > FLASH
  __data_load = LOADADDR(.data);

  /* The link key slot, after everything else in flash and in a section of its own, so that
   * provisioning writes these 32 bytes and nothing else (on a part with erasable flash it would
   * take an erase sector of its own): the AES-128 key (16), the boot seed (8, LE), the marker
   * "ILK1" (4), the CRC-32 of the 28 bytes before it (4, LE). Erased (0xFF) as built;
   * provision_key.py writes it into a copy of the ELF (objcopy --update-section). Read by
   * control_main.cpp (readKeySlot): erased or invalid means no key. */
  .ilvs_key_slot : ALIGN(32)
  {
    __ilvs_key_slot_start = .;
    LONG(0xFFFFFFFF) LONG(0xFFFFFFFF) LONG(0xFFFFFFFF) LONG(0xFFFFFFFF)
    LONG(0xFFFFFFFF) LONG(0xFFFFFFFF) LONG(0xFFFFFFFF) LONG(0xFFFFFFFF)
    __ilvs_key_slot_end = .;
  } > FLASH
  ASSERT(__ilvs_key_slot_end - __ilvs_key_slot_start == 32, "the key slot is 32 bytes")

  /* .bss and .measure (timing buffers of the control image) are zeroed together at reset. */
  .bss (NOLOAD) : ALIGN(4)
  {
    __bss_start = .;
    *(.bss .bss.* .gnu.linkonce.b.*)
    *(COMMON)
    . = ALIGN(4);
  } > RAM
  .measure (NOLOAD) : ALIGN(4)
  {
    *(.measure .measure.*)
    . = ALIGN(4);
    __bss_end = .;
  } > RAM

  .heap (NOLOAD) : ALIGN(8)
  {
    __heap_start = .;
    . += __heap_size;
    __heap_end = .;
  } > RAM
  end = __heap_start;
  PROVIDE(__end__ = __heap_start);

  .ARM.attributes 0 : { *(.ARM.attributes) }
}
