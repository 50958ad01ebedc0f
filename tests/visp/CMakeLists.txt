# ViSP's cross-checks (docs/visp.md). ViSP is required by the host build (the top-level
# CMakeLists.txt stops with the install command without it): these never skip.
include(GoogleTest)
add_executable(test_visp_crosscheck test_visp_crosscheck.cpp)
target_include_directories(test_visp_crosscheck SYSTEM PRIVATE ${VISP_INCLUDE_DIRS})
target_link_libraries(test_visp_crosscheck PRIVATE ilvs_visp_controller ilvs_sim_camera ilvs::default_model
                      ${VISP_LIBRARIES} GTest::gtest_main)
gtest_discover_tests(test_visp_crosscheck TEST_PREFIX "visp." PROPERTIES LABELS visp)

# Without the plugin, a ViSP run stops with what is missing and the install command.
add_test(NAME visp.missing_plugin_is_a_clear_error
         COMMAND ${CMAKE_COMMAND} -E env ILVS_VISP_PLUGIN=/nonexistent/libilvs_visp_servo.so
                 $<TARGET_FILE:ilvs-sim> run ${PROJECT_SOURCE_DIR}/hostsim/scenarios/visp_similar_start.toml)
set_tests_properties(visp.missing_plugin_is_a_clear_error PROPERTIES LABELS visp
                     PASS_REGULAR_EXPRESSION "libilvs_visp_servo.so cannot be opened.*install-deps.sh")
