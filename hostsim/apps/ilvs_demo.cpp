// ilvs-demo: the firmware core driven by a short built-in scenario, over the in-process CAN bus.
//
// A camera starts 2 cm off a tag at Z* = 0.09116 m; the belt accelerates from 0 to 0.1 m/s in
// 1 s and keeps going (the paper's set-up). The firmware (CanNode: decode → law → limits →
// encode) runs at 500 Hz on 30 Hz feature sets from an ideal pinhole camera. For each
// compensation mode it prints the commanded camera twist over time and the image error.
#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "ilvs/can_node.hpp"
#include "kinematic_loop.hpp"
#include "model/default_model.hpp"
#include "oracle_demos.hpp"

namespace {

struct Run {
  const char* name;
  ilvs::CompensationMode mode;
  double lambda;
};

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"ilvs-demo: the firmware core on a built-in scenario (kinematic camera, belt 0 -> 0.1 m/s)"};
  double duration_s = 12.0, speed_mps = 0.1, every_s = 1.0;
  app.add_option("--duration", duration_s, "seconds per run")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--speed", speed_mps, "belt speed after the 1 s ramp [m/s]")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--every", every_s, "print the commanded twist every this many seconds")->check(CLI::PositiveNumber)->capture_default_str();

  std::string demos_path;
  ilvs::sim::OracleDemoConfig demo_config;
  CLI::App* record = app.add_subcommand("record-demos", "record the oracle's demonstrations (paper eq. 3) in model_export's format");
  record->add_option("output", demos_path, "demonstration file to write")->required();
  record->add_option("--duration", demo_config.duration_s, "seconds per demonstration")->check(CLI::PositiveNumber)->capture_default_str();
  record->add_option("--camera-hz", demo_config.camera_rate_hz, "camera rate (one sample per frame)")->check(CLI::PositiveNumber)->capture_default_str();
  record->add_option("--speed", demo_config.belt_speed_mps, "belt speed [m/s]")->check(CLI::PositiveNumber)->capture_default_str();
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }

  if (record->parsed()) {
    const auto demos = ilvs::sim::recordOracleDemos(ilvs::defaultModel(), demo_config);
    ilvs::model_export::writeDemonstrations(demos_path, demos);
    std::printf("ilvs-demo: wrote %zu samples of %zu demonstrations to %s\n", demos.samples.size(),
                demo_config.starts.size(), demos_path.c_str());
    return 0;
  }

  const ilvs::ModelView model = ilvs::defaultModel();
  const ilvs::GeometryTables& g = *model.geometry;
  ilvs::sim::KinematicCameraConfig plant_config;
  plant_config.camera = {g.camera.fx_px, g.camera.fy_px, g.camera.cx_px, g.camera.cy_px, g.camera.width_px,
                         g.camera.height_px};
  plant_config.tag_size_m = g.tag_size_m;
  plant_config.conveyor.speed_mps = speed_mps;
  plant_config.conveyor.ramp_s = 1.0;

  std::printf("ilvs-demo: belt 0 -> %.3f m/s in 1 s, camera 30 Hz, firmware 500 Hz, Z* = %.5f m, model CRC 0x%08X\n",
              speed_mps, double(g.depth_m), model.crc32);
  std::vector<Run> runs = {{"plain IBVS, lambda 2", ilvs::CompensationMode::kNone, 2.0},
                           {"plain IBVS, lambda 5", ilvs::CompensationMode::kNone, 5.0},
                           {"PI baseline, lambda 2, k_i 1", ilvs::CompensationMode::kIntegral, 2.0}};
  if (!model.gmr.empty()) runs.push_back({"ILVS (GMR tables compiled in), lambda 2", ilvs::CompensationMode::kGmr, 2.0});
  int failures = 0;
  for (const Run& run : runs) {
    ilvs::sim::KinematicCameraSim plant(plant_config);
    plant.reset(ilvs::sim::Vec3(0.02, -0.01, g.depth_m + 0.02), ilvs::sim::KinematicCameraSim::lookingDown());
    ilvs::CanNodeConfig config;
    config.controller.mode = run.mode;
    config.controller.lambda = static_cast<ilvs::Scalar>(run.lambda);
    ilvs::CanNode node;
    const ilvs::ModelCheck check = node.init(model, config);
    if (check != ilvs::ModelCheck::kOk) {
      std::fprintf(stderr, "ilvs-demo: model rejected: %s\n", ilvs::toString(check));
      return 1;
    }
    ilvs::sim::LoopConfig loop;
    loop.duration_s = duration_s;
    const auto log = ilvs::sim::runLoop(plant, g, loop, ilvs::sim::canNodePolicy(node));

    std::printf("\n== %s ==\n", run.name);
    std::printf("%7s %-20s %9s %9s %9s %9s %9s %9s %10s\n", "t [s]", "state", "vx [m/s]", "vy", "vz", "wx [rad/s]",
                "wy", "wz", "error [px]");
    const auto every = static_cast<std::size_t>(std::llround(every_s * loop.control_rate_hz));
    for (std::size_t i = 0; i < log.size(); i += every) {
      const auto& s = log[i];
      std::printf("%7.2f %-20s %9.4f %9.4f %9.4f %10.4f %9.4f %9.4f %10s\n", s.t_s, ilvs::toString(s.state), s.twist(0),
                  s.twist(1), s.twist(2), s.twist(3), s.twist(4), s.twist(5),
                  s.visible ? std::to_string(s.error_rms_px).substr(0, 8).c_str() : "lost");
    }
    const double steady = ilvs::sim::steadyStateErrorPx(log, duration_s - 2.0);
    double lost_at = -1;
    for (const auto& s : log) {
      if (!s.visible) {
        lost_at = s.t_s;
        break;
      }
    }
    if (steady >= 0) {
      std::printf("steady-state image error (last 2 s): %.2f px RMS\n", steady);
    } else {
      std::printf("tag left the view at t = %.2f s; the firmware stopped (stale features)\n", lost_at);
    }
    const auto& rejects = node.rejects();
    if (rejects.total() != 0) {
      std::printf("unexpected: %u frames rejected on a clean bus\n", rejects.total());
      ++failures;
    }
  }
  return failures == 0 ? 0 : 1;
}
