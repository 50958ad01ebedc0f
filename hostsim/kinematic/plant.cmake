# The kinematic camera plant and the in-process policies: all the firmware's closed-loop tests
# need of hostsim, buildable for any Linux target (the aarch64 cross build uses it alone).
set(_plant_dir ${CMAKE_CURRENT_LIST_DIR})
add_library(ilvs_kinematic_plant STATIC ${_plant_dir}/kinematic_camera.cpp ${_plant_dir}/kinematic_loop.cpp
                                        ${_plant_dir}/../scene/conveyor.cpp ${_plant_dir}/../scene/policies.cpp)
target_include_directories(ilvs_kinematic_plant PUBLIC ${_plant_dir} ${_plant_dir}/../scene)
target_link_libraries(ilvs_kinematic_plant PUBLIC ilvs::core ilvs::port)
