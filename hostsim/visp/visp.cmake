# ViSP's servo law (hostsim/visp/visp_servo.hpp): a plugin that alone links ViSP (and the ~260
# libraries it loads), opened at run time by the ViSP controller; and its loader and policy.
add_library(ilvs_visp_servo MODULE ${CMAKE_CURRENT_LIST_DIR}/visp_servo_plugin.cpp)
target_include_directories(ilvs_visp_servo SYSTEM PRIVATE ${VISP_INCLUDE_DIRS})
target_include_directories(ilvs_visp_servo PRIVATE ${PROJECT_SOURCE_DIR}/firmware/include)
target_link_libraries(ilvs_visp_servo PRIVATE ${VISP_LIBRARIES} Eigen3::Eigen)
# Next to ilvs-sim and ilvs-experiments, where they look first; only its factory is exported.
set_target_properties(ilvs_visp_servo PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${CMAKE_RUNTIME_OUTPUT_DIRECTORY}
                                                 CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)

add_library(ilvs_visp_controller STATIC ${CMAKE_CURRENT_LIST_DIR}/visp_controller.cpp)
target_include_directories(ilvs_visp_controller PUBLIC ${CMAKE_CURRENT_LIST_DIR})
target_link_libraries(ilvs_visp_controller PUBLIC ilvs_kinematic_plant PRIVATE ${CMAKE_DL_LIBS})
target_compile_definitions(ilvs_visp_controller PRIVATE ILVS_VISP_PLUGIN_PATH="$<TARGET_FILE:ilvs_visp_servo>")
add_dependencies(ilvs_visp_controller ilvs_visp_servo)
