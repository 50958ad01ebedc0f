// ilvs-sim: the Simbody simulation of the Panda, the conveyor and the camera, closed around the
// firmware core (in-process) or the oracle.
//
//   ilvs-sim run SCENARIO.toml [--log RUN.csv] [--plot PREFIX [--demos DEMOS.csv]] [--law-log LAW.csv]
//   ilvs-sim run SCENARIO.toml --can vcan0 [--sync] [--can-log HOST.log]   the firmware is another
//                                              process (ilvs-firmware) on a SocketCAN bus
//   ilvs-sim run SCENARIO.toml --loopback      the same frames to the core in-process (lockstep)
//   ilvs-sim compare A.csv B.csv [--twist-tolerance T]   two run logs, command by command
//   ilvs-sim record-demos SCENARIO.toml -o DEMOS.csv
//   ilvs-sim bench [SCENARIO.toml]            real-time factor, ideal and rendered features
#include <chrono>
#include <cstdio>
#include <iterator>
#include <cstdlib>
#include <string>

#include <CLI/CLI.hpp>

#include "arm_model.hpp"
#include "arm_scene.hpp"
#include "arm_sim.hpp"
#include "camera_ik.hpp"
#include "can_link.hpp"
#include "compile.hpp"
#include "ilvs_plus_replay.hpp"
#include "port/linux/link_key.hpp"
#include "port/socketcan/socketcan_bus.hpp"
#include "run_log_compare.hpp"
#include "model/default_model.hpp"
#include "loaded_model.hpp"
#include "model_file.hpp"

namespace {

// No path: the compiled-in default model; else the file, kept alive in `storage` for the run.
ilvs::ModelView loadModel(const std::string& path, std::unique_ptr<ilvs::sim::LoadedModel>& storage) {
  if (path.empty()) return ilvs::defaultModel();
  storage = ilvs::sim::LoadedModel::fromFile(path);
  return storage->view();
}

void printSummary(const ilvs::sim::Scenario& sc, const ilvs::sim::RunResult& result) {
  const double steady = ilvs::sim::steadyStateErrorPx(result, sc.duration_s - 2.0);
  std::printf("%s: %s, lambda %g, %.1f s, %d feature sets, %d camera frames without features\n", sc.name.c_str(),
              ilvs::sim::toString(sc.controller.kind), sc.controller.lambda, sc.duration_s, result.frames_sent,
              result.frames_missed);
  if (steady >= 0) {
    std::printf("  steady-state image error (last 2 s): %.3f px RMS\n", steady);
  } else {
    std::printf("  the tag left the view at t = %.2f s\n", result.first_lost_s);
  }
  std::printf("  final state: %s\n", ilvs::toString(result.samples.back().state));
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"ilvs-sim: Simbody simulation of the Panda, conveyor and camera around the ILVS controller"};
  app.require_subcommand(1);
  std::string scenario_path, log_path, plot_prefix, demos_path, output_path, model_path;
  std::string urdf_path = ilvs::sim::defaultPandaUrdfPath();
  std::string source_override;
  double duration_override = 0;
  app.add_option("--urdf", urdf_path, "robot description")->capture_default_str();
  app.add_option("--model", model_path, "model file (JSON) to use instead of the compiled-in tables");

  CLI::App* run = app.add_subcommand("run", "run a scenario");
  run->add_option("scenario", scenario_path, "scenario file (TOML)")->required()->check(CLI::ExistingFile);
  run->add_option("--log", log_path, "per-step CSV log");
  std::string law_log_path;
  run->add_option("--law-log", law_log_path,
                  "ILVS+ runs: per-step CSV of the law replayed (ε, d̂_f, d̂_s, τ, w, t: why the slow filter was trusted or not)");
  run->add_option("--plot", plot_prefix, "write PREFIX_features.png and PREFIX_error.png (needs --log)");
  run->add_option("--demos", demos_path, "demonstrations to draw in the feature plot")->check(CLI::ExistingFile);
  run->add_option("--source", source_override, "override camera.source")->check(CLI::IsMember({"ideal", "rendered"}));
  run->add_option("--duration", duration_override, "override duration_s")->check(CLI::PositiveNumber);
  std::string can_interface, can_log_path;
  bool can_sync = false, loopback = false;
  double link_timeout_ms = 100;
  run->add_option("--can", can_interface, "run against ilvs-firmware on this SocketCAN interface");
  run->add_flag("--sync", can_sync, "with --can: lockstep, the host's Sync frames pace the firmware (ilvs-firmware --sync)");
  run->add_flag("--loopback", loopback, "the firmware core in-process behind a loopback bus, lockstep (the frames of --can --sync)");
  run->add_option("--can-log", can_log_path, "with --can or --loopback: every frame the host sent and received (candump format)");
  std::string key_path;
  bool no_auth = false;
  run->add_option("--key", key_path, "with --can: the link key file, the firmware's too (authenticated, the default)")
      ->check(CLI::ExistingFile);
  run->add_flag("--no-auth", no_auth, "with --can or --loopback: the unauthenticated protocol (debugging)");
  run->add_option("--link-timeout-ms", link_timeout_ms, "no twist for this long: the robot stops")
      ->check(CLI::PositiveNumber)->capture_default_str();
  double time_scale = 1;
  run->add_option("--time-scale", time_scale, "with --can, free-running: slow motion, K wall seconds per simulated second (as ilvs-firmware --time-scale)")
      ->check(CLI::Range(1.0, 100.0))->capture_default_str();

  std::string compare_a, compare_b;
  double twist_tolerance = -1;
  CLI::App* compare = app.add_subcommand("compare", "compare two run logs (--log) command by command");
  compare->add_option("a", compare_a, "run log")->required()->check(CLI::ExistingFile);
  compare->add_option("b", compare_b, "run log")->required()->check(CLI::ExistingFile);
  compare->add_option("--twist-tolerance", twist_tolerance, "exit 1 if any twist component differs by more [m/s, rad/s]");

  CLI::App* record = app.add_subcommand("record-demos", "record the oracle's demonstrations (paper eq. 3)");
  record->add_option("scenario", scenario_path, "scenario with [[demonstrations]] starts")->required()->check(CLI::ExistingFile);
  record->add_option("-o,--output", output_path, "demonstration file to write")->required();

  CLI::App* bench = app.add_subcommand("bench", "real-time factor of a closed-loop run, ideal and rendered features");
  bench->add_option("scenario", scenario_path, "scenario (default: the similar-start one)")->check(CLI::ExistingFile);
  double bench_duration = 20;
  bench->add_option("--duration", bench_duration, "simulated seconds per run")->check(CLI::PositiveNumber)->capture_default_str();

  std::vector<double> ik_position, ik_seed;
  double ik_yaw_deg = -90, ik_tilt_x_deg = 0, ik_tilt_y_deg = 0;
  CLI::App* ik = app.add_subcommand("ik", "joint configuration that puts the camera at a pose (to write scenario files)");
  ik->add_option("--position", ik_position, "camera position in the world [m]")->expected(3)->required();
  ik->add_option("--yaw", ik_yaw_deg, "camera x axis: world x rotated about z by this [deg] (-90: along -y)")->capture_default_str();
  ik->add_option("--tilt-x", ik_tilt_x_deg, "then a rotation about the camera x axis [deg]")->capture_default_str();
  ik->add_option("--tilt-y", ik_tilt_y_deg, "then a rotation about the camera y axis [deg]")->capture_default_str();
  ik->add_option("--seed", ik_seed, "initial guess [rad]")->expected(7);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }

  try {
    if (compare->parsed()) {
      const ilvs::sim::RunLogComparison c = ilvs::sim::compareRunLogs(compare_a, compare_b);
      std::printf("compare: %zu common steps (%zu and %zu), twist max |diff| %.3g (%s at t = %.3f s), "
                  "%zu steps differ, image error max |diff| %.3g px\n",
                  c.steps, c.steps_a, c.steps_b, c.max_twist_diff, c.max_twist_component.c_str(), c.max_twist_diff_t_s,
                  c.twist_steps_differing, c.max_error_diff_px);
      if (c.steps_a != c.steps_b || c.steps == 0) {
        std::fprintf(stderr, "ilvs-sim compare: the logs do not have the same steps\n");
        return 1;
      }
      if (twist_tolerance >= 0 && c.max_twist_diff > twist_tolerance) {
        std::fprintf(stderr, "ilvs-sim compare: twist differs by %.3g > %.3g\n", c.max_twist_diff, twist_tolerance);
        return 1;
      }
      return 0;
    }
    if (ik->parsed()) {
      ilvs::sim::ArmSim arm(urdf_path);
      constexpr double kDeg = 3.14159265358979323846 / 180.0;
      const Eigen::Isometry3d target = ilvs::sim::cameraLookingDown(
          Eigen::Vector3d(ik_position[0], ik_position[1], ik_position[2]), ik_yaw_deg * kDeg, ik_tilt_x_deg * kDeg,
          ik_tilt_y_deg * kDeg);
      // Several seeds (base turned towards the target, wrist angles across its range); the
      // converged solution farthest from the joint limits wins.
      Eigen::VectorXd q(7);
      double best_cost = 1e300;
      for (int i = 0; i < 13 && ik_seed.size() != 7; ++i) {
        Eigen::VectorXd seed(7);
        seed << std::atan2(ik_position[1], ik_position[0]), -0.785398, 0, -2.356194, 0, 1.570796, -2.7 + 0.45 * i;
        const Eigen::VectorXd candidate = ilvs::sim::solveCameraPose(arm, target, seed);
        arm.setJointPositions(candidate);
        const double miss = (arm.cameraPose().translation() - target.translation()).norm();
        const double cost = ilvs::sim::jointLimitCost(candidate, arm.jointLimits());
        if (miss < 1e-6 && cost < best_cost) {
          best_cost = cost;
          q = candidate;
        }
      }
      if (ik_seed.size() == 7) {
        Eigen::VectorXd seed(7);
        for (int i = 0; i < 7; ++i) seed(i) = ik_seed[static_cast<std::size_t>(i)];
        q = ilvs::sim::solveCameraPose(arm, target, seed);
      } else if (best_cost == 1e300) {
        throw ilvs::sim::ScenarioError("no joint configuration reaches that camera pose");
      }
      arm.setJointPositions(q);
      const Eigen::Isometry3d cam = arm.cameraPose();
      std::printf("q0 = [%.6f, %.6f, %.6f, %.6f, %.6f, %.6f, %.6f]  # camera at (%.4f, %.4f, %.4f), error %.2e m\n", q(0),
                  q(1), q(2), q(3), q(4), q(5), q(6), cam.translation().x(), cam.translation().y(), cam.translation().z(),
                  (cam.translation() - target.translation()).norm());
      return 0;
    }
    std::unique_ptr<ilvs::sim::LoadedModel> storage;
    const ilvs::ModelView model = loadModel(model_path, storage);
    if (bench->parsed() && scenario_path.empty()) scenario_path = ILVS_SCENARIO_DIR "/similar_start.toml";
    ilvs::sim::Scenario sc = ilvs::sim::readScenario(scenario_path);
    if (duration_override > 0) sc.duration_s = duration_override;
    if (source_override == "ideal") sc.camera.source = ilvs::sim::FeatureSource::kIdeal;
    if (source_override == "rendered") sc.camera.source = ilvs::sim::FeatureSource::kRendered;

    if (record->parsed()) {
      const auto demos = ilvs::sim::recordDemonstrations(sc, model, urdf_path);
      ilvs::model_export::writeDemonstrations(output_path, demos);
      std::printf("wrote %zu samples of %zu demonstrations to %s\n", demos.samples.size(), sc.demonstration_starts.size(),
                  output_path.c_str());
      return 0;
    }
    if (run->parsed()) {
      if (!can_interface.empty() && loopback) throw ilvs::sim::ScenarioError("--can and --loopback exclude each other");
      if (!key_path.empty() && no_auth) throw ilvs::sim::ScenarioError("--key and --no-auth exclude each other");
      if (!key_path.empty() && can_interface.empty()) throw ilvs::sim::ScenarioError("--key needs --can (the loopback draws its own key)");
      ilvs::sim::ArmScene scene(sc, model, urdf_path);
      ilvs::sim::CanLinkConfig link_config;
      link_config.bus_synchronous = can_sync || loopback;
      link_config.link_timeout_s = link_timeout_ms / 1000.0;
      link_config.log_path = can_log_path;
      link_config.log_interface = loopback ? "loopback" : can_interface;
      link_config.time_scale = time_scale;
      // The loopback's two ends share a fresh random key; over SocketCAN both read the key file.
      ilvs::LinkKey firmware_key;
      if (!no_auth && loopback) {
        link_config.key = ilvs::port::randomLinkKey();
        firmware_key = *link_config.key;
        firmware_key.boot_seed = ilvs::port::randomBootSeed();
      } else if (!no_auth && !can_interface.empty()) {
        if (key_path.empty()) {
          throw ilvs::sim::ScenarioError("--can runs authenticated: give the link key file (--key FILE, the firmware's "
                                         "--key), or --no-auth for the unauthenticated protocol");
        }
        ilvs::LinkKey key;
        std::string error;
        if (!ilvs::port::readLinkKey(key_path, key, error)) throw ilvs::sim::ScenarioError(error);
        link_config.key = key;
      }
      ilvs::port::SocketCanBus socket_can;
      std::unique_ptr<ilvs::sim::LoopbackFirmware> loopback_firmware;
      std::unique_ptr<ilvs::sim::CanLink> link;
      if (!can_interface.empty()) {
        std::string error;
        if (!socket_can.open(can_interface, ilvs::can::kHostRxIds, std::size(ilvs::can::kHostRxIds), error)) throw ilvs::sim::ScenarioError(error);
        if (socket_can.requestReceiveQueueBytes(ilvs::port::kHostReceiveQueueBytes) < ilvs::port::kHostReceiveQueueBytes) {
          std::fprintf(stderr, "ilvs-sim: the kernel granted less than a %d-byte receive queue\n", ilvs::port::kHostReceiveQueueBytes);
        }
        link = std::make_unique<ilvs::sim::CanLink>(
            socket_can, [&socket_can](std::int64_t timeout_us) { return socket_can.waitReadable(timeout_us); },
            link_config);
      } else if (loopback) {
        loopback_firmware = std::make_unique<ilvs::sim::LoopbackFirmware>(model, sc.controller, no_auth ? nullptr : &firmware_key);
        auto* fw = loopback_firmware.get();
        link = std::make_unique<ilvs::sim::CanLink>(
            fw->hostEndpoint(), [fw](std::int64_t timeout_us) { return fw->pump(timeout_us); }, link_config);
      } else if (!can_log_path.empty() || can_sync) {
        throw ilvs::sim::ScenarioError("--sync and --can-log need --can or --loopback");
      }
      if (link) scene.setExternalController(link.get());
      const ilvs::sim::RunResult result = scene.run(sc.q0);
      printSummary(sc, result);
      if (link) std::printf("ilvs-sim: link metrics %s\n", link->metricsLine().c_str());
      if (!log_path.empty()) ilvs::sim::writeRunLog(log_path, result, *model.geometry, sc);
      if (!law_log_path.empty()) ilvs::sim::writeIlvsPlusLawLog(law_log_path, result, model, sc);
      if (!plot_prefix.empty()) {
        if (log_path.empty()) throw ilvs::sim::ScenarioError("--plot needs --log");
        std::string command = std::string("/usr/bin/python3 ") + ILVS_PLOT_SCRIPT + " '" + log_path + "' -o '" +
                              plot_prefix + "' --title '" + sc.name + "'";
        if (!demos_path.empty()) command += " --demos '" + demos_path + "'";
        if (std::system(command.c_str()) != 0) throw ilvs::sim::ScenarioError("plotting failed: " + command);
      }
      return 0;
    }
    if (bench->parsed()) {
      sc.duration_s = bench_duration;
      std::printf("ilvs-sim bench: %s, %.0f s simulated, 1 kHz arm, %g Hz controller, %g Hz camera\n", sc.name.c_str(),
                  sc.duration_s, sc.controller.rate_hz, sc.camera.rate_hz);
      for (auto source : {ilvs::sim::FeatureSource::kIdeal, ilvs::sim::FeatureSource::kRendered}) {
        sc.camera.source = source;
        ilvs::sim::ArmScene scene(sc, model, urdf_path);
        const auto start = std::chrono::steady_clock::now();
        const auto result = scene.run(sc.q0);
        const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
        std::printf("  %-9s features: %6.2f s wall for %.0f s simulated: real-time factor %.1fx (%d feature sets)\n",
                    source == ilvs::sim::FeatureSource::kIdeal ? "ideal" : "rendered", wall, sc.duration_s,
                    sc.duration_s / wall, result.frames_sent);
      }
      return 0;
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "ilvs-sim: %s\n", e.what());
    return 1;
  }
  return 0;
}
