# Offline training of the GMM from demonstrations and export into the firmware's tables.

# EM for Gaussian mixtures (no firmware dependency).
add_library(ilvs_export_em STATIC src/gmm_em.cpp)
target_include_directories(ilvs_export_em PUBLIC src)
target_link_libraries(ilvs_export_em PUBLIC Eigen3::Eigen)

# Demonstrations → training set → model selection → model file → firmware tables.
add_library(ilvs_export STATIC
  src/demonstrations.cpp
  src/training_set.cpp
  src/model_file.cpp
  src/model_selection.cpp
  src/compile.cpp
  src/ilvs_plus.cpp
)
target_include_directories(ilvs_export PUBLIC src)
find_package(Threads REQUIRED)  # ILVS+'s choice of K fits its folds in parallel
target_link_libraries(ilvs_export PUBLIC ilvs_export_em ilvs::core ilvs_model_codegen nlohmann_json::nlohmann_json
                      PRIVATE OpenSSL::Crypto Threads::Threads)

add_executable(ilvs-export apps/ilvs_export.cpp)
target_link_libraries(ilvs-export PRIVATE ilvs_export CLI11::CLI11)

include(bench/bench.cmake OPTIONAL)
