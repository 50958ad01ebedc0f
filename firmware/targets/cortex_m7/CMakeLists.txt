# Bare-metal Cortex-M7 images, run under QEMU (mps2-an500):
#   ilvs-m7-tests.elf    checks of the core on the target (printf over semihosting); exit = failures
#   ilvs-m7-control.elf  CanNode + default model + FlashReplayBus, no stdio/heap; steps timed
# Added by the top level for the cortex-m7 preset (cmake --preset cortex-m7), which has the core's targets.

if(NOT CMAKE_SYSTEM_PROCESSOR STREQUAL "cortex-m7")
  message(FATAL_ERROR "firmware/targets/cortex_m7 needs toolchain/arm-none-eabi-cortex-m7.cmake")
endif()

get_filename_component(ILVS_M7_FIRMWARE_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../.. ABSOLUTE)
set(ILVS_M7_LINKER_SCRIPT ${CMAKE_CURRENT_SOURCE_DIR}/mps2_an500.ld)

# The core, the protocol, the default model and the replay: the top level's targets.
set(ILVS_M7_CORE ilvs::core ilvs::default_model)
set(ILVS_M7_REPLAY ilvs::port_replay)

# Startup and semihosting: objects, so the vector table is always linked. The semihosting
# reporters are instrumentation, never timed: optimized for size (as control_main.cpp's harness).
add_library(ilvs_m7_startup OBJECT startup.c semihosting.c)
target_include_directories(ilvs_m7_startup PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
set_source_files_properties(semihosting.c PROPERTIES COMPILE_OPTIONS -Os)

# ilvs_m7_image(<name> <source> STACK <bytes> HEAP <bytes> [LINK_OPTIONS ...])
function(ilvs_m7_image name source)
  cmake_parse_arguments(arg "" "STACK;HEAP" "LINK_OPTIONS" ${ARGN})
  add_executable(${name} ${source})
  set_target_properties(${name} PROPERTIES SUFFIX .elf LINK_DEPENDS ${ILVS_M7_LINKER_SCRIPT})
  target_link_libraries(${name} PRIVATE ilvs_m7_startup ${ILVS_M7_REPLAY} ${ILVS_M7_CORE})
  target_include_directories(${name} PRIVATE ${ILVS_M7_FIRMWARE_DIR})
  target_link_options(${name} PRIVATE -T${ILVS_M7_LINKER_SCRIPT} -Wl,--defsym=__stack_size=${arg_STACK}
                      -Wl,--defsym=__heap_size=${arg_HEAP} -Wl,-Map=$<TARGET_FILE:${name}>.map ${arg_LINK_OPTIONS})
endfunction()

ilvs_m7_image(ilvs-m7-tests tests_main.cpp STACK 16384 HEAP 16384 LINK_OPTIONS -u _printf_float)
# 6 KiB: ILVS+ (its two filters and the 12-D GMR) reaches ~4.1 KiB; 4 KiB held the paper's GMR.
ilvs_m7_image(ilvs-m7-control control_main.cpp STACK 6144 HEAP 0)

# The images run under the toolchain's CMAKE_CROSSCOMPILING_EMULATOR (QEMU); the exit status is theirs.
add_test(NAME cortex_m7.tests COMMAND ilvs-m7-tests)
add_test(NAME cortex_m7.control_replay COMMAND ilvs-m7-control)
# Sizes, stack, the no-heap check and the instruction counts (-icount); fails if the control
# image links an allocator.
add_test(NAME cortex_m7.report COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/report.sh $<TARGET_FILE_DIR:ilvs-m7-control>)
set_tests_properties(cortex_m7.tests cortex_m7.control_replay cortex_m7.report PROPERTIES TIMEOUT 300)
