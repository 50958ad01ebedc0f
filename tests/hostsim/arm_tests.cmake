# Arm simulation tests (ctest -R hostsim.Arm).
add_executable(test_arm ${CMAKE_CURRENT_LIST_DIR}/test_arm.cpp)
target_link_libraries(test_arm PRIVATE ilvs_sim_arm GTest::gtest_main)
gtest_discover_tests(test_arm TEST_PREFIX "hostsim.")
