#include "experiments.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <numeric>
#include <ostream>
#include <random>
#include <sstream>
#include <thread>
#include <vector>

#include "arm_sim.hpp"

namespace ilvs::sim {

namespace {

constexpr double kConvergedPx = 5.0;  // the paper's threshold (Sec. 4.3)
constexpr double kDeg = 3.14159265358979323846 / 180.0;

std::string fmt(const char* format, double a, double b = 0, double c = 0) {
  char text[128];
  std::snprintf(text, sizeof text, format, a, b, c);
  return text;
}

struct MeanStd {
  double mean = 0, std = 0;
  int count = 0;
};
MeanStd meanStd(const std::vector<double>& x) {
  MeanStd m;
  m.count = static_cast<int>(x.size());
  if (x.empty()) return m;
  m.mean = std::accumulate(x.begin(), x.end(), 0.0) / x.size();
  double sq = 0;
  for (double v : x) sq += (v - m.mean) * (v - m.mean);
  m.std = std::sqrt(sq / x.size());
  return m;
}
std::string pm(const MeanStd& m, const char* unit_format = "%.3f") {
  if (m.count == 0) return "—";
  return fmt(unit_format, m.mean) + " ± " + fmt(unit_format, m.std);
}
double percentile(std::vector<double> x, double p) {
  if (x.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::sort(x.begin(), x.end());
  const double position = p * (x.size() - 1);
  const auto lo = static_cast<std::size_t>(std::floor(position));
  const auto hi = std::min(lo + 1, x.size() - 1);
  return x[lo] + (position - lo) * (x[hi] - x[lo]);
}

// Mean over the 4 corners of ‖s_i − s*_i‖ [px]: the paper's "visual error".
double cornerErrorPx(const Features8d& s, const Features8d& desired) {
  double sum = 0;
  for (int c = 0; c < 4; ++c) sum += (s.segment<2>(2 * c) - desired.segment<2>(2 * c)).norm();
  return sum / 4;
}

class Runner {
 public:
  Runner(const ModelView& model, const ExperimentOptions& options, std::ostream& progress)
      : model_(model), options_(options), progress_(progress) {
    desired_ = Eigen::Map<const FeatureVector>(model.geometry->desired_px).cast<double>();
  }

  Scenario scenario(const std::string& file) const {
    Scenario sc = readScenario(options_.scenario_dir + "/" + file);
    if (options_.quick || options_.ideal_features) sc.camera.source = FeatureSource::kIdeal;
    return sc;
  }

  // Runs, logs, and (with figures on) plots a scenario; `tag` names its files.
  RunResult run(const Scenario& sc, const std::string& tag, bool figure) {
    const auto start = std::chrono::steady_clock::now();
    ArmScene scene(sc, model_, options_.urdf_path);
    RunResult result = runOverLink(scene, sc, model_, options_.link, sc.q0);
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    progress_ << "  " << tag << ": " << describe(outcomeOf(result, sc.duration_s)) << " (" << fmt("%.1f", wall)
              << " s)\n"
              << std::flush;
    if (!options_.logs_dir.empty()) {
      const std::string log = options_.logs_dir + "/" + tag + ".csv";
      writeRunLog(log, result, *model_.geometry, sc);
      if (figure && !options_.figures_dir.empty()) {
        std::string command = "/usr/bin/python3 '" + options_.plot_script + "' '" + log + "' -o '" +
                              options_.figures_dir + "/" + tag + "' --title '" + tag + "'";
        if (!options_.demos_path.empty()) command += " --demos '" + options_.demos_path + "'";
        command += " > /dev/null";
        if (std::system(command.c_str()) != 0) progress_ << "  (plotting " << tag << " failed)\n";
        figures_.push_back(tag);
      }
    }
    return result;
  }

  std::string figureLinks(const std::string& tag) const {
    if (options_.figures_dir.empty()) return "";
    return "![" + tag + " features](results/" + tag + "_features.png) ![" + tag + " error](results/" + tag +
           "_error.png)\n\n";
  }

  const Features8d& desired() const { return desired_; }
  const ModelView& model() const { return model_; }
  const ExperimentOptions& options() const { return options_; }

 private:
  const ModelView& model_;
  const ExperimentOptions& options_;
  std::ostream& progress_;
  Features8d desired_;
  std::vector<std::string> figures_;
};

Scenario withController(Scenario sc, ControllerKind kind, double lambda) {
  sc.controller.kind = kind;
  sc.controller.lambda = lambda;
  return sc;
}

// Where the camera should be: Z* above the tag's centre (looking down at it).
Eigen::Vector3d desiredCameraPosition(const RunSample& s, double depth_m) { return s.tag_m + Eigen::Vector3d(0, 0, depth_m); }

}  // namespace

TrackingOutcome outcomeOf(const RunResult& result, double duration_s) {
  TrackingOutcome o;
  o.lost = result.first_lost_s >= 0;
  if (o.lost) o.lost_at_s = result.first_lost_s;
  if (!o.lost) o.steady_state_px = steadyStateErrorPx(result, duration_s - 2.0);
  for (const RunSample& s : result.samples) {
    if (s.visible && s.error_rms_px < kConvergedPx) {
      o.first_below_5px_s = s.t_s;
      break;
    }
  }
  return o;
}

bool tracksBetter(const TrackingOutcome& a, const TrackingOutcome& b) {
  if (a.lost != b.lost) return !a.lost;
  if (a.lost) return a.lost_at_s > b.lost_at_s;
  return a.steady_state_px < b.steady_state_px;
}

std::string describe(const TrackingOutcome& o) {
  if (o.lost) return fmt("tag lost at t = %.2f s", o.lost_at_s);
  return fmt("%.3f px", o.steady_state_px);
}

ExperimentReport runExperiments(const ModelView& model, const ExperimentOptions& options, std::ostream& progress) {
  Runner runner(model, options, progress);
  ExperimentReport report;
  std::ostringstream md;
  const double depth_m = model.geometry->depth_m;
  const bool figures = !options.quick;

  md << "# Results\n\n"
     << "Written by `ilvs-experiments` (the main job, README). Every number below comes from that run; "
     << "the simulation is deterministic, so the same command gives the same numbers.\n\n"
     << "Set-up: Simbody Panda at 1 kHz, belt 0 → 0.1 m/s in 1 s then constant, camera 1920 × 1080 at 30 Hz, "
     << "firmware core at 500 Hz "
     << (options.link.can_interface.empty()
             ? std::string("in-process behind the loopback CAN bus (the protocol's frames, lockstep)")
             : "as separate `ilvs-firmware --sync` processes over SocketCAN " + options.link.can_interface)
     << ", λ = 2 unless said. "
     << (options.quick ? "Reduced run (CI): ideal features."
         : options.ideal_features ? "Experiments 1–5 use the ideal projection of the corners (no detection noise)."
                                  : "Experiments 1–5 use rendered images and AprilTag detection.")
     << "\n\nModel: " << options.model_note << "\n\n"
     << "Steady-state error: mean RMS image error over the last 2 s. \"Tag lost\": the tag left the camera's "
     << "view (the firmware then stops on stale features).\n\n";

  // --- 1. Plain VS against ILVS (paper Fig. 3) ---------------------------------------------------
  progress << "Experiment 1: plain VS with lambda = 1, 2, 5 against ILVS\n";
  const Scenario base = runner.scenario("similar_start.toml");
  struct Entry {
    const char* name;
    ControllerKind kind;
    double lambda;
    TrackingOutcome outcome;
  };
  std::vector<Entry> exp1 = {{"plain VS, λ = 1", ControllerKind::kIbvs, 1, {}},
                             {"plain VS, λ = 2", ControllerKind::kIbvs, 2, {}},
                             {"plain VS, λ = 5", ControllerKind::kIbvs, 5, {}},
                             {"ILVS, λ = 2", ControllerKind::kIlvs, 2, {}}};
  md << "## 1. Plain VS against ILVS (paper Fig. 3)\n\nFrom the similar start (`similar_start.toml`).\n\n"
     << "| controller | steady-state error | time to < 5 px | paper |\n|---|---|---|---|\n";
  for (Entry& e : exp1) {
    const std::string tag = std::string("exp1_") + (e.kind == ControllerKind::kIlvs ? "ilvs" : "vs") + "_lambda" +
                            std::to_string(static_cast<int>(e.lambda));
    const Scenario sc = withController(base, e.kind, e.lambda);
    e.outcome = outcomeOf(runner.run(sc, tag, figures), sc.duration_s);
    md << "| " << e.name << " | " << describe(e.outcome) << " | "
       << (e.outcome.first_below_5px_s >= 0 ? fmt("%.2f s", e.outcome.first_below_5px_s) : "never") << " | "
       << (e.kind == ControllerKind::kIlvs ? "≈ 0 (converges)" : "constant non-zero error") << " |\n";
  }
  const TrackingOutcome& vs1 = exp1[0].outcome;
  const TrackingOutcome& vs2 = exp1[1].outcome;
  const TrackingOutcome& vs5 = exp1[2].outcome;
  const TrackingOutcome& ilvs = exp1[3].outcome;
  const bool ilvs_ok = !ilvs.lost && ilvs.steady_state_px < 2.0;
  const bool order_ok = tracksBetter(ilvs, vs5) && tracksBetter(vs5, vs2) && tracksBetter(vs2, vs1);
  report.ordering_violations = (ilvs_ok ? 0 : 1) + (order_ok ? 0 : 1);
  md << "\nHeadline ordering (ILVS below 2 px, and ILVS better than λ = 5, better than λ = 2, better than λ = 1): **"
     << (ilvs_ok && order_ok ? "holds" : "violated") << "**. Plain VS lags the box by about V/λ: 10, 5 and 2 cm for "
     << "λ = 1, 2, 5; at Z* the view is only 12.4 cm × 6.9 cm, so λ = 1 and 2 lose the tag (as reported above) "
     << "while λ = 5 keeps it at a constant offset. The paper's Fig. 3 shows all three keeping the tag in "
     << "view; with this camera at Z*, the lag of λ ≤ 2 does not fit in the image.\n\n";
  if (figures) md << runner.figureLinks("exp1_vs_lambda5") << runner.figureLinks("exp1_ilvs_lambda2");
  if (options.quick) {
    report.markdown = md.str();
    return report;
  }

  // --- 2. Same start as a demonstration (paper Fig. 5) -----------------------------------------
  progress << "Experiment 2: the same start as the first demonstration\n";
  const Scenario same = runner.scenario("same_as_demo.toml");
  const RunResult same_run = runner.run(same, "exp2_same_as_demo", true);
  Scenario demonstration = withController(same, ControllerKind::kOracle, 2);  // as recorded: ideal features
  demonstration.camera.source = FeatureSource::kIdeal;
  const RunResult demo_run = runner.run(demonstration, "exp2_demonstration", false);
  std::vector<double> feature_err, position_err, velocity_err;
  for (std::size_t i = 0; i < same_run.samples.size() && i < demo_run.samples.size(); ++i) {
    const RunSample& a = same_run.samples[i];
    const RunSample& b = demo_run.samples[i];
    for (int c = 0; c < 4; ++c) feature_err.push_back((a.s_px.segment<2>(2 * c) - b.s_px.segment<2>(2 * c)).norm());
    position_err.push_back(1e3 * (a.world_T_cam.translation() - b.world_T_cam.translation()).norm());
    velocity_err.push_back(1e3 * (a.twist.head<3>() - b.twist.head<3>()).norm());
  }
  auto rmse = [](const std::vector<double>& x) {
    double s = 0;
    for (double v : x) s += v * v;
    return x.empty() ? 0.0 : std::sqrt(s / x.size());
  };
  md << "## 2. Same start as a demonstration (paper Fig. 5)\n\n"
     << "ILVS from the first demonstration's start, against that demonstration (the oracle's run), step by step. "
     << "RMSE over the run ± the standard deviation of the error.\n\n"
     << "| quantity | ours | paper |\n|---|---|---|\n"
     << "| features | " << fmt("%.1f", rmse(feature_err)) << " ± " << fmt("%.1f", meanStd(feature_err).std) << " px | 22 ± 11 px |\n"
     << "| camera position | " << fmt("%.2f", rmse(position_err)) << " ± " << fmt("%.2f", meanStd(position_err).std)
     << " mm | 33 ± 24 mm |\n"
     << "| linear camera velocity | " << fmt("%.1f", rmse(velocity_err)) << " ± " << fmt("%.1f", meanStd(velocity_err).std)
     << " mm/s | 69 ± 71 mm/s |\n\n"
     << runner.figureLinks("exp2_same_as_demo");

  // --- 3. Unseen starts (paper Figs. 6–11) ----------------------------------------------------
  progress << "Experiment 3: unseen starts\n";
  md << "## 3. Unseen starts (paper Figs. 6–11)\n\nOnce the image error first falls below 5 px: the image error "
     << "(mean over the corners of their distance to s*) and the camera's distance to its desired position "
     << "(Z* above the tag), mean ± standard deviation over that phase.\n\n"
     << "| start | reaches 5 px at | image error | camera position error |\n|---|---|---|---|\n";
  std::vector<double> all_image, all_position;
  for (const char* file : {"similar_start.toml", "unseen_position.toml", "unseen_position_orientation.toml"}) {
    const Scenario sc = runner.scenario(file);
    const RunResult r = runner.run(sc, std::string("exp3_") + sc.name, true);
    const TrackingOutcome o = outcomeOf(r, sc.duration_s);
    std::vector<double> image, position;
    for (const RunSample& s : r.samples) {
      if (o.first_below_5px_s < 0 || s.t_s < o.first_below_5px_s || !s.visible) continue;
      image.push_back(cornerErrorPx(s.s_px, runner.desired()));
      position.push_back(1e3 * (s.world_T_cam.translation() - desiredCameraPosition(s, depth_m)).norm());
    }
    all_image.insert(all_image.end(), image.begin(), image.end());
    all_position.insert(all_position.end(), position.begin(), position.end());
    md << "| " << sc.name << " | " << (o.first_below_5px_s >= 0 ? fmt("%.2f s", o.first_below_5px_s) : "never") << " | "
       << pm(meanStd(image)) << " px | " << pm(meanStd(position)) << " mm |\n";
  }
  md << "| **all three** | | **" << pm(meanStd(all_image)) << " px** | **" << pm(meanStd(all_position))
     << " mm** |\n| paper | | 1.795 ± 0.984 px | 0.475 ± 0.257 mm |\n\n"
     << runner.figureLinks("exp3_unseen_position") << runner.figureLinks("exp3_unseen_position_orientation");

  // --- 4. Sudden displacement (paper Sec. 4.4) --------------------------------------------------
  progress << "Experiment 4: sudden displacement\n";
  md << "## 4. Sudden displacement of the box (paper Sec. 4.4)\n\nThe box jumps 1.8 cm at t = 5 s. The paper reports "
     << "only that both gains coped (video).\n\n"
     << "| λ | peak error after the jump | back below 5 px after | steady-state error |\n|---|---|---|---|\n";
  for (const char* file : {"sudden_displacement.toml", "sudden_displacement_lambda10.toml"}) {
    const Scenario sc = runner.scenario(file);
    const RunResult r = runner.run(sc, std::string("exp4_") + sc.name, true);
    const double jump_s = sc.conveyor.displacements.empty() ? 0 : sc.conveyor.displacements.front().time_s;
    double peak = 0, recovered = -1;
    for (const RunSample& s : r.samples) {
      if (s.t_s < jump_s) continue;
      peak = std::max(peak, s.error_rms_px);
      if (recovered < 0 && s.t_s > jump_s + 0.05 && s.error_rms_px < kConvergedPx) recovered = s.t_s - jump_s;
    }
    md << "| " << sc.controller.lambda << " | " << fmt("%.0f px", peak) << " | "
       << (recovered >= 0 ? fmt("%.2f s", recovered) : "never") << " | " << describe(outcomeOf(r, sc.duration_s)) << " |\n";
  }
  md << "\n" << runner.figureLinks("exp4_sudden_displacement");

  // --- 5. Classic compensations (not run in the paper) -----------------------------------------
  progress << "Experiment 5: PI and Kalman-filter feedforward on the same scenarios\n";
  md << "## 5. Classic compensations on the same scenarios\n\nThe paper cites integral action and a Kalman-filter "
     << "feedforward (constant-velocity target model) without running them; here they are, in the same firmware "
     << "and on the same starts.\n\n| scenario | ILVS | PI (k_i = 1) | Kalman feedforward | plain VS λ = 5 |\n|---|---|---|---|---|\n";
  for (const char* file : {"similar_start.toml", "unseen_position.toml", "unseen_position_orientation.toml",
                           "sudden_displacement.toml"}) {
    const Scenario sc = runner.scenario(file);
    md << "| " << sc.name;
    for (auto [kind, lambda] : {std::pair{ControllerKind::kIlvs, 2.0}, std::pair{ControllerKind::kIntegral, 2.0},
                                std::pair{ControllerKind::kKalman, 2.0}, std::pair{ControllerKind::kIbvs, 5.0}}) {
      const Scenario variant = withController(sc, kind, lambda);
      const RunResult r = runner.run(variant, std::string("exp5_") + sc.name + "_" + toString(kind), false);
      const TrackingOutcome o = outcomeOf(r, variant.duration_s);
      md << " | " << describe(o)
         << (o.first_below_5px_s >= 0 && !o.lost ? fmt(" (5 px at %.1f s)", o.first_below_5px_s) : "");
    }
    md << " |\n";
  }
  md << "\n";

  // --- 6. Monte Carlo ---------------------------------------------------------------------------
  progress << "Experiment 6: Monte Carlo, " << options.monte_carlo_runs << " random starts per envelope\n";
  Scenario mc = runner.scenario("similar_start.toml");
  mc.camera.source = FeatureSource::kIdeal;
  mc.camera.pixel_noise_px = 0.3;
  const Eigen::Vector3d nominal = mc.conveyor.start_m + Eigen::Vector3d(0, 0, depth_m);
  // Random starts (seeded) in an envelope around the demonstrations, solved to joint positions.
  auto drawStarts = [&](double yaw_deg, std::uint64_t seed) {
    ArmSim arm(options.urdf_path);
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> lateral(-0.03, 0.03), height(0.0, 0.05), yaw(-yaw_deg, yaw_deg);
    std::vector<JointVector> starts;
    while (static_cast<int>(starts.size()) < options.monte_carlo_runs) {
      const Eigen::Vector3d p = nominal + Eigen::Vector3d(lateral(rng), lateral(rng), height(rng));
      const Eigen::Isometry3d target = cameraLookingDown(p, (90.0 + yaw(rng)) * kDeg);
      const Eigen::VectorXd q = solveCameraPose(arm, target, mc.q0);
      arm.setJointPositions(q);
      if ((arm.cameraPose().translation() - p).norm() < 1e-6) starts.push_back(q);
    }
    return starts;
  };
  struct Envelope {
    std::string name;
    std::vector<JointVector> starts;
  };
  const std::vector<Envelope> envelopes = {
      {"position only (the demonstrated orientation)", drawStarts(0.0, options.seed)},
      {"position and yaw ±" + fmt("%.0f", options.monte_carlo_yaw_deg) + "°",
       drawStarts(options.monte_carlo_yaw_deg, options.seed + 1)}};
  struct Task {
    const Envelope* envelope;
    const char* name;
    ControllerKind kind;
    double lambda;
    int success = 0;
    std::vector<double> times, errors;
  };
  std::vector<Task> tasks;
  for (const Envelope& e : envelopes) {
    for (auto [name, kind, lambda] : {std::tuple{"ILVS", ControllerKind::kIlvs, 2.0},
                                      std::tuple{"PI", ControllerKind::kIntegral, 2.0},
                                      std::tuple{"Kalman feedforward", ControllerKind::kKalman, 2.0},
                                      std::tuple{"plain VS, λ = 5", ControllerKind::kIbvs, 5.0}}) {
      tasks.push_back(Task{&e, name, kind, lambda, 0, {}, {}});
    }
  }
  // Independent runs: spread over the cores; each task's result is the same whatever the order.
  std::atomic<std::size_t> next{0};
  auto worker = [&] {
    for (std::size_t t = next++; t < tasks.size(); t = next++) {
      Task& task = tasks[t];
      const Scenario variant = withController(mc, task.kind, task.lambda);
      ArmScene scene(variant, model, options.urdf_path);
      for (const JointVector& q0 : task.envelope->starts) {
        const TrackingOutcome o = outcomeOf(runOverLink(scene, variant, model, options.link, q0), variant.duration_s);
        if (!o.lost && o.steady_state_px < kConvergedPx) {
          ++task.success;
          task.times.push_back(o.first_below_5px_s);
          task.errors.push_back(o.steady_state_px);
        }
      }
    }
  };
  // One firmware process per run on a shared bus: those runs go one at a time.
  const unsigned threads = options.link.can_interface.empty()
                               ? std::max(1u, std::min(4u, std::thread::hardware_concurrency()))
                               : 1u;
  std::vector<std::thread> pool;
  for (unsigned i = 0; i < threads; ++i) pool.emplace_back(worker);
  for (std::thread& th : pool) th.join();

  md << "## 6. Monte Carlo: " << options.monte_carlo_runs << " random starts per envelope\n\n"
     << "Camera starts uniform in ±3 cm (x, y) and 0–5 cm above Z* around the tag, looking down with the "
     << "demonstrated orientation or yawed within ±" << fmt("%.0f", options.monte_carlo_yaw_deg) << "° of it; ideal "
     << "projection with 0.3 px Gaussian corner noise (seeds " << options.seed << ", " << options.seed + 1
     << "). Success: the tag never left the view and the last 2 s average below 5 px.\n\n"
     << "| envelope | controller | success | time to < 5 px, median (p90) | steady-state error, median (p90) |\n"
     << "|---|---|---|---|---|\n";
  for (const Task& task : tasks) {
    progress << "  " << task.envelope->name << ", " << task.name << ": " << task.success << "/"
             << task.envelope->starts.size() << "\n";
    md << "| " << task.envelope->name << " | " << task.name << " | " << task.success << " / "
       << task.envelope->starts.size() << " | "
       << (task.times.empty() ? "—" : fmt("%.2f s (%.2f s)", percentile(task.times, 0.5), percentile(task.times, 0.9)))
       << " | "
       << (task.errors.empty() ? "—" : fmt("%.3f px (%.3f px)", percentile(task.errors, 0.5), percentile(task.errors, 0.9)))
       << " |\n";
  }
  md << "\nPlain VS with λ = 5 keeps its constant offset of about V/λ (see experiment 1), so it never meets the "
     << "5 px criterion. A static map ρ̂(ε) only knows what the demonstrations showed: starts yawed away from "
     << "the demonstrated orientation put ε where the demonstrations never went, and the GMR's local linear "
     << "models extrapolate there; compare the two envelopes. The paper makes the same point for belt speeds "
     << "(re-training needed).\n";
  report.markdown = md.str();
  return report;
}

}  // namespace ilvs::sim
