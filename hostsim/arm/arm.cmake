# Panda arm simulation: URDF (urdfdom) → Simbody chain, 1 kHz joint-velocity control, camera-twist IK.
add_library(ilvs_sim_arm STATIC ${CMAKE_CURRENT_LIST_DIR}/arm_model.cpp ${CMAKE_CURRENT_LIST_DIR}/arm_sim.cpp
                                ${CMAKE_CURRENT_LIST_DIR}/camera_ik.cpp)
target_include_directories(ilvs_sim_arm PUBLIC ${CMAKE_CURRENT_LIST_DIR})
# Simbody and urdfdom stay out of the public headers.
target_link_libraries(ilvs_sim_arm PUBLIC Eigen3::Eigen PRIVATE SimTKsimbody SimTKmath SimTKcommon
                      urdfdom::urdfdom_model)
get_filename_component(ILVS_SIM_PANDA_URDF_PATH ${CMAKE_CURRENT_LIST_DIR}/../models/panda.urdf ABSOLUTE)
target_compile_definitions(ilvs_sim_arm PRIVATE ILVS_SIM_PANDA_URDF_PATH="${ILVS_SIM_PANDA_URDF_PATH}")
# A Simbody built with NDEBUG (a Release source build, not Debian's) has another State layout.
option(ILVS_SIMBODY_NDEBUG "The Simbody found was built with NDEBUG (Release); Debian's is not" OFF)
if(ILVS_SIMBODY_NDEBUG)
  target_compile_definitions(ilvs_sim_arm PRIVATE ILVS_SIMBODY_NDEBUG)
endif()
