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

#include "ilvs/can_node.hpp"
#include "kinematic_loop.hpp"
#include "model/default_model.hpp"

namespace {

struct Run {
  const char* name;
  ilvs::CompensationMode mode;
  double lambda;
};

void usage() {
  std::printf(
      "usage: ilvs-demo [--duration S] [--speed M_PER_S] [--every S]\n"
      "  Runs plain IBVS (lambda 2 and 5) and the PI baseline on a moving tag and prints the\n"
      "  camera twist the firmware commands. GMR mode needs trained tables (ilvs-export).\n");
}

}  // namespace

int main(int argc, char** argv) {
  double duration_s = 12.0, speed_mps = 0.1, every_s = 1.0;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto value = [&](double& out) {
      if (i + 1 >= argc) return false;
      char* end = nullptr;
      out = std::strtod(argv[++i], &end);
      return end != nullptr && *end == '\0' && std::isfinite(out) && out > 0;
    };
    bool ok = true;
    if (arg == "--help" || arg == "-h") {
      usage();
      return 0;
    } else if (arg == "--duration") {
      ok = value(duration_s);
    } else if (arg == "--speed") {
      ok = value(speed_mps);
    } else if (arg == "--every") {
      ok = value(every_s);
    } else {
      ok = false;
    }
    if (!ok) {
      std::fprintf(stderr, "ilvs-demo: bad argument '%s'\n", arg.c_str());
      usage();
      return 2;
    }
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
  const Run runs[] = {{"plain IBVS, lambda 2", ilvs::CompensationMode::kNone, 2.0},
                      {"plain IBVS, lambda 5", ilvs::CompensationMode::kNone, 5.0},
                      {"PI baseline, lambda 2, k_i 1", ilvs::CompensationMode::kIntegral, 2.0}};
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
