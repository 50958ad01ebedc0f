# Simulated camera: ideal corner projection, rendered tag images, libapriltag detection.
add_library(ilvs_sim_camera STATIC
  ${CMAKE_CURRENT_LIST_DIR}/gray_image.cpp
  ${CMAKE_CURRENT_LIST_DIR}/tag_projection.cpp
  ${CMAKE_CURRENT_LIST_DIR}/tag_renderer.cpp
  ${CMAKE_CURRENT_LIST_DIR}/tag_detector.cpp)
target_include_directories(ilvs_sim_camera PUBLIC ${CMAKE_CURRENT_LIST_DIR})
# Debian splits libapriltag: image_u8_* (used by apriltag_to_image's result) live in -utils.
target_link_libraries(ilvs_sim_camera PUBLIC ilvs::core apriltag::apriltag apriltag::apriltag-utils Eigen3::Eigen)

# build/host/bin/bench-camera: render, detect (decimate 1/2/4 × 1/2 threads), render + detect.
if(ILVS_BUILD_BENCHMARKS)
  add_executable(bench-camera ${CMAKE_CURRENT_LIST_DIR}/bench_camera.cpp)
  target_link_libraries(bench-camera PRIVATE ilvs_sim_camera benchmark::benchmark)
endif()
