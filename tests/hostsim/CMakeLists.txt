# hostsim tests. Test names start with "hostsim.".
include(GoogleTest)
include(arm_tests.cmake OPTIONAL)
include(camera_tests.cmake OPTIONAL)

add_executable(test_scene test_scene.cpp)
target_link_libraries(test_scene PRIVATE ilvs_sim_scene ilvs::default_model GTest::gmock GTest::gtest_main)
target_compile_definitions(test_scene PRIVATE ILVS_SCENARIO_DIR="${PROJECT_SOURCE_DIR}/hostsim/scenarios")
gtest_discover_tests(test_scene TEST_PREFIX "hostsim.")

# The command line end to end: a run with its log and the paper-style PNG figures.
add_test(NAME hostsim.cli_run_log_and_plots
         COMMAND ${CMAKE_COMMAND} -DSIM=$<TARGET_FILE:ilvs-sim> -DSCENARIO=${PROJECT_SOURCE_DIR}/hostsim/scenarios/oracle.toml
                 -DOUT=${CMAKE_CURRENT_BINARY_DIR}/cli_run -P ${CMAKE_CURRENT_SOURCE_DIR}/cli_run.cmake)

# ILVS+'s law replayed beside a run (--law-log): the trust, the fade and both filters per step.
add_test(NAME hostsim.cli_law_log
         COMMAND ${CMAKE_COMMAND} -DSIM=$<TARGET_FILE:ilvs-sim>
                 -DPLUS_SCENARIO=${PROJECT_SOURCE_DIR}/hostsim/scenarios/ilvs_plus_speed_step.toml
                 -DOTHER_SCENARIO=${PROJECT_SOURCE_DIR}/hostsim/scenarios/oracle.toml
                 -DOUT=${CMAKE_CURRENT_BINARY_DIR}/cli_law_log -P ${CMAKE_CURRENT_SOURCE_DIR}/cli_law_log.cmake)

# The main job's reduced version: experiment 1 with ideal features and the compiled-in model;
# fails unless ILVS < 2 px and ILVS < plain VS λ = 5 < λ = 2 < λ = 1 (in tracking quality).
add_test(NAME main_job.reduced_headline_ordering COMMAND ilvs-experiments --quick)
# And experiment 7 on 4 fixed cases (0.05 and 0.15 m/s, a start yawed 25°, a step 0.1 → 0.15 m/s),
# ideal features: fails unless ILVS+ (the compiled-in model) meets its targets there.
add_test(NAME main_job.reduced_envelope COMMAND ilvs-experiments --quick --quick-envelope)

add_executable(test_can_link test_can_link.cpp)
target_link_libraries(test_can_link PRIVATE ilvs_sim_scene ilvs::default_model GTest::gtest_main)
target_compile_definitions(test_can_link PRIVATE ILVS_SCENARIO_DIR="${PROJECT_SOURCE_DIR}/hostsim/scenarios")
gtest_discover_tests(test_can_link TEST_PREFIX "hostsim.")

# Experiment 7's sensor sweeps, reduced (one belt speed, one start, two levels).
add_executable(test_sensor_sweep test_sensor_sweep.cpp)
target_link_libraries(test_sensor_sweep PRIVATE ilvs_experiments ilvs::default_model GTest::gtest_main)
target_compile_definitions(test_sensor_sweep PRIVATE ILVS_SCENARIO_DIR="${PROJECT_SOURCE_DIR}/hostsim/scenarios")
gtest_discover_tests(test_sensor_sweep TEST_PREFIX "hostsim.")
