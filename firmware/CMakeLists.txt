# Firmware core: C++17, no heap, no exceptions, no RTTI, no OS calls.
option(ILVS_SCALAR_DOUBLE "Build the firmware core with double instead of float (numerical checks)" OFF)

set(ILVS_CORE_SOURCES
  src/limits.cpp
  src/control_law.cpp
  src/supervisor.cpp
  src/controller.cpp
  src/model.cpp
  src/can_node.cpp
)
list(TRANSFORM ILVS_CORE_SOURCES PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/)
# Visible to ilvs_add_core() wherever it is called from (tests build variants of the core).
set(ILVS_CORE_SOURCES ${ILVS_CORE_SOURCES} CACHE INTERNAL "firmware core sources")
set(ILVS_CORE_FLAGS -fno-exceptions -fno-rtti CACHE INTERNAL "firmware core compile flags")

# The CAN protocol: one definition shared by the firmware and every host-side peer.
add_library(ilvs_protocol STATIC src/protocol/can_protocol.cpp src/protocol/aes_cmac.cpp src/protocol/authentication.cpp)
target_include_directories(ilvs_protocol PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(ilvs_protocol PUBLIC Eigen3::Eigen)
target_compile_options(ilvs_protocol PRIVATE ${ILVS_CORE_FLAGS})
target_compile_definitions(ilvs_protocol PUBLIC EIGEN_MAX_STATIC_ALIGN_BYTES=0)
add_library(ilvs::protocol ALIAS ilvs_protocol)
# AES on the Cortex-M7 image: the lookup table, which its memory reads in the same time whatever
# the index (the image leaves the data cache off; see aes_cmac.hpp and docs/protocol.md). Every
# other target has a data cache: the bit planes.
if(CMAKE_SYSTEM_PROCESSOR STREQUAL "cortex-m7")
  target_compile_definitions(ilvs_protocol PUBLIC ILVS_AES_LOOKUP_TABLE)
endif()

# ilvs_add_core(<target> [DOUBLE] [DEFINITIONS ...] [OPTIONS ...]): the one firmware core, built
# for a purpose (float product build, double-precision check build, allocation-check build).
function(ilvs_add_core target)
  cmake_parse_arguments(arg "DOUBLE" "" "DEFINITIONS;OPTIONS" ${ARGN})
  add_library(${target} STATIC ${ILVS_CORE_SOURCES})
  target_include_directories(${target} PUBLIC
    ${CMAKE_CURRENT_FUNCTION_LIST_DIR}/include ${CMAKE_CURRENT_FUNCTION_LIST_DIR})
  target_link_libraries(${target} PUBLIC Eigen3::Eigen ilvs::protocol)
  target_compile_options(${target} PRIVATE ${ILVS_CORE_FLAGS} ${arg_OPTIONS})
  # Fixed-size Eigen only; unaligned storage keeps the tables and structs free of alignment rules.
  target_compile_definitions(${target} PUBLIC EIGEN_MAX_STATIC_ALIGN_BYTES=0 ${arg_DEFINITIONS})
  if(arg_DOUBLE)
    target_compile_definitions(${target} PUBLIC ILVS_SCALAR_DOUBLE)
  endif()
endfunction()

if(ILVS_SCALAR_DOUBLE)
  ilvs_add_core(ilvs_core DOUBLE)
else()
  ilvs_add_core(ilvs_core)
endif()
add_library(ilvs::core ALIAS ilvs_core)

# The default model: model/default_model.json, compiled by `ilvs-export compile` into
# model/default_model_tables.hpp (checked in, so cross builds need no host tool). Host builds
# regenerate the header from the JSON whenever it changes and compile that one; the test
# model_export.default_model_reproducible checks that the checked-in header is the same.
add_library(ilvs_default_model STATIC model/default_model.cpp)
target_link_libraries(ilvs_default_model PUBLIC ilvs::core)
target_compile_options(ilvs_default_model PRIVATE ${ILVS_CORE_FLAGS})
add_library(ilvs::default_model ALIAS ilvs_default_model)
if(ILVS_BUILD_HOST)
  set(ILVS_GENERATED_DIR ${CMAKE_BINARY_DIR}/generated CACHE INTERNAL "generated headers")
  # The model compiled in: the checked-in one unless a build asks for another (the main job
  # compiles the model it has just trained).
  set(ILVS_MODEL_JSON ${CMAKE_CURRENT_SOURCE_DIR}/model/default_model.json CACHE FILEPATH "model file compiled into the firmware")
  set(ILVS_DEFAULT_MODEL_JSON ${ILVS_MODEL_JSON} CACHE INTERNAL "model file compiled in")
  set(ILVS_DEFAULT_MODEL_HEADER ${ILVS_GENERATED_DIR}/model/default_model_tables.hpp CACHE INTERNAL "generated default model")
  add_custom_command(
    OUTPUT ${ILVS_DEFAULT_MODEL_HEADER}
    COMMAND ilvs-export compile ${ILVS_DEFAULT_MODEL_JSON} -o ${ILVS_DEFAULT_MODEL_HEADER} --name default_model
    DEPENDS ${ILVS_DEFAULT_MODEL_JSON} ilvs-export
    COMMENT "Compiling the default model tables from model/default_model.json")
  add_custom_target(ilvs_default_model_tables DEPENDS ${ILVS_DEFAULT_MODEL_HEADER})
  add_dependencies(ilvs_default_model ilvs_default_model_tables)
  target_include_directories(ilvs_default_model BEFORE PRIVATE ${ILVS_GENERATED_DIR})
endif()

# Bus and clock interfaces plus the in-process loopback bus (no OS calls either).
add_library(ilvs_port INTERFACE)
target_include_directories(ilvs_port INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(ilvs_port INTERFACE ilvs::core)
add_library(ilvs::port ALIAS ilvs_port)

# Replay of a recorded lockstep run through the core (portable: host, aarch64, Cortex-M7).
add_library(ilvs_port_replay STATIC port/replay/frame_replay.cpp)
target_link_libraries(ilvs_port_replay PUBLIC ilvs::port)
target_compile_options(ilvs_port_replay PRIVATE ${ILVS_CORE_FLAGS})
add_library(ilvs::port_replay ALIAS ilvs_port_replay)

# Linux port: SocketCAN bus, candump logs and their replay, and the firmware as a process.
if(CMAKE_SYSTEM_NAME STREQUAL "Linux")
  add_library(ilvs_port_linux STATIC port/socketcan/socketcan_bus.cpp port/linux/candump_log.cpp
                                     port/linux/candump_replay.cpp port/linux/link_key.cpp)
  target_link_libraries(ilvs_port_linux PUBLIC ilvs::port)
  add_library(ilvs::port_linux ALIAS ilvs_port_linux)
  add_executable(ilvs-firmware apps/ilvs_firmware.cpp)
  target_link_libraries(ilvs-firmware PRIVATE ilvs::port_linux ilvs::default_model)
endif()

if(ILVS_BUILD_HOST OR ILVS_BUILD_FIRMWARE_TESTS)
  add_subdirectory(tools)  # the table generator, which the tests use too
endif()
