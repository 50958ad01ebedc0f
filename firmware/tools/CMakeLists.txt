# Host-only firmware tools (they may use the standard library freely).
add_library(ilvs_model_codegen STATIC model_codegen/model_codegen.cpp)
target_include_directories(ilvs_model_codegen PUBLIC model_codegen)
target_link_libraries(ilvs_model_codegen PUBLIC ilvs::core)

add_subdirectory(can_sample)
