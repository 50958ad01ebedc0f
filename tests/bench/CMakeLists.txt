add_executable(bench-firmware bench_firmware.cpp)
target_link_libraries(bench-firmware PRIVATE ilvs::core ilvs::default_model ilvs_test_support benchmark::benchmark)
