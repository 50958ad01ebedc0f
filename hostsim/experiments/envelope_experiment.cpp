// Experiment 7: every controller on the same seeded cases over the envelope (envelope.hpp), judged
// against the oracle case by case, and the ablation of ILVS+ (which part earns what). A case the
// oracle fails is infeasible: reported, counted against no one.
#include <fstream>
#include <algorithm>
#include <array>
#include <cmath>
#include <fstream>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "envelope.hpp"
#include "ilvs_plus_replay.hpp"
#include "loaded_model.hpp"
#include "parallel.hpp"
#include "report_kit.hpp"

namespace ilvs::sim {

namespace {

constexpr double kStepRecoveryPx = 1.0, kStepRecoveryLimit_s = 1.5;  // the targets
constexpr double kErrorRatio = 1.5, kErrorSlackPx = 0.1;

// Rows the report compares by name.
constexpr const char* kPaperIlvsRow = "ILVS (paper)";
constexpr const char* kEnvelopeIlvsRow = "ILVS (paper), envelope demonstrations";
constexpr const char* kVispRow = "ViSP (vpServo, adaptive gain)";
constexpr const char* kTrustPinnedRow = "ILVS+, trust pinned to 1 (the lag test alone)";
constexpr const char* kNoiseOffRow = "ILVS+, no noise estimate";
constexpr const char* kDelayOffRow = "ILVS+, sets taken as if now";
constexpr const char* kDaggerRow = "ILVS+ with 2 DAgger rounds";
constexpr const char* kRawInputRow = "ILVS+, raw trust input";
constexpr const char* kFixedSensorRow = "ILVS+, trained at one sensor";

// A controller of the table: a kind and the model it runs (ILVS+ variants differ in their tables).
struct Row {
  std::string name;
  std::string what;  // one line for the ablation's table
  ControllerKind kind;
  const ModelView* model;
  std::size_t case_stride = 1;  // runs every this-th case only (an ablation row too costly for all)
};

// ILVS+'s tables with the fade pinned: weight 0 everywhere (the learned term off: the fast
// filter's feedforward alone, with κ ε and κ_u ε, the fallback) or 1 everywhere (never faded). The CRC is the
// variant's own, as a model file of these tables would carry.
struct PinnedFade {
  IlvsPlusTables tables{};
  ModelView view;
  PinnedFade(const ModelView& base, bool learned_on) : tables(*base.plus), view(base) {
    const Scalar far = learned_on ? Scalar(-1e30) : Scalar(1e30);
    tables.fade_zero_log_density = far;
    tables.fade_full_log_density = far + std::abs(far) * Scalar(0.5);  // above the zero one, as validate() asks
    view.plus = &tables;
    view.crc32 = modelCrc(view);
  }
};

// ILVS+'s tables with the learned trust pinned to 1 (τ(ε, Δ) = 1 everywhere): every output mean
// where the output scaling maps to 1, no gain. The density p(ε, Δ) depends on the input side alone,
// so the fade is ILVS+'s own; the slow filter is then trusted wherever the fade and the lag test
// (the hand rule) allow.
struct PinnedTrust {
  std::array<GmrComponentT<Scalar, kIlvsPlusInputDim, kIlvsPlusOutputDim>, kGmrMaxComponents> components{};
  GmrScalingT<Scalar, kIlvsPlusInputDim, kIlvsPlusOutputDim> scaling{};
  ModelView view;
  explicit PinnedTrust(const ModelView& base) : scaling(*base.plus_gmr.scaling), view(base) {
    const Scalar one_standardized = (Scalar(1) - scaling.output_shift[0]) / scaling.output_scale[0];
    for (int k = 0; k < base.plus_gmr.count; ++k) {
      components[static_cast<std::size_t>(k)] = base.plus_gmr.components[k];
      for (auto& row : components[static_cast<std::size_t>(k)].gain)
        for (Scalar& g : row) g = 0;
      components[static_cast<std::size_t>(k)].output_mean[0] = one_standardized;
    }
    view.plus_gmr.components = components.data();
    view.plus_gmr.scaling = &scaling;
    view.crc32 = modelCrc(view);
  }
};

// ILVS+'s tables with a part of its sensor handling off (IlvsPlusTables::estimate_noise,
// delay_update), the model otherwise the same (not retrained).
struct SensorHandlingOff {
  IlvsPlusTables tables{};
  ModelView view;
  SensorHandlingOff(const ModelView& base, bool noise_off, bool delay_off) : tables(*base.plus), view(base) {
    if (noise_off) tables.estimate_noise = 0;
    if (delay_off) tables.delay_update = 0;
    view.plus = &tables;
    view.crc32 = modelCrc(view);
  }
};

// Ideal cases' corner noise bins for the per-level medians [px]: [0.1, 0.2), [0.2, 0.5), [0.5, 1), [1, 2].
constexpr double kNoiseBinEdges[] = {0.1, 0.2, 0.5, 1.0, 2.0001};
constexpr int kNoiseBins = 4;
constexpr const char* kNoiseBinNames[kNoiseBins] = {"0.1–0.2 px", "0.2–0.5 px", "0.5–1 px", "1–2 px"};
int noiseBinOf(const EnvelopeCase& c) {
  if (c.scenario.camera.source != FeatureSource::kIdeal) return -1;
  for (int b = 0; b < kNoiseBins; ++b)
    if (c.noise_px >= kNoiseBinEdges[b] && c.noise_px < kNoiseBinEdges[b + 1]) return b;
  return -1;
}

struct CaseRun {
  bool success = false;
  TrackingOutcome outcome;
  double recovered_s = std::numeric_limits<double>::quiet_NaN();  // after a speed step: below 1 px for good
  long steps = 0, faded_steps = 0;                                // ILVS+: steps with w < 1
};

CaseRun runCase(const EnvelopeCase& c, const Row& row, const ExperimentOptions& options) {
  Scenario sc = c.scenario;
  sc.controller.kind = row.kind;
  sc.stop_when_lost = true;
  ArmScene scene(sc, *row.model, options.urdf_path);
  const RunResult result = runOverLink(scene, sc, *row.model, options.link, sc.q0);
  // Named cases (or the reduced check's) with a logs folder: ILVS+'s law replayed, to see why it did what it did.
  if ((!options.envelope_case_ids.empty() || options.quick_envelope) && !options.logs_dir.empty() &&
      row.kind == ControllerKind::kIlvsPlus &&
      row.name == "ILVS+") {
    writeIlvsPlusLawLog(options.logs_dir + "/envelope_" + std::to_string(c.id) + "_law.csv", result, *row.model, sc);
  }
  CaseRun out;
  out.outcome = outcomeOf(result, sc.duration_s);
  out.success = !out.outcome.lost && out.outcome.steady_state_px < kConvergedPx;
  if (c.profile == SpeedProfile::kStep) out.recovered_s = recoveredAfterChangeS(c, result, kStepRecoveryPx);
  if (row.kind == ControllerKind::kIlvsPlus) {
    for (const ReplayedStep& step : replayIlvsPlus(result, *row.model, sc.controller.rate_hz, sc.controller.lambda)) {
      if (!step.law_evaluated) continue;
      ++out.steps;
      out.faded_steps += step.law.fade < Scalar(1);
    }
  }
  return out;
}

// A case is feasible when the oracle succeeds on it from a start whose first frame showed the tag.
std::vector<bool> feasibleCases(const std::vector<CaseRun>& oracle, const std::vector<EnvelopeCase>& cases) {
  std::vector<bool> feasible(cases.size());
  for (std::size_t i = 0; i < cases.size(); ++i)
    feasible[i] = oracle[i].success && seenAtStart(oracle[i].outcome, cases[i].scenario.camera);
  return feasible;
}

std::string pxOrDash(double v) { return std::isfinite(v) ? fmt("%.3f px", v) : std::isinf(v) ? "failed" : "—"; }
std::string sOrDash(double v) { return std::isfinite(v) ? fmt("%.2f s", v) : std::isinf(v) ? "never" : "—"; }

// What a row measured over the feasible cases.
struct Summary {
  int feasible = 0, success = 0, within_ratio = 0, error_cases = 0;
  int steps = 0, steps_recovered = 0;
  double median_px = NAN, p90_px = NAN, median_5px_s = NAN, worst_recovery_s = NAN, faded_percent = NAN;
  std::array<double, kNoiseBins> bin_median_px{NAN, NAN, NAN, NAN};
  std::array<int, kNoiseBins> bin_cases{0, 0, 0, 0};
};

// A speed step the oracle itself tracks below kStepRecoveryPx within kStepRecoveryLimit_s: at high
// corner noise the oracle's own error stays above 1 px, and a step it does not recover is no target.
bool stepFeasible(const CaseRun& oracle) {
  return oracle.recovered_s >= 0 && oracle.recovered_s <= kStepRecoveryLimit_s;
}

// Over every `stride`-th case (a row run on those only, or another row on the same ones); `feasible`
// per case (see feasibleCases()), `oracle` the reference row's runs.
Summary summarize(const std::vector<CaseRun>& runs, const std::vector<CaseRun>& oracle, const std::vector<bool>& feasible,
                  const std::vector<EnvelopeCase>& cases, std::size_t stride = 1) {
  Summary s;
  std::vector<double> errors, times;
  std::array<std::vector<double>, kNoiseBins> bin_errors;
  long steps = 0, faded = 0;
  double worst = 0;
  for (std::size_t i = 0; i < runs.size(); i += stride) {
    steps += runs[i].steps;
    faded += runs[i].faded_steps;
    if (!feasible[i]) continue;
    ++s.feasible;
    s.success += runs[i].success;
    if (runs[i].outcome.first_below_5px_s >= 0 && !runs[i].outcome.lost) times.push_back(runs[i].outcome.first_below_5px_s);
    if (cases[i].profile == SpeedProfile::kStep && stepFeasible(oracle[i])) {
      ++s.steps;
      const double r = runs[i].recovered_s;
      const bool ok = runs[i].success && r >= 0 && r <= kStepRecoveryLimit_s;
      s.steps_recovered += ok;
      worst = std::max(worst, r >= 0 ? r : std::numeric_limits<double>::infinity());
    }
    ++s.error_cases;  // every feasible case, rendered too: the targets are the oracle's on the same sensor
    const double e = runs[i].success ? runs[i].outcome.steady_state_px : std::numeric_limits<double>::infinity();
    errors.push_back(e);
    s.within_ratio += e <= kErrorRatio * oracle[i].outcome.steady_state_px + kErrorSlackPx;
    if (const int b = noiseBinOf(cases[i]); b >= 0) bin_errors[static_cast<std::size_t>(b)].push_back(e);
  }
  for (int b = 0; b < kNoiseBins; ++b) {
    s.bin_cases[static_cast<std::size_t>(b)] = static_cast<int>(bin_errors[static_cast<std::size_t>(b)].size());
    s.bin_median_px[static_cast<std::size_t>(b)] = percentile(bin_errors[static_cast<std::size_t>(b)], 0.5);
  }
  s.median_px = percentile(errors, 0.5);
  s.p90_px = percentile(errors, 0.9);
  s.median_5px_s = percentile(times, 0.5);
  s.worst_recovery_s = s.steps > 0 ? worst : NAN;
  if (steps > 0) s.faded_percent = 100.0 * faded / steps;
  return s;
}

}  // namespace

void envelopeExperiment(Runner& runner, std::ostream& md, ExperimentReport& report) {
  const ExperimentOptions& options = runner.options();
  const ModelView& model = runner.model();
  const Scenario base = readScenario(options.scenario_dir + "/similar_start.toml");
  EnvelopeOptions envelope;
  envelope.count = options.envelope_cases;
  envelope.seed = options.envelope_seed;
  std::vector<EnvelopeCase> cases;
  if (options.quick_envelope) {
    // The reduced CI check: two belt speeds off the trained one, a yawed start, a speed step.
    Scenario ideal = base;
    ideal.camera.source = FeatureSource::kIdeal;
    auto add = [&](SpeedProfile profile, double speed, double changed, double yaw) {
      EnvelopeCase c;
      c.id = static_cast<int>(cases.size());
      c.profile = profile;
      c.speed_mps = speed;
      c.changed_speed_mps = changed;
      c.lateral_x_m = 0.01;
      c.lateral_y_m = -0.01;
      c.above_m = 0.02;
      c.yaw_deg = yaw;
      cases.push_back(envelopeCase(ideal, model.geometry->depth_m, options.urdf_path, c, envelope));
    };
    add(SpeedProfile::kConstant, 0.05, 0, 5);
    add(SpeedProfile::kConstant, 0.15, 0, -5);
    add(SpeedProfile::kConstant, 0.1, 0, 25);
    add(SpeedProfile::kStep, 0.1, 0.15, 0);
  } else {
    cases = drawEnvelope(base, model.geometry->depth_m, options.urdf_path, envelope);
    if (!options.envelope_case_ids.empty()) {
      // A few drawn cases alone, as they were drawn (the draw is the same, the others are not run).
      std::vector<EnvelopeCase> chosen;
      for (const int id : options.envelope_case_ids) {
        if (id < 0 || id >= static_cast<int>(cases.size())) {
          throw std::runtime_error("--envelope-case-ids: no case " + std::to_string(id) + " among " +
                                   std::to_string(cases.size()));
        }
        chosen.push_back(cases[static_cast<std::size_t>(id)]);
      }
      cases = std::move(chosen);
    }
  }

  // The ablation's models: the paper's GMM trained on the oracle's envelope runs, ILVS+ after its
  // first (oracle) round only, and ILVS+ with its fade pinned.
  std::unique_ptr<LoadedModel> dagger, envelope_ilvs, raw_input, fixed_sensor;
  if (!options.plus_dagger_model.empty()) dagger = LoadedModel::fromFile(options.plus_dagger_model);
  if (!options.plus_raw_input_model.empty()) raw_input = LoadedModel::fromFile(options.plus_raw_input_model);
  if (!options.plus_fixed_sensor_model.empty()) fixed_sensor = LoadedModel::fromFile(options.plus_fixed_sensor_model);
  if (!options.envelope_ilvs_model.empty()) envelope_ilvs = LoadedModel::fromFile(options.envelope_ilvs_model);
  const PinnedFade fallback_only(model, false), never_faded(model, true);
  const PinnedTrust trust_pinned(model);
  const SensorHandlingOff noise_off(model, true, false), delay_off(model, false, true);
  std::vector<Row> rows = {
      {"oracle (eq. 3)", "knows the belt's velocity: the reference", ControllerKind::kOracle, &model},
      {"ILVS+", "everything below together", ControllerKind::kIlvsPlus, &model},
      {"Kalman feedforward", "one filter's estimate fed forward (experiment 5's)", ControllerKind::kKalman, &model},
      {kPaperIlvsRow, "ρ̂(ε), 3 demonstrations", ControllerKind::kIlvs, &model},
      {"PI (k_i = 1)", "integral action", ControllerKind::kIntegral, &model},
      {kVispRow, "ViSP's IBVS, its adaptive gain (docs/visp.md): no estimate of the target's motion",
       ControllerKind::kVisp, &model}};
  if (!options.visp) rows.pop_back();
  const std::size_t base_rows = rows.size();  // the ablation's rows come after these
  if (!options.quick_envelope) {
    if (envelope_ilvs) {
      // Every 4th case: it keeps the tag with errors of tens of pixels, so its runs go to the end
      // (all 200 cost the main job about 80 s more).
      rows.push_back({kEnvelopeIlvsRow,
                      "ρ̂(ε) trained on the oracle's runs of ILVS+'s first round (no filter, no trust); every 4th case",
                      ControllerKind::kIlvs, &envelope_ilvs->view(), 4});
    }
    rows.push_back({"ILVS+, fast filter only", "the fade pinned to 0: −d̂_f − κ ε − κ_u ε, the learned trust never used (the fallback)",
                    ControllerKind::kIlvsPlus, &fallback_only.view});
    rows.push_back({"ILVS+, never faded", "the fade pinned to 1: the learned trust everywhere", ControllerKind::kIlvsPlus,
                    &never_faded.view});
    rows.push_back({kTrustPinnedRow,
                    "the learned trust pinned to 1 (τ = 1): the slow filter trusted wherever the lag test and the fade allow",
                    ControllerKind::kIlvsPlus, &trust_pinned.view});
    rows.push_back({kNoiseOffRow,
                    "the filters' r and q the model's throughout, no estimate of the corner noise (the same model)",
                    ControllerKind::kIlvsPlus, &noise_off.view});
    rows.push_back({kDelayOffRow, "every set taken as if now: the filters ignore its measured age (the same model)",
                    ControllerKind::kIlvsPlus, &delay_off.view});
    if (dagger && dagger->view().hasIlvsPlus()) {
      rows.push_back({kDaggerRow, "two more rounds: ILVS+ drives, the oracle labels, trained on all three",
                      ControllerKind::kIlvsPlus, &dagger->view()});
    }
    if (raw_input && raw_input->view().hasIlvsPlus()) {
      rows.push_back({kRawInputRow, "its trust's input x = (ε, Δ) as measured, not in units of the noise (retrained)",
                      ControllerKind::kIlvsPlus, &raw_input->view()});
    }
    if (fixed_sensor && fixed_sensor->view().hasIlvsPlus()) {
      rows.push_back({kFixedSensorRow, "trained on demonstrations at 0.3 px, 30 Hz, no latency (one sensor)",
                      ControllerKind::kIlvsPlus, &fixed_sensor->view()});
    }
  }
  // The report judges ILVS+ (row 1) against the oracle (row 0) and Kalman (row 2): never fewer rows.
  constexpr std::size_t kJudgedRows = 3;
  if (options.envelope_rows > 0 && static_cast<std::size_t>(options.envelope_rows) < rows.size()) {
    rows.resize(std::max(kJudgedRows, static_cast<std::size_t>(options.envelope_rows)));
  }
  runner.say("Experiment 7: the envelope, " + std::to_string(cases.size()) + " cases × " + std::to_string(rows.size()) +
             " controllers\n");
  std::vector<std::vector<CaseRun>> runs(rows.size(), std::vector<CaseRun>(cases.size()));
  // "Never faded" differs from ILVS+ only where ILVS+'s fade left 1: a run whose fade stayed 1 at
  // every step is, step for step, that run (the simulation is deterministic for a case and a law).
  // It is run only where ILVS+'s faded (a second pass), and copied elsewhere.
  std::size_t never_faded_row = rows.size();
  for (std::size_t r = 0; r < rows.size(); ++r) {
    if (rows[r].model == &never_faded.view) never_faded_row = r;
  }
  std::vector<std::pair<std::size_t, std::size_t>> tasks;  // (row, case)
  for (std::size_t r = 0; r < rows.size(); ++r) {
    if (r == never_faded_row) continue;
    for (std::size_t i = 0; i < cases.size(); i += rows[r].case_stride) tasks.emplace_back(r, i);
  }
  const unsigned threads = options.link.can_interface.empty() ? 0u : 1u;
  auto runTasks = [&](const char* what) {
    runParallel(
        tasks.size(),
        [&](std::size_t t) {
          const auto [r, i] = tasks[t];
          runs[r][i] = runCase(cases[i], rows[r], options);
        },
        &runner.progress(), what, threads, 20.0);
  };
  runTasks("experiment 7 runs");
  std::size_t never_faded_run = 0;
  if (never_faded_row < rows.size()) {
    tasks.clear();
    for (std::size_t i = 0; i < cases.size(); ++i) {
      if (runs[1][i].faded_steps > 0) {
        tasks.emplace_back(never_faded_row, i);
      } else {
        runs[never_faded_row][i] = runs[1][i];
      }
    }
    never_faded_run = tasks.size();
    if (!tasks.empty()) runTasks("experiment 7, never faded, where ILVS+ faded");
  }

  const std::vector<bool> feasible = feasibleCases(runs[0], cases);
  if (!options.logs_dir.empty()) {  // every run's outcome beside its case, for analysis
    std::ofstream csv(options.logs_dir + "/envelope_cases.csv");
    csv << "case,row,profile,speed_mps,source,noise_px,image_noise,exposure_s,rate_hz,latency_s,feasible,success,"
           "steady_state_px,recovered_s\n";
    for (std::size_t r = 0; r < rows.size(); ++r) {
      for (std::size_t i = 0; i < cases.size(); i += rows[r].case_stride) {
        const EnvelopeCase& c = cases[i];
        csv << c.id << ",\"" << rows[r].name << "\"," << toString(c.profile) << "," << c.speed_mps << ","
            << (c.scenario.camera.source == FeatureSource::kRendered ? "rendered" : "ideal") << "," << c.noise_px << ","
            << c.image_noise << "," << c.exposure_s << "," << c.rate_hz << "," << c.latency_s << "," << feasible[i]
            << "," << runs[r][i].success << "," << runs[r][i].outcome.steady_state_px << "," << runs[r][i].recovered_s
            << "\n";
      }
    }
  }
  std::vector<Summary> summaries;
  for (std::size_t r = 0; r < rows.size(); ++r)
    summaries.push_back(summarize(runs[r], runs[0], feasible, cases, rows[r].case_stride));
  const Summary& oracle = summaries[0];
  const Summary& plus = summaries[1];
  const Summary& kalman = summaries[2];
  int rendered = 0, profile_count[4] = {0, 0, 0, 0};
  for (const EnvelopeCase& c : cases) {
    rendered += c.scenario.camera.source == FeatureSource::kRendered;
    ++profile_count[static_cast<int>(c.profile)];
  }

  md << "## 7. The envelope: " << cases.size() << " cases, every controller\n\n";
  if (options.quick_envelope) {
    md << "Reduced check (CI): 0.05 and 0.15 m/s, a start yawed 25° at 0.1 m/s, a step 0.1 → 0.15 m/s; ideal features.\n\n";
  } else {
    md << "Cases drawn with seed " << envelope.seed << " (`hostsim/experiments/envelope.hpp`): belt speed constant in "
       << "0.02–0.2 m/s (" << profile_count[0] << "), a step of ±0.05 m/s at 3.5 s (" << profile_count[1]
       << "), a stop and restart (" << profile_count[2] << "), a slow 4 s ramp (" << profile_count[3]
       << "); camera start ±3 cm lateral, 0–5 cm above Z*, yaw ±30°, tilt ±8°; the sensor drawn per case: camera rate "
       << "15–60 Hz, latency 0–100 ms, " << rendered
       << " cases with rendered images (pixel noise 0.5–6 gray levels, exposure 2–12 ms while the camera and the box "
          "move) and AprilTag detection, the rest the ideal projection with 0.1–2 px of corner noise (log-uniform). "
       << "Each run ends after " << fmt("%.0f", envelope.max_travel_m) << " m of travel or " << fmt("%.0f", envelope.max_duration_s)
       << " s. ILVS+'s demonstrations came from another seed's plan.\n\n";
  }
  // Infeasible: the oracle fails, or the tag was not found in the start's first frame (at an image
  // edge, its white border cut: the detector needs it). Those the oracle tracked, told the belt's
  // velocity from its first feature set on, are listed with what the others did.
  std::vector<std::size_t> unseen_at_start;
  int oracle_failed = 0;
  for (std::size_t i = 0; i < cases.size(); ++i) {
    oracle_failed += !runs[0][i].success;
    if (runs[0][i].success && !feasible[i]) unseen_at_start.push_back(i);
  }
  md << "A case is infeasible when the oracle fails it (" << oracle_failed << ") or when the start's first frame does "
     << "not show the tag (" << unseen_at_start.size() << " more, listed below: until the tag is found, no controller "
     << "measures anything; the oracle is told the belt's velocity): "
     << cases.size() - oracle.feasible << " of " << cases.size() << ". Over the " << oracle.feasible << " feasible cases "
     << "(a failed run counts as an infinite error; the speed steps: the " << oracle.steps << " the oracle itself recovers "
     << "below 1 px within 1.5 s, at its own sensor):\n\n"
     << "| controller | what it adds | success | steady-state error, median (p90) | within 1.5 × oracle + 0.1 px | "
        "after a speed step, < 1 px within 1.5 s | time to < 5 px, median | learned term faded |\n"
     << "|---|---|---|---|---|---|---|---|\n";
  for (std::size_t r = 0; r < rows.size(); ++r) {
    const Summary& s = summaries[r];
    md << "| " << rows[r].name << " | " << rows[r].what << " | " << s.success << " / " << s.feasible << " | "
       << pxOrDash(s.median_px) << " (" << pxOrDash(s.p90_px) << ") | " << s.within_ratio << " / " << s.error_cases
       << " | " << s.steps_recovered << " / " << s.steps << " (worst " << sOrDash(s.worst_recovery_s) << ") | "
       << sOrDash(s.median_5px_s) << " | "
       << (std::isfinite(s.faded_percent) ? fmt("%.1f %% of steps", s.faded_percent) : "—") << " |\n";
  }

  // What each part earned: ILVS+ against the row without it (same cases).
  auto indexOf = [&](const std::string& name) {  // rows.size() if there is no such row
    std::size_t r = 0;
    while (r < rows.size() && rows[r].name != name) ++r;
    return r;
  };
  auto find = [&](const std::string& name) -> const Summary* {
    const std::size_t r = indexOf(name);
    return r < rows.size() ? &summaries[r] : nullptr;
  };
  // `with` (ILVS+ unless given) against `without`, on the same cases.
  auto line = [&](const char* part, const Summary* without, const Summary* with = nullptr) {
    if (without == nullptr) return;
    const Summary& w = with != nullptr ? *with : plus;
    md << "- " << part << ": success " << w.success << " against " << without->success << ", median (p90) "
       << pxOrDash(w.median_px) << " (" << pxOrDash(w.p90_px) << ") against " << pxOrDash(without->median_px) << " ("
       << pxOrDash(without->p90_px) << "), within 1.5 × the oracle " << w.within_ratio << " against "
       << without->within_ratio << ", speed steps recovered " << w.steps_recovered << " against "
       << without->steps_recovered << ".\n";
  };
  // ViSP's law is proportional: it cannot reach 5 px on a moving box, so its success says little;
  // how often it kept the tag, and the error it kept it at, say what it does.
  if (const std::size_t v = indexOf(kVispRow); v < rows.size()) {
    int kept = 0;
    std::vector<double> errors;
    for (std::size_t i = 0; i < cases.size(); ++i) {
      if (!feasible[i] || runs[v][i].outcome.lost) continue;
      ++kept;
      if (cases[i].scenario.camera.source == FeatureSource::kIdeal) errors.push_back(runs[v][i].outcome.steady_state_px);
    }
    md << "\n" << kVispRow << " kept the tag in " << kept << " of the " << oracle.feasible << " feasible cases, "
       << (errors.empty() ? std::string("none of them with ideal features")
                          : fmt("at a steady-state error of %.1f px median (p90 %.1f px) over those with ideal features",
                                percentile(errors, 0.5), percentile(errors, 0.9)))
       << ": a proportional law's lag of about V/λ(0), where the Kalman feedforward and ILVS+ estimate the belt's "
          "motion and cancel it.\n";
  }
  if (rows.size() > base_rows) {
    md << "\nWhat each part earned (ILVS+ against the row without that part):\n\n";
    const std::size_t r = indexOf(kEnvelopeIlvsRow), paper_row = indexOf(kPaperIlvsRow);
    if (r < rows.size() && paper_row < rows.size()) {
      // On the cases that row ran: the paper's ILVS and ILVS+ over the same ones.
      const std::size_t stride = rows[r].case_stride;
      const Summary paper = summarize(runs[paper_row], runs[0], feasible, cases, stride);
      const Summary plus_same = summarize(runs[1], runs[0], feasible, cases, stride);
      md << "- on the " << summaries[r].feasible << " feasible cases of every " << stride << "th:\n  ";
      line("demonstrations over the envelope alone (the paper's ILVS on the oracle's envelope runs, against its 3 demonstrations)",
           &paper, &summaries[r]);
      md << "  ";
      line("the filters and the learned trust (ILVS+ against the paper's ILVS on the same demonstrations)", &summaries[r],
           &plus_same);
    }
    line("the learned trust (against the fast filter only)", find("ILVS+, fast filter only"));
    line("the learned trust beyond the hand rule (against the trust pinned to 1, the lag test and the fade kept)",
         find(kTrustPinnedRow));
    if (const Summary* pinned = find(kTrustPinnedRow)) {
      // Either way, said in words: does τ add anything the lag test does not?
      const bool better = plus.within_ratio > pinned->within_ratio || plus.success > pinned->success ||
                          plus.steps_recovered > pinned->steps_recovered;
      const bool worse = plus.within_ratio < pinned->within_ratio || plus.success < pinned->success ||
                         plus.steps_recovered < pinned->steps_recovered;
      md << "  " << (better && !worse ? "The learned trust earns its place: with τ pinned to 1 fewer cases meet a target."
                     : worse && !better ? "The learned trust does not earn its place here: the lag test alone meets more targets."
                     : better && worse ? "Mixed: each meets targets the other misses."
                                       : "On these counts the lag test alone does as well: the learned trust adds no case.")
         << "\n";
    }
    line("the fade (against never faded)", find("ILVS+, never faded"));
    if (never_faded_row < rows.size()) {
      md << "  (Never faded differs from ILVS+ only in runs where ILVS+'s fade engaged: " << never_faded_run << " of "
         << cases.size() << " were run; the others are ILVS+'s own runs, identical step for step.)\n";
    }
    line("the noise estimate (r and q from σ̂, against the model's throughout)", find(kNoiseOffRow));
    line("the sets' measured age (against every set taken as if now)", find(kDelayOffRow));
    line("the trust's input in units of the noise (against it raw)", find(kRawInputRow));
    line("demonstrations over the sensor envelope (against one sensor)", find(kFixedSensorRow));
    if (const std::size_t d = indexOf(kDaggerRow); d < rows.size()) {
      line("2 DAgger rounds (ILVS+ with them, against ILVS+ without: not in the default model, below)", &plus,
           &summaries[d]);
    }
    line("all of it against the Kalman feedforward", &kalman);
  }

  // The feasible cases ILVS+ failed, for whoever improves it.
  std::vector<std::string> failed;
  for (std::size_t i = 0; i < cases.size(); ++i) {
    if (feasible[i] && !runs[1][i].success)
      failed.push_back("case " + std::to_string(cases[i].id) + " (" + cases[i].label() + "): " + describe(runs[1][i].outcome));
  }
  if (!failed.empty()) {
    md << "\nFeasible cases ILVS+ failed (" << failed.size() << "):\n\n";
    for (const std::string& line : failed) md << "- " << line << "\n";
  }
  if (!unseen_at_start.empty()) {
    md << "\nInfeasible cases the oracle tracked, the tag not found in the start's first frame (" << unseen_at_start.size()
       << "):\n\n";
    for (const std::size_t i : unseen_at_start) {
      md << "- case " << cases[i].id << " (" << cases[i].label() << "): first feature set at "
         << fmt("%.2f s", runs[0][i].outcome.first_features_s) << "; ";
      for (std::size_t r = 0; r < rows.size(); ++r) {
        if (i % rows[r].case_stride != 0) continue;
        md << (r == 0 ? "" : ", ") << rows[r].name << " " << describe(runs[r][i].outcome);
      }
      md << "\n";
    }
  }
  std::vector<std::string> beyond;  // tracked, but outside 1.5 × the oracle + 0.1 px
  for (std::size_t i = 0; i < cases.size(); ++i) {
    const CaseRun& o = runs[0][i];
    const CaseRun& p = runs[1][i];
    if (!feasible[i] || !p.success) continue;
    if (p.outcome.steady_state_px <= kErrorRatio * o.outcome.steady_state_px + kErrorSlackPx) continue;
    beyond.push_back("case " + std::to_string(cases[i].id) + " (" + cases[i].label() + "): " +
                     fmt("%.3f px against the oracle's %.3f px", p.outcome.steady_state_px, o.outcome.steady_state_px));
  }
  for (std::size_t i = 0; i < cases.size(); ++i) {
    const CaseRun& p = runs[1][i];
    if (!feasible[i] || cases[i].profile != SpeedProfile::kStep || !p.success || !stepFeasible(runs[0][i])) continue;
    if (p.recovered_s >= 0 && p.recovered_s <= kStepRecoveryLimit_s) continue;
    beyond.push_back("case " + std::to_string(cases[i].id) + " (" + cases[i].label() + "): below 1 px " +
                     (p.recovered_s >= 0 ? fmt("%.2f s after the step", p.recovered_s) : std::string("never after the step")) +
                     fmt(" (the oracle: %.2f s)", runs[0][i].recovered_s));
  }
  if (!beyond.empty()) {
    md << "\nCases ILVS+ tracked outside a target (1.5 × the oracle's error + 0.1 px; below 1 px within 1.5 s of a "
          "speed step), " << beyond.size() << ":\n\n";
    for (const std::string& line : beyond) md << "- " << line << "\n";
  }

  // The targets, for ILVS+.
  struct Target {
    std::string what, measured;
    bool met;
  };
  std::vector<Target> targets = {
      {"success on every feasible case", std::to_string(plus.success) + " / " + std::to_string(plus.feasible),
       plus.success == plus.feasible},
      {"per case ≤ 1.5 × the oracle's + 0.1 px", std::to_string(plus.within_ratio) + " / " + std::to_string(plus.error_cases),
       plus.within_ratio == plus.error_cases},
      {"median ≤ 1.5 × the oracle's", pxOrDash(plus.median_px) + " vs " + pxOrDash(kErrorRatio * oracle.median_px),
       plus.median_px <= kErrorRatio * oracle.median_px},
      {"p90 ≤ 1.5 × the oracle's", pxOrDash(plus.p90_px) + " vs " + pxOrDash(kErrorRatio * oracle.p90_px),
       plus.p90_px <= kErrorRatio * oracle.p90_px},
      {"after a speed step, < 1 px within 1.5 s",
       std::to_string(plus.steps_recovered) + " / " + std::to_string(plus.steps) + " (worst " + sOrDash(plus.worst_recovery_s) + ")",
       plus.steps_recovered == plus.steps},
      {"time to < 5 px, median, no slower than Kalman's", sOrDash(plus.median_5px_s) + " vs " + sOrDash(kalman.median_5px_s),
       plus.median_5px_s <= kalman.median_5px_s}};
  // Per corner-noise level (ideal cases): the median within 1.5 × the oracle's on the same cases.
  for (int b = 0; b < kNoiseBins; ++b) {
    const auto k = static_cast<std::size_t>(b);
    if (oracle.bin_cases[k] == 0) continue;
    targets.push_back({std::string("median at ") + kNoiseBinNames[b] + " of corner noise (" +
                           std::to_string(oracle.bin_cases[k]) + " cases) ≤ 1.5 × the oracle's",
                       pxOrDash(plus.bin_median_px[k]) + " vs " + pxOrDash(kErrorRatio * oracle.bin_median_px[k]),
                       plus.bin_median_px[k] <= kErrorRatio * oracle.bin_median_px[k]});
  }
  md << "\nILVS+'s targets:\n\n| target | measured | met |\n|---|---|---|\n";
  int failures = 0;
  for (const Target& t : targets) {
    md << "| " << t.what << " | " << t.measured << " | " << (t.met ? "yes" : "**no**") << " |\n";
    failures += !t.met;
    runner.say("  target " + t.what + ": " + t.measured + (t.met ? " (met)\n" : " (NOT met)\n"));
  }
  report.envelope_target_failures = failures;
  md << "\n";
}

}  // namespace ilvs::sim
