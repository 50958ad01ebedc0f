// Experiment 6: random starts around the demonstrations, with and without yaw. A start from which
// the oracle itself fails (the tag lost on the way), or whose first frame does not show the tag
// (seenAtStart), is infeasible: reported, and not counted against any controller.
#include <random>
#include <tuple>

#include "arm_sim.hpp"
#include "parallel.hpp"
#include "report_kit.hpp"

namespace ilvs::sim {

void monteCarloExperiment(Runner& runner, std::ostream& md) {
  const ExperimentOptions& options = runner.options();
  const ModelView& model = runner.model();
  runner.say("Experiment 6: Monte Carlo, " + std::to_string(options.monte_carlo_runs) + " random starts per envelope\n");
  Scenario mc = runner.scenario("similar_start.toml");
  mc.camera.source = FeatureSource::kIdeal;
  mc.camera.pixel_noise_px = 0.3;
  mc.stop_when_lost = true;  // a lost run's outcome is known then
  const Eigen::Vector3d nominal = mc.conveyor.start_m + Eigen::Vector3d(0, 0, model.geometry->depth_m);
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
    std::vector<bool> succeeded;  // per start
    std::vector<bool> seen_at_start;
    std::vector<double> times, errors;
    int kept = 0;                     // starts that kept the tag to the end (success or not)
    std::vector<double> kept_errors;  // their steady-state errors
  };
  std::vector<Task> tasks;
  for (const Envelope& e : envelopes) {
    for (auto [name, kind, lambda] : {std::tuple{"oracle (eq. 3)", ControllerKind::kOracle, 2.0},
                                      std::tuple{"ILVS", ControllerKind::kIlvs, 2.0},
                                      std::tuple{"PI", ControllerKind::kIntegral, 2.0},
                                      std::tuple{"Kalman feedforward", ControllerKind::kKalman, 2.0},
                                      std::tuple{"plain VS, λ = 5", ControllerKind::kIbvs, 5.0},
                                      std::tuple{"ViSP (vpServo, adaptive gain)", ControllerKind::kVisp, 2.0}}) {
      if (kind == ControllerKind::kVisp && !options.visp) continue;
      tasks.push_back(Task{&e, name, kind, lambda, {}, {}, {}, {}, 0, {}});
    }
  }
  const std::size_t per_envelope = tasks.size() / envelopes.size();
  // Every (controller, start) run is independent and its result the same whatever the order: they
  // are spread over the cores one by one (a controller's 100 starts as one task left a core idle
  // for the last long ones). One firmware process per run on a shared SocketCAN bus: those runs go
  // one at a time.
  struct StartOutcome {
    bool success = false;
    TrackingOutcome outcome;
  };
  const std::size_t starts = static_cast<std::size_t>(options.monte_carlo_runs);
  std::vector<StartOutcome> outcomes(tasks.size() * starts);
  runParallel(
      outcomes.size(),
      [&](std::size_t r) {
        const Task& task = tasks[r / starts];
        const Scenario variant = withController(mc, task.kind, task.lambda);
        ArmScene scene(variant, model, options.urdf_path);
        StartOutcome& out = outcomes[r];
        out.outcome = outcomeOf(runOverLink(scene, variant, model, options.link, task.envelope->starts[r % starts]),
                                variant.duration_s);
        out.success = !out.outcome.lost && out.outcome.steady_state_px < kConvergedPx;
      },
      &runner.progress(), "experiment 6 runs", options.link.can_interface.empty() ? 0u : 1u, 30.0);
  for (std::size_t r = 0; r < outcomes.size(); ++r) {  // in start order, per controller
    Task& task = tasks[r / starts];
    task.succeeded.push_back(outcomes[r].success);
    task.seen_at_start.push_back(seenAtStart(outcomes[r].outcome, mc.camera));
    if (outcomes[r].success) {
      task.times.push_back(outcomes[r].outcome.first_below_5px_s);
      task.errors.push_back(outcomes[r].outcome.steady_state_px);
    }
    if (!outcomes[r].outcome.lost) {
      ++task.kept;
      task.kept_errors.push_back(outcomes[r].outcome.steady_state_px);
    }
  }

  md << "## 6. Monte Carlo: " << options.monte_carlo_runs << " random starts per envelope\n\n"
     << "Camera starts uniform in ±3 cm (x, y) and 0–5 cm above Z* around the tag, looking down with the "
     << "demonstrated orientation or yawed within ±" << fmt("%.0f", options.monte_carlo_yaw_deg) << "° of it; ideal "
     << "projection with 0.3 px Gaussian corner noise (seeds " << options.seed << ", " << options.seed + 1
     << "). Success: the tag never left the view and the last 2 s average below 5 px. A start from which the "
     << "oracle (eq. 3, the belt's velocity known) fails, or whose first frame does not show the tag, is "
     << "infeasible (experiment 7's rule): a controller's success is counted over the feasible starts only.\n\n"
     << "| envelope | controller | success (all starts) | success (feasible starts) | time to < 5 px, median (p90) | "
        "steady-state error, median (p90) |\n"
     << "|---|---|---|---|---|---|\n";
  for (std::size_t t = 0; t < tasks.size(); ++t) {
    const Task& task = tasks[t];
    const Task& oracle = tasks[t - t % per_envelope];  // the first task of each envelope
    int success = 0, feasible = 0, feasible_success = 0;
    for (std::size_t i = 0; i < task.succeeded.size(); ++i) {
      success += task.succeeded[i];
      const bool feasible_start = oracle.succeeded[i] && oracle.seen_at_start[i];
      feasible += feasible_start;
      feasible_success += feasible_start && task.succeeded[i];
    }
    runner.say("  " + task.envelope->name + ", " + task.name + ": " + std::to_string(success) + "/" +
               std::to_string(task.envelope->starts.size()) + "\n");
    md << "| " << task.envelope->name << " | " << task.name << " | " << success << " / " << task.envelope->starts.size()
       << " | " << feasible_success << " / " << feasible << " | "
       << (task.times.empty() ? "—" : fmt("%.2f s (%.2f s)", percentile(task.times, 0.5), percentile(task.times, 0.9)))
       << " | "
       << (task.errors.empty() ? "—" : fmt("%.3f px (%.3f px)", percentile(task.errors, 0.5), percentile(task.errors, 0.9)))
       << " |\n";
  }
  md << "\nPlain VS with λ = 5 keeps its constant offset of about V/λ (see experiment 1), so it never meets the "
     << "5 px criterion" << (options.visp ? ". ViSP's law is proportional too, its gain higher near s* (experiment 1), so "
                                             "its offset is about V/λ(0), smaller but above 5 px too" : "");
  for (const Task& task : tasks) {
    if (task.kind != ControllerKind::kVisp) continue;
    md << "; " << task.envelope->name << ", it kept the tag from " << task.kept
       << " of " << task.envelope->starts.size() << " starts, "
       << (task.kept_errors.empty() ? std::string("none to the end")
                                    : fmt("their steady-state error %.1f px median (p90 %.1f px)", percentile(task.kept_errors, 0.5),
                                          percentile(task.kept_errors, 0.9)));
  }
  md << ". A static map ρ̂(ε) only knows what the demonstrations showed: starts yawed away from "
     << "the demonstrated orientation put ε where the demonstrations never went, and the GMR's local linear "
     << "models extrapolate there; compare the two envelopes. The paper makes the same point for belt speeds "
     << "(re-training needed); experiment 7 takes ILVS past it.\n\n";
}

}  // namespace ilvs::sim
