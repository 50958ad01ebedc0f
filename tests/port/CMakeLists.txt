# Linux port tests: candump logs and replay, the fixed-rate loop, SocketCAN. Names start "port.".
include(GoogleTest)

add_executable(test_candump test_candump.cpp)
target_link_libraries(test_candump PRIVATE ilvs::port_linux ilvs::default_model GTest::gtest_main)
gtest_discover_tests(test_candump TEST_PREFIX "port.")

# Also run inside the hardware-in-the-loop VM, where the kernel has vcan (tests/hil/).
add_executable(test_socketcan test_socketcan.cpp)
target_link_libraries(test_socketcan PRIVATE ilvs::port_linux GTest::gtest_main)
# A skip (no SocketCAN here) shows as "Skipped" in CTest, with the reason in the output.
gtest_discover_tests(test_socketcan TEST_PREFIX "port." PROPERTIES SKIP_REGULAR_EXPRESSION "\\[  SKIPPED \\]")

if(ILVS_BUILD_HOST)  # needs ilvs-sim
add_test(NAME port.firmware_cli
         COMMAND ${CMAKE_COMMAND} -DFIRMWARE=$<TARGET_FILE:ilvs-firmware> -DSIM=$<TARGET_FILE:ilvs-sim>
                 -DSCENARIO=${PROJECT_SOURCE_DIR}/hostsim/scenarios/similar_start.toml
                 -DOUT=${CMAKE_CURRENT_BINARY_DIR}/firmware_cli -P ${CMAKE_CURRENT_SOURCE_DIR}/firmware_cli.cmake)
endif()

# The recorded lockstep run replayed through this build (host and aarch64; the Cortex-M7 images do the same).
add_executable(test_recorded_replay test_recorded_replay.cpp)
target_include_directories(test_recorded_replay PRIVATE ${PROJECT_SOURCE_DIR}/firmware)
target_link_libraries(test_recorded_replay PRIVATE ilvs::port_replay ilvs::default_model GTest::gtest_main)
gtest_discover_tests(test_recorded_replay TEST_PREFIX "port.")
