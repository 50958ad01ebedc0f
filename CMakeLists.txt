cmake_minimum_required(VERSION 3.22)

# ccache, where installed (toolchain/install-deps.sh): a re-run, a clone elsewhere included,
# compiles only what changed. Paths under the source folder are hashed relative to it
# (CCACHE_BASEDIR), and the build folder is not hashed, so two clones share the cache.
option(ILVS_CCACHE "Compile through ccache when it is installed" ON)
if(ILVS_CCACHE AND NOT CMAKE_CXX_COMPILER_LAUNCHER)
  find_program(ILVS_CCACHE_PROGRAM ccache)
  if(ILVS_CCACHE_PROGRAM)
    set(ilvs_launcher ${CMAKE_COMMAND} -E env CCACHE_BASEDIR=${CMAKE_SOURCE_DIR} CCACHE_NOHASHDIR=true
                      CCACHE_SLOPPINESS=pch_defines,time_macros CCACHE_MAXSIZE=20G ${ILVS_CCACHE_PROGRAM})
    set(CMAKE_C_COMPILER_LAUNCHER ${ilvs_launcher})
    set(CMAKE_CXX_COMPILER_LAUNCHER ${ilvs_launcher})
  endif()
endif()

project(ilvs VERSION 0.1.0 LANGUAGES C CXX)

# Host builds get the tools, tests and benchmarks; a cross build of the firmware turns this off
# and may keep the firmware's own tests (the aarch64 preset runs them under qemu-user).
option(ILVS_BUILD_HOST "Build host tools, hostsim, tests and benchmarks" ON)
option(ILVS_BUILD_FIRMWARE_TESTS "Build the firmware, protocol and port tests (also in cross builds)" ${ILVS_BUILD_HOST})
# Benchmarks print figures and are never run by CTest: the asan preset leaves them out.
option(ILVS_BUILD_BENCHMARKS "Build the benchmarks (bench-firmware, bench-export, bench-camera)" ${ILVS_BUILD_HOST})
# The HIL VM tests (tests/hil/) and the tool only they run (ilvs-fault-proxy); the asan preset,
# which does not run them, leaves both out.
option(ILVS_BUILD_HIL "Build the HIL VM tests and ilvs-fault-proxy" ${ILVS_BUILD_HOST})
# libFuzzer harnesses, run by CTest for a bounded time (clang only; the fuzz preset, docs/fuzzing.md).
option(ILVS_BUILD_FUZZERS "Build the libFuzzer harnesses in tests/fuzz and register them in CTest" OFF)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

# Python interpreter that sees Debian's python3-* packages (canmatrix, numpy, sklearn).
set(ILVS_DEBIAN_PYTHON /usr/bin/python3 CACHE FILEPATH "Python with Debian's python3-* packages")

find_package(Eigen3 3.3 REQUIRED NO_MODULE)

add_compile_options(-Wall -Wextra -Wpedantic)

if(ILVS_BUILD_FIRMWARE_TESTS)
  enable_testing()
endif()
if(ILVS_BUILD_FIRMWARE_TESTS AND NOT ILVS_BUILD_HOST)
  # Cross builds: GoogleTest from Debian's sources, built with the cross compiler.
  add_subdirectory(/usr/src/googletest ${CMAKE_BINARY_DIR}/googletest EXCLUDE_FROM_ALL)
  foreach(lib gtest gtest_main gmock)
    if(NOT TARGET GTest::${lib})
      add_library(GTest::${lib} ALIAS ${lib})
    endif()
  endforeach()
endif()
if(ILVS_BUILD_HOST)
  find_package(GTest REQUIRED)
  if(ILVS_BUILD_BENCHMARKS)
    find_package(benchmark REQUIRED)
  endif()
  find_package(nlohmann_json 3 REQUIRED)
  find_package(CLI11 REQUIRED)
  find_package(OpenSSL REQUIRED)  # SHA-256 of the training data
  find_package(Simbody REQUIRED)
  find_package(urdfdom REQUIRED)
  find_package(apriltag REQUIRED)
  find_package(tomlplusplus REQUIRED)
  # ViSP: the peer controller and the cross-checks (host only; never in the firmware). Its package
  # config appends -fopenmp and -fPIC to CMAKE_CXX_FLAGS and resets the C++ standard's settings for
  # everything configured after it (-fopenmp had Eigen run our EM's products on OpenMP threads, some
  # 30 times slower on 2 cores): found in a function, whose scope keeps all that; only the
  # libraries and the include folders come out.
  function(ilvs_find_visp)
    find_package(VISP QUIET COMPONENTS visp_core visp_vs visp_visual_features visp_detection)
    foreach(var VISP_FOUND VISP_VERSION VISP_LIBRARIES VISP_INCLUDE_DIRS)
      set(${var} "${${var}}" PARENT_SCOPE)
    endforeach()
  endfunction()
  ilvs_find_visp()
  if(NOT VISP_FOUND)
    message(FATAL_ERROR "ViSP 3.5 (Debian's libvisp-dev, with its CMake package) is missing: "
                        "install it with `bash toolchain/install-deps.sh`")
  endif()
endif()

add_subdirectory(firmware)

if(ILVS_BUILD_HOST)
  add_subdirectory(hostsim)
  add_subdirectory(model_export)
  add_subdirectory(tests)
elseif(ILVS_BUILD_FIRMWARE_TESTS)
  include(hostsim/kinematic/plant.cmake)
  add_subdirectory(tests/protocol)
  add_subdirectory(tests/port)
  add_subdirectory(tests/firmware)
endif()

if(ILVS_BUILD_FUZZERS)
  enable_testing()
  add_subdirectory(tests/fuzz)
endif()

# Bare-metal Cortex-M7: startup, linker script, the test and control images (toolchain/arm-none-eabi-cortex-m7.cmake).
if(CMAKE_SYSTEM_PROCESSOR STREQUAL "cortex-m7")
  enable_testing()
  add_subdirectory(firmware/targets/cortex_m7)
endif()
