# fitGmm() (ilvs_export_em): unit tests and the comparison with scikit-learn's GaussianMixture.

add_executable(test_gmm_em ${CMAKE_CURRENT_LIST_DIR}/test_gmm_em.cpp)
target_link_libraries(test_gmm_em PRIVATE ilvs_export_em GTest::gmock GTest::gtest_main)
gtest_discover_tests(test_gmm_em TEST_PREFIX "model_export.")

# Ours must reach sklearn's final mean log-likelihood within 1 % on each case; fails (never skips)
# when numpy or scikit-learn cannot be imported.
add_test(NAME model_export.em_vs_sklearn
         COMMAND ${ILVS_DEBIAN_PYTHON} ${CMAKE_CURRENT_LIST_DIR}/compare_sklearn.py
                 --tool $<TARGET_FILE:ilvs-gmm-fit>
                 --reference ${PROJECT_SOURCE_DIR}/model_export/bench/gmm_reference.py)
set_tests_properties(model_export.em_vs_sklearn PROPERTIES TIMEOUT 120 LABELS "sklearn")
