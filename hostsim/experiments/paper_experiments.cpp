// Experiments 1–5: the paper's (Figs. 3, 5–11, Sec. 4.4) and the classic compensations it cites,
// each experiment's runs in parallel (the report is written in order once they are all done).
#include <algorithm>
#include <cmath>
#include <functional>
#include <map>
#include <utility>

#include "parallel.hpp"
#include "visp_controller.hpp"
#include "report_kit.hpp"

namespace ilvs::sim {

namespace {

// Where the camera should be: Z* above the tag's centre (looking down at it).
Eigen::Vector3d desiredCameraPosition(const RunSample& s, double depth_m) { return s.tag_m + Eigen::Vector3d(0, 0, depth_m); }

// One firmware process per run on a shared SocketCAN bus: those runs go one at a time.
unsigned threadsFor(const ExperimentOptions& options) { return options.link.can_interface.empty() ? 0u : 1u; }

struct Job {
  Scenario scenario;
  std::string tag;
  bool figure = false;
  RunResult result;
  // Set by fileJob: the scenario is the file's with this controller, nothing else changed, so a
  // job of the same key gives the same run (the simulation is deterministic): run once, logged under both tags.
  std::string key;
};

std::string runKey(const std::string& file, ControllerKind kind, double lambda) {
  return file + "|" + toString(kind) + "|" + fmt("%.17g", lambda);
}

Job fileJob(Runner& runner, const std::string& file, ControllerKind kind, double lambda, std::string tag, bool figure) {
  Job job{withController(runner.scenario(file), kind, lambda), std::move(tag), figure, {}, {}};
  job.key = runKey(file, kind, lambda);
  return job;
}
// The file's own controller, tagged `tag_prefix` + the scenario's name.
Job fileJob(Runner& runner, const std::string& file, const std::string& tag_prefix, bool figure) {
  Job job{runner.scenario(file), {}, figure, {}, {}};
  job.tag = tag_prefix + job.scenario.name;
  job.key = runKey(file, job.scenario.controller.kind, job.scenario.controller.lambda);
  return job;
}

// The keyed runs of the experiments so far.
struct SharedRuns {
  std::map<std::string, std::pair<std::string, RunResult>> by_key;  // key → (tag, result)
};

void runJobs(Runner& runner, std::vector<Job>& jobs, SharedRuns& shared) {
  std::vector<std::size_t> to_run;
  for (std::size_t i = 0; i < jobs.size(); ++i) {
    if (jobs[i].key.empty() || shared.by_key.count(jobs[i].key) == 0) to_run.push_back(i);
  }
  runParallel(
      to_run.size(),
      [&](std::size_t t) {
        Job& job = jobs[to_run[t]];
        job.result = runner.run(job.scenario, job.tag, job.figure);
      },
      nullptr, "", threadsFor(runner.options()));
  for (Job& job : jobs) {
    if (job.key.empty()) continue;
    const auto it = shared.by_key.find(job.key);
    if (it == shared.by_key.end()) {
      shared.by_key.emplace(job.key, std::make_pair(job.tag, job.result));
    } else if (it->second.first != job.tag) {
      job.result = it->second.second;
      runner.reuse(job.result, job.scenario, job.tag, it->second.first, job.figure);
    }
  }
}

// ViSP's servo law (hostsim/visp, docs/visp.md): the peer row of every table.
constexpr const char* kVispName = "ViSP (vpServo, adaptive gain)";

std::string vispNote(const TrackingOutcome& visp, const TrackingOutcome& vs5) {
  const AdaptiveGain g = defaultVispAdaptiveGain();
  return "ViSP's own law (vpServo, eye-in-hand, the desired interaction matrix; docs/visp.md) with its adaptive gain " +
         fmt("λ(0) = %.0f, λ(∞) = %.0f, λ'(0) = %.0f", g.at_zero, g.at_infinity, g.slope_at_zero) +
         ": a proportional law too, so it lags the box by about V/λ(0), and " + describe(visp) +
         " against plain VS λ = 5's " + describe(vs5) + ". It has no estimate of the target's motion to feed forward.";
}

std::string fiveAt(const TrackingOutcome& o) {
  return o.first_below_5px_s >= 0 ? fmt("%.2f s", o.first_below_5px_s) : "never";
}

void experiment1(Runner& runner, std::ostream& md, ExperimentReport& report, SharedRuns& shared) {
  runner.say("Experiment 1: plain VS with lambda = 1, 2, 5 against ILVS\n");
  const bool figures = !runner.options().quick;
  struct Entry {
    const char* name;
    ControllerKind kind;
    double lambda;
  };
  std::vector<Entry> entries = {{"plain VS, λ = 1", ControllerKind::kIbvs, 1},
                                {"plain VS, λ = 2", ControllerKind::kIbvs, 2},
                                {"plain VS, λ = 5", ControllerKind::kIbvs, 5},
                                {"ILVS, λ = 2", ControllerKind::kIlvs, 2},
                                {kVispName, ControllerKind::kVisp, 2}};
  if (!runner.options().visp) entries.pop_back();
  const std::size_t rows = entries.size();
  std::vector<Job> jobs;
  for (const Entry& e : entries) {
    const std::string tag = e.kind == ControllerKind::kVisp
                                ? std::string("exp1_visp")
                                : std::string("exp1_") + (e.kind == ControllerKind::kIlvs ? "ilvs" : "vs") + "_lambda" +
                                      std::to_string(static_cast<int>(e.lambda));
    jobs.push_back(fileJob(runner, "similar_start.toml", e.kind, e.lambda, tag, figures));
  }
  runJobs(runner, jobs, shared);
  md << "## 1. Plain VS against ILVS (paper Fig. 3)\n\nFrom the similar start (`similar_start.toml`).\n\n"
     << "| controller | steady-state error | time to < 5 px | paper |\n|---|---|---|---|\n";
  std::vector<TrackingOutcome> outcome;
  for (std::size_t i = 0; i < rows; ++i) {
    outcome.push_back(outcomeOf(jobs[i].result, jobs[i].scenario.duration_s));
    const ControllerKind kind = entries[i].kind;
    md << "| " << entries[i].name << " | " << describe(outcome[i]) << " | " << fiveAt(outcome[i]) << " | "
       << (kind == ControllerKind::kIlvs ? "≈ 0 (converges)" : kind == ControllerKind::kVisp ? "—" : "constant non-zero error")
       << " |\n";
  }
  const TrackingOutcome &vs1 = outcome[0], &vs2 = outcome[1], &vs5 = outcome[2], &ilvs = outcome[3];
  const bool ilvs_ok = !ilvs.lost && ilvs.steady_state_px < 2.0;
  const bool order_ok = tracksBetter(ilvs, vs5) && tracksBetter(vs5, vs2) && tracksBetter(vs2, vs1);
  report.ordering_violations = (ilvs_ok ? 0 : 1) + (order_ok ? 0 : 1);
  md << "\nHeadline ordering (ILVS below 2 px, and ILVS better than λ = 5, better than λ = 2, better than λ = 1): **"
     << (ilvs_ok && order_ok ? "holds" : "violated") << "**. Plain VS lags the box by about V/λ: 10, 5 and 2 cm for "
     << "λ = 1, 2, 5; at Z* the view is only 12.4 cm × 6.9 cm, so λ = 1 and 2 lose the tag (as reported above) "
     << "while λ = 5 keeps it at a constant offset. The paper's Fig. 3 shows all three keeping the tag in "
     << "view; with this camera at Z*, the lag of λ ≤ 2 does not fit in the image.\n\n"
     << (rows > 4 ? vispNote(outcome[4], vs5) + "\n\n" : std::string());
  if (figures) md << runner.figureLinks("exp1_vs_lambda5") << runner.figureLinks("exp1_ilvs_lambda2") << (rows > 4 ? runner.figureLinks("exp1_visp") : std::string());
}

void experiment2(Runner& runner, std::ostream& md, SharedRuns& shared) {
  runner.say("Experiment 2: the same start as the first demonstration\n");
  const Scenario same = runner.scenario("same_as_demo.toml");
  Scenario demonstration = withController(same, ControllerKind::kOracle, 2);  // as recorded: ideal features
  demonstration.camera.source = FeatureSource::kIdeal;
  std::vector<Job> jobs = {{same, "exp2_same_as_demo", true, {}, {}}, {demonstration, "exp2_demonstration", false, {}, {}}};
  runJobs(runner, jobs, shared);
  const RunResult& same_run = jobs[0].result;
  const RunResult& demo_run = jobs[1].result;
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
}

void experiment3(Runner& runner, std::ostream& md, SharedRuns& shared) {
  runner.say("Experiment 3: unseen starts\n");
  const double depth_m = runner.model().geometry->depth_m;
  std::vector<Job> jobs;
  for (const char* file : {"similar_start.toml", "unseen_position.toml", "unseen_position_orientation.toml"}) {
    jobs.push_back(fileJob(runner, file, "exp3_", true));
  }
  runJobs(runner, jobs, shared);
  md << "## 3. Unseen starts (paper Figs. 6–11)\n\nOnce the image error first falls below 5 px: the image error "
     << "(mean over the corners of their distance to s*) and the camera's distance to its desired position "
     << "(Z* above the tag), mean ± standard deviation over that phase.\n\n"
     << "| start | reaches 5 px at | image error | camera position error |\n|---|---|---|---|\n";
  std::vector<double> all_image, all_position;
  for (const Job& job : jobs) {
    const TrackingOutcome o = outcomeOf(job.result, job.scenario.duration_s);
    std::vector<double> image, position;
    for (const RunSample& s : job.result.samples) {
      if (o.first_below_5px_s < 0 || s.t_s < o.first_below_5px_s || !s.visible) continue;
      image.push_back(cornerErrorPx(s.s_px, runner.desired()));
      position.push_back(1e3 * (s.world_T_cam.translation() - desiredCameraPosition(s, depth_m)).norm());
    }
    all_image.insert(all_image.end(), image.begin(), image.end());
    all_position.insert(all_position.end(), position.begin(), position.end());
    md << "| " << job.scenario.name << " | " << fiveAt(o) << " | " << pm(meanStd(image)) << " px | "
       << pm(meanStd(position)) << " mm |\n";
  }
  md << "| **all three** | | **" << pm(meanStd(all_image)) << " px** | **" << pm(meanStd(all_position))
     << " mm** |\n| paper | | 1.795 ± 0.984 px | 0.475 ± 0.257 mm |\n\n"
     << runner.figureLinks("exp3_unseen_position") << runner.figureLinks("exp3_unseen_position_orientation");
}

void experiment4(Runner& runner, std::ostream& md, SharedRuns& shared) {
  runner.say("Experiment 4: sudden displacement\n");
  std::vector<Job> jobs;
  for (const char* file : {"sudden_displacement.toml", "sudden_displacement_lambda10.toml"}) {
    jobs.push_back(fileJob(runner, file, "exp4_", true));
  }
  runJobs(runner, jobs, shared);
  md << "## 4. Sudden displacement of the box (paper Sec. 4.4)\n\nThe box jumps 1.8 cm at t = 5 s. The paper reports "
     << "only that both gains coped (video).\n\n"
     << "| λ | peak error after the jump | back below 5 px after | steady-state error |\n|---|---|---|---|\n";
  for (const Job& job : jobs) {
    const Scenario& sc = job.scenario;
    const double jump_s = sc.conveyor.displacements.empty() ? 0 : sc.conveyor.displacements.front().time_s;
    double peak = 0, recovered = -1;
    for (const RunSample& s : job.result.samples) {
      if (s.t_s < jump_s) continue;
      peak = std::max(peak, s.error_rms_px);
      if (recovered < 0 && s.t_s > jump_s + 0.05 && s.error_rms_px < kConvergedPx) recovered = s.t_s - jump_s;
    }
    md << "| " << sc.controller.lambda << " | " << fmt("%.0f px", peak) << " | "
       << (recovered >= 0 ? fmt("%.2f s", recovered) : "never") << " | " << describe(outcomeOf(job.result, sc.duration_s))
       << " |\n";
  }
  md << "\n" << runner.figureLinks("exp4_sudden_displacement");
}

void experiment5(Runner& runner, std::ostream& md, SharedRuns& shared) {
  runner.say("Experiment 5: PI and Kalman-filter feedforward on the same scenarios\n");
  std::vector<std::pair<ControllerKind, double>> controllers = {
      {ControllerKind::kIlvs, 2.0}, {ControllerKind::kIntegral, 2.0}, {ControllerKind::kKalman, 2.0}, {ControllerKind::kIbvs, 5.0}};
  if (runner.options().visp) controllers.emplace_back(ControllerKind::kVisp, 2.0);
  std::vector<Job> jobs;
  for (const char* file : {"similar_start.toml", "unseen_position.toml", "unseen_position_orientation.toml",
                           "sudden_displacement.toml"}) {
    const std::string name = runner.scenario(file).name;
    for (const auto& [kind, lambda] : controllers) {
      jobs.push_back(fileJob(runner, file, kind, lambda, std::string("exp5_") + name + "_" + toString(kind), false));
    }
  }
  runJobs(runner, jobs, shared);
  md << "## 5. Classic compensations on the same scenarios\n\nThe paper cites integral action and a Kalman-filter "
     << "feedforward (constant-velocity target model) without running them; here they are, in the same firmware "
     << "and on the same starts" << (runner.options().visp ? ", with ViSP's law beside them" : "")
     << ".\n\n| scenario | ILVS | PI (k_i = 1) | Kalman feedforward | plain VS λ = 5 |"
     << (runner.options().visp ? std::string(" ") + kVispName + " |" : "") << "\n|---|";
  for (std::size_t c = 0; c < controllers.size(); ++c) md << "---|";
  md << "\n";
  for (std::size_t i = 0; i < jobs.size(); ++i) {
    if (i % controllers.size() == 0) md << "| " << jobs[i].scenario.name;
    const TrackingOutcome o = outcomeOf(jobs[i].result, jobs[i].scenario.duration_s);
    md << " | " << describe(o) << (o.first_below_5px_s >= 0 && !o.lost ? fmt(" (5 px at %.1f s)", o.first_below_5px_s) : "");
    if (i % controllers.size() == controllers.size() - 1) md << " |\n";
  }
  md << "\n";
}

}  // namespace

void paperExperiments(Runner& runner, std::ostream& md, ExperimentReport& report) {
  SharedRuns shared;  // exp 5 meets exp 1, 3 and 4's ILVS runs again, exp 3 exp 1's
  experiment1(runner, md, report, shared);
  if (runner.options().quick) return;
  experiment2(runner, md, shared);
  experiment3(runner, md, shared);
  experiment4(runner, md, shared);
  experiment5(runner, md, shared);
}

}  // namespace ilvs::sim
