// ilvs-experiments: runs the paper's experiments on the simulated work cell with the firmware's
// compiled-in model and writes the report (docs/results.md and its figures).
//
//   ilvs-experiments [--out docs/results.md] [--figures docs/results] [--logs DIR] [--demos DEMOS.csv]
//   ilvs-experiments --quick     experiment 1 with ideal features; exit status 1 if the headline
//                                ordering (ILVS < 2 px, ILVS < λ5 < λ2 < λ1) does not hold
//   ilvs-experiments --quick --quick-envelope   and experiment 7 on 4 fixed cases; exit status 1 if
//                                ILVS+ misses one of its targets there
//   ilvs-experiments --envelope-only [--envelope-rows R] [--envelope-case-ids 20,31,117]
//                                experiment 7 alone: its first R controllers, on the named cases
//   ilvs-experiments --record-plus SAMPLES.csv [--plan-count N] [--plan-seed S] [--learner MODEL.json]
//                                ILVS+'s demonstrations over a plan of envelope cases: the oracle
//                                drives, or (DAgger) ILVS+ with MODEL drives and the oracle labels
#include <cstdlib>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>

#include <CLI/CLI.hpp>

#include "arm_model.hpp"
#include "experiments.hpp"
#include "ilvs_plus_training.hpp"
#include "loaded_model.hpp"
#include "scenario.hpp"
#include "model/default_model.hpp"
#include "port/socketcan/socketcan_bus.hpp"

int main(int argc, char** argv) {
  CLI::App app{"ilvs-experiments: the paper's experiments, measured, written up as a report"};
  ilvs::sim::ExperimentOptions options;
  options.scenario_dir = ILVS_SCENARIO_DIR;
  options.plot_script = ILVS_PLOT_SCRIPT;
  options.urdf_path = ilvs::sim::defaultPandaUrdfPath();
  std::string out_path;
  app.add_option("--out", out_path, "report to write (markdown)");
  app.add_option("--scenarios", options.scenario_dir, "folder of the experiments' scenario files")
      ->check(CLI::ExistingDirectory)
      ->capture_default_str();
  app.add_option("--urdf", options.urdf_path, "the Panda's URDF")->check(CLI::ExistingFile)->capture_default_str();
  app.add_option("--figures", options.figures_dir, "folder for the PNG figures");
  app.add_option("--logs", options.logs_dir, "folder for the CSV logs of every run");
  app.add_option("--demos", options.demos_path, "demonstrations to draw in the figures")->check(CLI::ExistingFile);
  app.add_option("--model-note", options.model_note, "how the compiled-in model was made, for the report");
  app.add_option("--monte-carlo", options.monte_carlo_runs, "random starts in experiment 6")->check(CLI::Range(1, 10000))->capture_default_str();
  app.add_option("--monte-carlo-yaw", options.monte_carlo_yaw_deg, "yaw range of the random starts [deg]")->capture_default_str();
  app.add_option("--seed", options.seed, "seed of the Monte Carlo starts")->capture_default_str();
  app.add_flag("--quick", options.quick, "experiment 1 only, ideal features (CI)");
  bool without_visp = false;
  app.add_flag("--without-visp", without_visp,
               "leave ViSP's rows out (a machine without ViSP's plugin: the HIL VM; the rows run in-process anyway)");
  app.add_flag("--quick-envelope", options.quick_envelope,
               "with --quick: experiment 7 on a handful of fixed cases too; exit status 1 if ILVS+ misses a target");
  app.add_flag("--envelope-only", options.envelope_only, "experiment 7 alone");
  bool no_sensor_sweeps = false;
  app.add_flag("--no-sensor-sweeps", no_sensor_sweeps, "experiment 7 without its sensor figures (error against noise and latency)");
  app.add_option("--envelope-cases", options.envelope_cases, "random cases in experiment 7")->check(CLI::Range(1, 100000))->capture_default_str();
  app.add_option("--envelope-rows", options.envelope_rows,
                 "the first N controllers of experiment 7 only (oracle, ILVS+, Kalman, ILVS, PI, ViSP, then the ablation; 0: all; "
                 "at least 3: ILVS+ is judged against the oracle and Kalman)")
      ->check(CLI::Validator(
          [](std::string& value) -> std::string {
            const int rows = std::atoi(value.c_str());
            return rows == 0 || (rows >= 3 && rows <= 100) ? "" : "must be 0 (all) or 3..100 (oracle, ILVS+ and Kalman at least)";
          },
          "0 or 3-100"))
      ->capture_default_str();
  app.add_option("--envelope-seed", options.envelope_seed, "seed of experiment 7's cases")->capture_default_str();
  app.add_option("--envelope-case-ids", options.envelope_case_ids,
                 "experiment 7 on these drawn cases only, e.g. 20,31,117 (the ids docs/results.md names)")
      ->delimiter(',')
      ->excludes("--quick-envelope");
  app.add_option("--plus-raw-input-model", options.plus_raw_input_model,
                 "experiment 7's ablation: ILVS+'s oracle round trained with the trust's input raw (ilvs-experiments --plus-raw-input)")
      ->check(CLI::ExistingFile);
  app.add_option("--plus-fixed-sensor-model", options.plus_fixed_sensor_model,
                 "experiment 7's ablation: ILVS+'s oracle round trained at one sensor (--plan-fixed-sensor)")
      ->check(CLI::ExistingFile);
  app.add_option("--plus-dagger-model", options.plus_dagger_model,
                 "experiment 7's ablation: ILVS+ trained with DAgger rounds after the oracle's (a model file)")
      ->check(CLI::ExistingFile);
  app.add_option("--envelope-ilvs", options.envelope_ilvs_model,
                 "experiment 7's ablation: the paper's ILVS with this model file's GMM, trained on envelope runs")
      ->check(CLI::ExistingFile);
  app.add_flag("--ideal", options.ideal_features, "experiments 1-5 on the ideal projection instead of rendered images");
  app.add_option("--can", options.link.can_interface,
                 "run the firmware as ilvs-firmware processes on this SocketCAN interface (default: in-process, loopback bus)");
  app.add_option("--firmware", options.link.firmware_binary, "ilvs-firmware to start with --can")->check(CLI::ExistingFile);
  app.add_option("--key", options.link.key_path, "with --can: the link key file (given to ilvs-firmware too)")
      ->check(CLI::ExistingFile);
  bool no_auth = false;
  app.add_flag("--no-auth", no_auth, "the unauthenticated protocol (default: authenticated; in-process, a fresh key per run)");
  std::string record_plus_path, learner_path, model_path;
  app.add_option("--model", model_path, "run with this model file instead of the compiled-in tables")->check(CLI::ExistingFile);
  ilvs::sim::EnvelopeOptions plan;
  plan.seed = 101;
  plan.count = 120;
  plan.ideal_only = true;
  app.add_option("--record-plus", record_plus_path, "record ILVS+'s demonstrations over a plan of envelope cases to this file");
  app.add_option("--plan-count", plan.count, "cases in the demonstration plan")->check(CLI::Range(2, 100000))->capture_default_str();
  app.add_option("--plan-seed", plan.seed, "seed of the demonstration plan")->capture_default_str();
  bool fixed_sensor = false;
  app.add_flag("--plan-fixed-sensor", fixed_sensor, "the plan's sensor fixed at 0.3 px, 30 Hz, no latency (not drawn per case)");
  app.add_option("--learner", learner_path, "DAgger: ILVS+ with this model drives, the oracle labels")->check(CLI::ExistingFile);
  ilvs::IlvsPlusTables filters = ilvs::defaultIlvsPlusFilters();
  double fast_q = filters.fast_process_noise[0], slow_q = filters.slow_process_noise[0];
  app.add_option("--plus-fast-q", fast_q, "the first round's fast filter q, every axis [m^2/s^3, rad^2/s^3]")->capture_default_str();
  app.add_option("--plus-slow-q", slow_q, "the first round's slow filter q")->capture_default_str();
  app.add_option("--plus-error-gain", filters.error_gain, "the first round's feedback gain kappa on eps [1/s]")->capture_default_str();
  bool raw_input = false;
  app.add_flag("--plus-raw-input", raw_input, "the first round's trust input x = (eps, Delta) as measured, not in units of the noise");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  options.visp = !without_visp;
  options.sensor_sweeps = !no_sensor_sweeps;
  try {
    std::unique_ptr<ilvs::sim::LoadedModel> loaded;
    if (!model_path.empty()) loaded = ilvs::sim::LoadedModel::fromFile(model_path);
    const ilvs::ModelView model = loaded ? loaded->view() : ilvs::defaultModel();
    if (!record_plus_path.empty()) {
      std::unique_ptr<ilvs::sim::LoadedModel> learner;
      if (!learner_path.empty()) learner = ilvs::sim::LoadedModel::fromFile(learner_path);
      if (learner && !learner->view().hasIlvsPlus()) throw std::runtime_error(learner_path + ": no ILVS+ part to drive with");
      const ilvs::sim::Scenario base = ilvs::sim::readScenario(options.scenario_dir + "/similar_start.toml");
      plan.sensor = !fixed_sensor;
      const auto cases = ilvs::sim::drawEnvelope(base, model.geometry->depth_m, options.urdf_path, plan);
      ilvs::sim::PlusRecording how;
      how.geometry = &model;
      for (int i = 0; i < ilvs::kTwistDim; ++i) {
        filters.fast_process_noise[i] = static_cast<ilvs::Scalar>(fast_q);
        filters.slow_process_noise[i] = static_cast<ilvs::Scalar>(slow_q);
      }
      if (raw_input) filters.input_normalized = 0;
      how.filters = filters;
      how.learner = learner ? &learner->view() : nullptr;
      how.urdf_path = options.urdf_path;
      how.source = "ilvs-experiments --record-plus: " + std::to_string(plan.count) + " envelope cases, seed " +
                   std::to_string(plan.seed) + (learner ? ", ILVS+ of " + learner_path + " driving (DAgger)" : ", the oracle driving");
      const auto samples = ilvs::sim::recordIlvsPlusSamples(cases, how, &std::cout);
      ilvs::model_export::writePlusSamples(record_plus_path, samples);
      std::printf("wrote %s: %zu samples of %zu runs\n", record_plus_path.c_str(), samples.samples.size(), cases.size());
      return 0;
    }
    options.link.authenticated = !no_auth;
    if (no_auth && !options.link.key_path.empty()) throw std::runtime_error("--key and --no-auth exclude each other");
    if (!options.link.can_interface.empty()) {
      if (options.link.firmware_binary.empty()) throw std::runtime_error("--can needs --firmware PATH (ilvs-firmware)");
      if (options.link.authenticated && options.link.key_path.empty()) {
        throw std::runtime_error("--can runs authenticated: give the link key file (--key FILE), or --no-auth");
      }
      std::string reason;
      if (!ilvs::port::SocketCanBus::kernelHasSocketCan(reason)) throw std::runtime_error("--can: " + reason);
      if (!options.logs_dir.empty()) options.link.output_dir = options.logs_dir;
    }
    if (options.model_note.empty()) {
      char crc[16];
      std::snprintf(crc, sizeof crc, "0x%08X", model.crc32);
      options.model_note = std::string(loaded ? model_path + ", loaded at run time" : "the compiled-in tables") + " (K = " + std::to_string(model.gmr.count) + ", CRC-32 " + crc + ").";
    }
    for (const std::string& dir : {options.figures_dir, options.logs_dir}) {
      if (!dir.empty()) std::filesystem::create_directories(dir);
    }
    const ilvs::sim::ExperimentReport report = ilvs::sim::runExperiments(model, options, std::cout);
    if (!out_path.empty()) {
      std::ofstream out(out_path);
      out << report.markdown;
      if (!out) throw std::runtime_error(out_path + ": cannot write");
      std::printf("wrote %s\n", out_path.c_str());
    } else {
      std::cout << report.markdown;
    }
    if (report.ordering_violations != 0) {
      std::fprintf(stderr, "ilvs-experiments: the headline ordering does not hold\n");
      return 1;
    }
    if (options.quick_envelope && report.envelope_target_failures != 0) {
      std::fprintf(stderr, "ilvs-experiments: ILVS+ misses %d of its targets on the reduced envelope\n",
                   report.envelope_target_failures);
      return 1;
    }
    std::printf("headline ordering holds\n");
  } catch (const std::exception& e) {
    std::fprintf(stderr, "ilvs-experiments: %s\n", e.what());
    return 1;
  }
  return 0;
}
