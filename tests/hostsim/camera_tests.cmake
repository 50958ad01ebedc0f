# Simulated camera (hostsim/camera): projection, rendering, libapriltag detection.
add_executable(test_camera ${CMAKE_CURRENT_LIST_DIR}/test_camera.cpp)
target_link_libraries(test_camera PRIVATE ilvs_sim_camera GTest::gtest_main)
gtest_discover_tests(test_camera TEST_PREFIX "hostsim." DISCOVERY_TIMEOUT 30)
