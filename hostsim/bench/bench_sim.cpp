// bench-sim: the cost of the simulated work cell, on the path the simulation takes now ("new",
// SimulationOptions{}) and on the one it took before (SimulationOptions::previousPath(), "old"),
// measured in one run.
//
//   bench-sim [Google Benchmark flags]   wall time: an arm tick, a rendered frame, 10 s runs
//   bench-sim count UNIT PATH N          runs N units and nothing else to measure, for an
//                                        instruction count (hostsim/scripts/sim_cost.sh runs it
//                                        under callgrind at two N and takes the difference)
//
// Units: `tick` one 1 ms tick of the ideal loop's robot side (camera pose, camera Jacobian, IK,
// advance(1 ms)), the arm following a slowly turning camera twist; `frame` one rendered camera
// frame (render the tag at a pose along the belt, detect it); `sensor-frame` the same frame with
// the sensor model (image_noise 2 gray levels, an 8 ms exposure, its poses chosen automatically);
// `ideal-run` / `rendered-run` / `sensor-run` one 10 s closed-loop run of similar_start.toml (the
// paper's ILVS, compiled-in model) with ideal (0.3 px noise) or rendered features, or rendered
// with that sensor model. PATH: old or new.
#include <benchmark/benchmark.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <stdexcept>
#include <string>

#include "arm_scene.hpp"
#include "arm_sim.hpp"
#include "camera_ik.hpp"
#include "model/default_model.hpp"
#include "scenario.hpp"

namespace {

using namespace ilvs::sim;

ilvs::sim::SimulationOptions optionsFor(bool previous) {
  return previous ? SimulationOptions::previousPath() : SimulationOptions{};
}

Scenario similarStart(FeatureSource source, double duration_s, bool sensor_model = false) {
  Scenario sc = readScenario(ILVS_SCENARIO_DIR "/similar_start.toml");
  sc.camera.source = source;
  sc.duration_s = duration_s;
  if (sensor_model) {  // the sensor model's bench case
    sc.camera.image_noise = 2;
    sc.camera.exposure_s = 0.008;
    sc.camera.exposure_samples = 0;
  }
  return sc;
}

// The robot side of the ideal loop, as ArmScene::run() does it at every tick.
class ArmTicks {
 public:
  explicit ArmTicks(bool previous)
      : options_(optionsFor(previous)), arm_(defaultPandaUrdfPath(), options_.arm),
        q0_(similarStart(FeatureSource::kIdeal, 1).q0) {
    arm_.setJointPositions(q0_);
  }
  void tick() {
    // A camera twist that turns slowly (period 2 s), of the size the loop commands: the arm moves.
    const double phase = 2 * M_PI * static_cast<double>(ticks_++ % 2000) / 2000.0;
    Twist6d twist;
    twist << 0.05 * std::cos(phase), 0.05 * std::sin(phase), 0.01 * std::sin(2 * phase), 0.05 * std::sin(phase), 0, 0;
    const Eigen::Isometry3d world_T_cam = arm_.cameraPose();
    benchmark::DoNotOptimize(world_T_cam.translation().data());
    arm_.commandJointVelocities(
        cameraTwistToJointVelocities(arm_.cameraJacobian(), twist, arm_.q(), arm_.jointLimits(), options_.ik));
    arm_.advance(1e-3);
  }

 private:
  SimulationOptions options_;
  ArmSim arm_;
  JointVector q0_;
  long ticks_ = 0;
};

// A rendered frame as ArmScene::run() takes it (similar_start's camera): render the tag, detect it;
// with the sensor model, render it over the exposure, add the pixel noise, detect it.
class RenderedFrames {
 public:
  explicit RenderedFrames(bool previous, bool sensor_model = false)
      : sensor_model_(sensor_model),
        camera_(similarStart(FeatureSource::kRendered, 1, sensor_model).camera, *ilvs::defaultModel().geometry,
                optionsFor(previous), 1) {}
  bool frame() {
    const double t = static_cast<double>(frames_ % 60) / 30.0;
    Features8d corners;
    if (!sensor_model_) {
      ++frames_;
      return camera_.capture(cam_T_tag(t), corners);
    }
    // The 8 ms before t: the tag moves 4.9 px over it (0.04 m/s at Z*), 5 poses.
    return camera_.capture(camera_.exposurePoses(cam_T_tag, t), static_cast<std::uint64_t>(frames_++), corners);
  }
  // The tag 0.09116 m below the camera, drifting along the image's long axis and back (a belt
  // at 1.3 mm per 30 Hz frame, 0.04 m/s, 2 cm each side of the centre; period 2 s), turned 10°:
  // every frame repaints.
  static Eigen::Isometry3d cam_T_tag(double t_s) {
    const double t = t_s - 2 * std::floor(t_s / 2);
    Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
    pose.linear() = (Eigen::AngleAxisd(0.17, Eigen::Vector3d::UnitZ()) *
                     Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX())).toRotationMatrix();
    pose.translation() = Eigen::Vector3d(0.04 * (t < 1 ? t : 2 - t) - 0.02, 0.003, 0.09116);
    return pose;
  }

 private:
  bool sensor_model_;
  RenderedCamera camera_;
  long frames_ = 0;
};

RunResult closedLoopRun(FeatureSource source, bool previous, double duration_s, bool sensor_model = false) {
  const Scenario sc = similarStart(source, duration_s, sensor_model);
  ArmScene scene(sc, ilvs::defaultModel(), defaultPandaUrdfPath(), optionsFor(previous));
  return scene.run(sc.q0);
}

const char* pathName(bool previous) { return previous ? "old" : "new"; }

void BM_ArmTick(benchmark::State& state) {
  ArmTicks ticks(state.range(0) != 0);
  for (auto _ : state) ticks.tick();
  state.SetLabel(pathName(state.range(0) != 0));
}
BENCHMARK(BM_ArmTick)->ArgName("old")->Arg(1)->Arg(0)->Unit(benchmark::kMicrosecond);

void BM_RenderedFrame(benchmark::State& state) {
  RenderedFrames frames(state.range(0) != 0);
  for (auto _ : state) {
    if (!frames.frame()) state.SkipWithError("the tag was not detected");
  }
  state.SetLabel(pathName(state.range(0) != 0));
}
BENCHMARK(BM_RenderedFrame)->ArgName("old")->Arg(1)->Arg(0)->Unit(benchmark::kMillisecond);

void BM_SensorFrame(benchmark::State& state) {
  RenderedFrames frames(state.range(0) != 0, true);
  for (auto _ : state) {
    if (!frames.frame()) state.SkipWithError("the tag was not detected");
  }
  state.SetLabel(std::string("image noise 2, exposure 8 ms, ") + pathName(state.range(0) != 0));
}
BENCHMARK(BM_SensorFrame)->ArgName("old")->Arg(1)->Arg(0)->Unit(benchmark::kMillisecond);

void BM_Run10s(benchmark::State& state) {
  const FeatureSource source = state.range(0) != 0 ? FeatureSource::kRendered : FeatureSource::kIdeal;
  const bool previous = state.range(1) != 0;
  for (auto _ : state) {
    const RunResult result = closedLoopRun(source, previous, 10.0);
    if (result.first_lost_s >= 0) state.SkipWithError("the tag was lost");
  }
  state.SetLabel(std::string(source == FeatureSource::kRendered ? "rendered" : "ideal") + ", " + pathName(previous));
}
BENCHMARK(BM_Run10s)
    ->ArgNames({"rendered", "old"})
    ->ArgsProduct({{0, 1}, {1, 0}})
    ->Unit(benchmark::kSecond)
    ->Iterations(1);

void BM_SensorRun10s(benchmark::State& state) {
  const bool previous = state.range(0) != 0;
  for (auto _ : state) {
    const RunResult result = closedLoopRun(FeatureSource::kRendered, previous, 10.0, true);
    if (result.first_lost_s >= 0) state.SkipWithError("the tag was lost");
  }
  state.SetLabel(std::string("rendered, image noise 2, exposure 8 ms, ") + pathName(previous));
}
BENCHMARK(BM_SensorRun10s)->ArgName("old")->Arg(1)->Arg(0)->Unit(benchmark::kSecond)->Iterations(1);

int count(const std::string& unit, const std::string& path, long n) {
  if (path != "old" && path != "new") throw std::invalid_argument("PATH must be old or new, not '" + path + "'");
  if (n < 0) throw std::invalid_argument("N must be >= 0");
  const bool previous = path == "old";
  if (unit == "tick") {
    ArmTicks ticks(previous);
    for (long i = 0; i < n; ++i) ticks.tick();
  } else if (unit == "frame" || unit == "sensor-frame") {
    RenderedFrames frames(previous, unit == "sensor-frame");
    for (long i = 0; i < n; ++i)
      if (!frames.frame()) throw std::runtime_error("the tag was not detected");
  } else if (unit == "ideal-run" || unit == "rendered-run" || unit == "sensor-run") {
    const FeatureSource source = unit == "ideal-run" ? FeatureSource::kIdeal : FeatureSource::kRendered;
    const bool sensor_model = unit == "sensor-run";
    // Run 0 still builds the scene (URDF, Simbody, detector): the difference is the runs alone.
    if (n == 0) closedLoopRun(source, previous, 0.0, sensor_model);
    for (long i = 0; i < n; ++i) closedLoopRun(source, previous, 10.0, sensor_model);
  } else {
    throw std::invalid_argument(
        "UNIT must be tick, frame, sensor-frame, ideal-run, rendered-run or sensor-run, not '" + unit + "'");
  }
  std::printf("bench-sim count: %ld × %s, %s path\n", n, unit.c_str(), path.c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc >= 2 && std::strcmp(argv[1], "count") == 0) {
    if (argc != 5) {
      std::fprintf(stderr,
                   "usage: bench-sim count tick|frame|sensor-frame|ideal-run|rendered-run|sensor-run old|new N\n");
      return 2;
    }
    try {
      return count(argv[2], argv[3], std::strtol(argv[4], nullptr, 10));
    } catch (const std::exception& e) {
      std::fprintf(stderr, "bench-sim: %s\n", e.what());
      return 1;
    }
  }
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 2;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
