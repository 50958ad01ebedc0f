# Bare-metal Cortex-M7 (hard-float FPv5-D16) with newlib nano; images run under QEMU's mps2-an500.
#   cmake --preset cortex-m7 && cmake --build --preset cortex-m7 && ctest --preset cortex-m7
set(CMAKE_SYSTEM_NAME Generic)
set(CMAKE_SYSTEM_PROCESSOR cortex-m7)

set(CMAKE_C_COMPILER arm-none-eabi-gcc)
set(CMAKE_CXX_COMPILER arm-none-eabi-g++)
set(CMAKE_ASM_COMPILER arm-none-eabi-gcc)
set(CMAKE_OBJCOPY arm-none-eabi-objcopy CACHE FILEPATH "")
set(CMAKE_SIZE arm-none-eabi-size CACHE FILEPATH "")
set(CMAKE_NM arm-none-eabi-nm CACHE FILEPATH "")

# Link-time optimization for every target: the step inlines across the core's files
# (measured when introduced: 4608 instead of 5100 instructions for the cycled K = 11 worst step, and
# 10 KiB less code).
set(CMAKE_INTERPROCEDURAL_OPTIMIZATION ON)

# No OS to link a test executable against: compiler checks build a static library instead.
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY)

# Passing -DCMAKE_CXX_FLAGS replaces these (CMake's _INIT rule): repeat the CPU flags then.
# -fno-math-errno: sqrtf becomes the vsqrt instruction alone (the core never reads errno).
# -g: debug info only (the code is the same), for a debugger and profile_step.py.
set(ILVS_M7_CPU_FLAGS "-mcpu=cortex-m7 -mthumb -mfpu=fpv5-d16 -mfloat-abi=hard")
set(CMAKE_C_FLAGS_INIT "${ILVS_M7_CPU_FLAGS} -g -ffunction-sections -fdata-sections -fno-math-errno")
set(CMAKE_CXX_FLAGS_INIT "${ILVS_M7_CPU_FLAGS} -g -ffunction-sections -fdata-sections -fno-math-errno -fno-exceptions \
-fno-rtti -fno-threadsafe-statics")
set(CMAKE_ASM_FLAGS_INIT "${ILVS_M7_CPU_FLAGS}")
# Semihosting libc (rdimon) for the images' output and exit code; the images bring their own startup.
set(CMAKE_EXE_LINKER_FLAGS_INIT "--specs=nano.specs --specs=rdimon.specs -nostartfiles -Wl,--gc-sections")

# `add_test(NAME x COMMAND <image target>)` runs the image under QEMU; the image's exit() is the status.
set(CMAKE_CROSSCOMPILING_EMULATOR
    qemu-system-arm -M mps2-an500 -nographic -monitor none -semihosting-config enable=on,target=native -kernel)

# Programs from the host; headers (Eigen) and CMake packages from the host too, they are target-neutral.
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE BOTH)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE BOTH)
