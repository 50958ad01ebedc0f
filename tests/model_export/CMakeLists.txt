# model_export tests. Test names start with "model_export.".
include(GoogleTest)
include(em_tests.cmake OPTIONAL)

add_executable(test_model_export test_model_export.cpp)
target_link_libraries(test_model_export PRIVATE ilvs_export ilvs_kinematic_sim ilvs::default_model GTest::gmock GTest::gtest_main)
target_compile_definitions(test_model_export PRIVATE ILVS_DEFAULT_MODEL_JSON="${ILVS_DEFAULT_MODEL_JSON}")
gtest_discover_tests(test_model_export TEST_PREFIX "model_export.")

# The checked-in tables are what `ilvs-export compile` makes of the checked-in model file.
add_test(NAME model_export.default_model_reproducible
         COMMAND ilvs-export check ${PROJECT_SOURCE_DIR}/firmware/model/default_model.json
                 --header ${PROJECT_SOURCE_DIR}/firmware/model/default_model_tables.hpp --name default_model)

# A scikit-learn model exported with model_export/scripts/sklearn_to_ilvs.py is read exactly.
add_test(NAME model_export.sklearn_export_roundtrip
         COMMAND ${ILVS_DEBIAN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/sklearn_export_roundtrip.py
                 $<TARGET_FILE:ilvs-demo> $<TARGET_FILE:ilvs-export> ${PROJECT_SOURCE_DIR}/model_export/scripts
                 ${CMAKE_CURRENT_BINARY_DIR}/sklearn_roundtrip)

# Bad input on the command line: a clear message and a non-zero status, no output file.
add_test(NAME model_export.cli_errors
         COMMAND ${ILVS_DEBIAN_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/cli_errors.py $<TARGET_FILE:ilvs-export>
                 ${ILVS_DEFAULT_MODEL_JSON} ${CMAKE_CURRENT_BINARY_DIR}/cli_errors)

add_executable(test_ilvs_plus_export test_ilvs_plus_export.cpp)
target_link_libraries(test_ilvs_plus_export PRIVATE ilvs_export GTest::gmock GTest::gtest_main)
gtest_discover_tests(test_ilvs_plus_export TEST_PREFIX "model_export.")
target_compile_definitions(test_ilvs_plus_export PRIVATE
  ILVS_CHECKED_IN_DEFAULT_MODEL_JSON="${PROJECT_SOURCE_DIR}/firmware/model/default_model.json"
  ILVS_PAPER_MODEL_JSON="${PROJECT_SOURCE_DIR}/firmware/model/paper_model.json")
