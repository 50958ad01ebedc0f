// The paper's experiments (and a few it does not run) on the simulated work cell, measured and
// written up as docs/results.md. Used by `ilvs-experiments` (the main job) and by its reduced
// CI version.
#pragma once

#include <iosfwd>
#include <limits>
#include <string>
#include <vector>

#include "arm_scene.hpp"
#include "can_link.hpp"

namespace ilvs::sim {

// How a run tracked: lost (and when), or its steady-state error.
struct TrackingOutcome {
  bool lost = false;
  double lost_at_s = std::numeric_limits<double>::infinity();
  double steady_state_px = std::numeric_limits<double>::infinity();  // mean RMS image error, last 2 s
  double first_below_5px_s = -1;                                      // -1: never
  double first_features_s = -1;  // when the first feature set reached the controller (-1: never)
};
TrackingOutcome outcomeOf(const RunResult& result, double duration_s);

// The tag was found in the start's first frame: its features reached the controller before the
// camera's second frame. A start that fails this is infeasible whatever the oracle does: until the
// tag is found no controller measures anything, and the oracle alone is told the belt's velocity.
// Experiments 6 and 7 judge feasibility by it and by the oracle's success.
bool seenAtStart(const TrackingOutcome& outcome, const CameraSettings& camera);

// "a tracks better than b": keeping the tag in view beats losing it; between two runs that lose
// it, the one that keeps it longer is better; between two that keep it, the lower error is.
bool tracksBetter(const TrackingOutcome& a, const TrackingOutcome& b);
std::string describe(const TrackingOutcome& outcome);

struct ExperimentOptions {
  std::string scenario_dir;     // hostsim/scenarios
  std::string urdf_path;
  std::string demos_path;       // the demonstrations the model was trained on (drawn in figures)
  std::string figures_dir;      // PNGs (empty: none)
  std::string logs_dir;         // CSV logs of every run
  std::string plot_script;      // hostsim/scripts/plot_run.py
  std::string model_note;       // how the model was made, for the report
  bool quick = false;           // CI: experiment 1 only, ideal features
  bool ideal_features = false;  // experiments 1–5 on the ideal projection instead of rendered images
  bool visp = true;             // ViSP's rows (false: a machine without its plugin, the HIL VM)
  int monte_carlo_runs = 100;
  double monte_carlo_yaw_deg = 10;  // starts yawed uniformly within ± this about the demonstrated orientation
  std::uint64_t seed = 7;
  // Experiment 7 (the model has an ILVS+ part): the envelope's cases, and the ablation's extra model.
  int envelope_cases = 200;
  std::uint64_t envelope_seed = 11;
  std::string plus_dagger_model;       // ILVS+ trained with DAgger rounds after the oracle's (empty: row left out)
  // ILVS+'s oracle round trained with its trust's input raw, and at one sensor (empty: rows left out)
  std::string plus_raw_input_model;
  std::string plus_fixed_sensor_model;
  std::string envelope_ilvs_model;     // the paper's GMM trained on the oracle's envelope runs (empty: row left out)
  int envelope_rows = 0;               // the first this many controllers of experiment 7 (0: all)
  std::vector<int> envelope_case_ids;  // only these of the drawn cases, their ids kept (empty: all)
  bool quick_envelope = false;         // CI: experiment 7 on a handful of fixed cases
  bool envelope_only = false;          // experiment 7 alone
  bool sensor_sweeps = true;           // experiment 7's error against corner noise and latency (sensor_sweep.hpp)
  LinkOptions link;             // the firmware core behind the loopback bus, or ilvs-firmware over SocketCAN
};

struct ExperimentReport {
  std::string markdown;
  int ordering_violations = 0;  // headline: ILVS < 2 px and ILVS < λ5 < λ2 < λ1
  int envelope_target_failures = 0;  // experiment 7: ILVS+'s targets not met
};

ExperimentReport runExperiments(const ModelView& model, const ExperimentOptions& options, std::ostream& progress);

}  // namespace ilvs::sim
