# Host tools comparing fitGmm() with scikit-learn's GaussianMixture (not part of the export flow).

# ilvs-gmm-fit: CSV in, one JSON line out; driven by tests/model_export/compare_sklearn.py.
add_executable(ilvs-gmm-fit bench/ilvs_gmm_fit.cpp)
target_include_directories(ilvs-gmm-fit PRIVATE bench)
target_link_libraries(ilvs-gmm-fit PRIVATE ilvs_export_em CLI11::CLI11)

if(ILVS_BUILD_BENCHMARKS)
  # bench-export: one run trains ours and scikit-learn's on the same 5000 × 12 trajectory-like data
  # (K = 11, n_init 1 and 3) and prints times, speed ratio and final mean log-likelihoods.
  add_executable(bench-export bench/bench_export.cpp)
  target_include_directories(bench-export PRIVATE bench)
  target_link_libraries(bench-export PRIVATE ilvs_export_em nlohmann_json::nlohmann_json CLI11::CLI11)
  target_compile_definitions(bench-export PRIVATE
    ILVS_DEBIAN_PYTHON="${ILVS_DEBIAN_PYTHON}"
    ILVS_GMM_REFERENCE_PY="${CMAKE_CURRENT_SOURCE_DIR}/bench/gmm_reference.py")
endif()
