# CAN fault injection in the closed loop, in-process (hostsim/link/bus_faults.hpp, docs/faults.md).
# Test names start with "faults."; label "faults" (ctest -L faults).
include(GoogleTest)

add_executable(test_bus_faults test_bus_faults.cpp)
target_link_libraries(test_bus_faults PRIVATE ilvs_bus_faults ilvs_kinematic_plant ilvs::default_model GTest::gtest_main)
gtest_discover_tests(test_bus_faults TEST_PREFIX "faults." PROPERTIES LABELS faults)
