# Host-side simulation.
include(arm/arm.cmake OPTIONAL)        # Panda: URDF → Simbody, joint control, camera-twist IK
include(camera/camera.cmake OPTIONAL)  # camera: ideal projection, rendering, AprilTag detection

# The kinematic camera plant and closed loop used by the firmware's tests and by the built-in
# demo scenario, plus its oracle demonstrations (model_export's format).
include(kinematic/plant.cmake)
add_library(ilvs_kinematic_sim STATIC kinematic/oracle_demos.cpp)
target_link_libraries(ilvs_kinematic_sim PUBLIC ilvs_kinematic_plant ilvs_export)

include(visp/visp.cmake)  # ViSP's servo law: the peer controller (kind = "visp") and the cross-checks' reference

# CAN fault injection (drops, delay, corruption, replay, foreign frames, floods): no bus, no clock
# of its own, for in-process tests and a proxy between two interfaces.
add_library(ilvs_bus_faults STATIC link/bus_faults.cpp)
target_include_directories(ilvs_bus_faults PUBLIC link)
target_link_libraries(ilvs_bus_faults PUBLIC ilvs::protocol ilvs::port)

# The same injector between two SocketCAN interfaces (the HIL VM's fault stage).
if(ILVS_BUILD_HIL)
  add_executable(ilvs-fault-proxy apps/ilvs_fault_proxy.cpp)
  target_link_libraries(ilvs-fault-proxy PRIVATE ilvs_bus_faults ilvs::port_linux CLI11::CLI11)
endif()

add_executable(ilvs-demo apps/ilvs_demo.cpp)
target_link_libraries(ilvs-demo PRIVATE ilvs_kinematic_sim ilvs::default_model CLI11::CLI11)

# The Simbody work cell and ilvs-sim.
add_library(ilvs_sim_scene STATIC sim/scenario.cpp sim/arm_scene.cpp sim/run_log_compare.cpp sim/ilvs_plus_replay.cpp sim/loaded_model.cpp link/can_link.cpp
                               link/firmware_process.cpp)
target_include_directories(ilvs_sim_scene PUBLIC sim link)
target_link_libraries(ilvs_sim_scene PUBLIC ilvs_kinematic_sim ilvs_sim_arm ilvs_sim_camera ilvs_export
                      ilvs_visp_controller ilvs::port_linux ilvs::port_replay tomlplusplus::tomlplusplus)

add_executable(ilvs-sim apps/ilvs_sim.cpp)
target_link_libraries(ilvs-sim PRIVATE ilvs_sim_scene ilvs::default_model CLI11::CLI11)
target_compile_definitions(ilvs-sim PRIVATE
  ILVS_SCENARIO_DIR="${CMAKE_CURRENT_SOURCE_DIR}/scenarios"
  ILVS_PLOT_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/scripts/plot_run.py")

# The experiments (docs/results.md) and ILVS+'s training runs: above the scene (sim/) and the
# link (link/), which they both use.
add_library(ilvs_experiments STATIC
  experiments/experiments.cpp experiments/report_kit.cpp experiments/paper_experiments.cpp experiments/monte_carlo.cpp
  experiments/envelope.cpp experiments/envelope_experiment.cpp experiments/sensor_sweep.cpp experiments/parallel.cpp
  experiments/ilvs_plus_training.cpp)
target_include_directories(ilvs_experiments PUBLIC experiments)
target_link_libraries(ilvs_experiments PUBLIC ilvs_sim_scene)

add_executable(ilvs-experiments apps/ilvs_experiments.cpp)
target_link_libraries(ilvs-experiments PRIVATE ilvs_experiments ilvs::default_model CLI11::CLI11)
target_compile_definitions(ilvs-experiments PRIVATE
  ILVS_SCENARIO_DIR="${CMAKE_CURRENT_SOURCE_DIR}/scenarios"
  ILVS_PLOT_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/scripts/plot_run.py")

# build/host/bin/bench-sim: an arm tick, a rendered frame and 10 s runs, on the simulation's path
# and on the one before it (wall time; `bench-sim count` for hostsim/scripts/sim_cost.sh).
if(ILVS_BUILD_BENCHMARKS)
  add_executable(bench-sim bench/bench_sim.cpp)
  target_link_libraries(bench-sim PRIVATE ilvs_sim_scene ilvs::default_model benchmark::benchmark)
  target_compile_definitions(bench-sim PRIVATE ILVS_SCENARIO_DIR="${CMAKE_CURRENT_SOURCE_DIR}/scenarios")
endif()
