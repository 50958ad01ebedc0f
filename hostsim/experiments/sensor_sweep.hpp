// Experiment 7's sensor figures: every controller's steady-state image error against the corner
// noise and against the camera's latency, at three belt speeds, from a few fixed starts. Each run
// is an envelope case (envelope.hpp: q0 solved for the start, the duration capped by the arm's
// reach) with the camera's noise or latency changed, the firmware behind the link as everywhere.
#pragma once

#include <iosfwd>
#include <string>
#include <vector>

#include "experiments.hpp"

namespace ilvs::sim {

// A start relative to the demonstrated pose: the camera above the tag's centre at Z*, turned
// about its optical axis.
struct SweepStart {
  double lateral_x_m = 0, lateral_y_m = 0, yaw_deg = 0;
};

struct SweepController {
  std::string name;  // as experiment 7's table names it
  ControllerKind kind;
};

// Experiment 7's main rows, ViSP's only when `visp`.
std::vector<SweepController> experiment7Controllers(bool visp);

struct SensorSweepOptions {
  std::vector<double> noise_px = {0.1, 0.3, 0.5, 1.0, 2.0};       // the noise sweep's levels
  std::vector<double> latency_ms = {0, 25, 50, 75, 100};          // the latency sweep's levels
  double noise_of_latency_sweep_px = 0.3;                         // the envelope's ideal-source noise
  std::vector<double> speeds_mps = {0.05, 0.10, 0.15};            // constant after the belt's start ramp
  std::vector<SweepStart> starts = {{0.015, -0.010, 15}, {-0.010, 0.015, -10}, {-0.005, -0.005, 5}};
  std::vector<SweepController> controllers;                       // empty: experiment7Controllers(options.visp)
  bool noise_sweep = true, latency_sweep = true;
};

// One point of a figure: a controller at a belt speed and a level, over the starts.
struct SweepPoint {
  double median_px = 0;  // +infinity when the median start lost the tag ("failed")
  int failed = 0;        // starts that lost the tag
  int starts = 0;
};

struct SweepTable {
  std::string what;          // "corner noise σ [px]"
  std::vector<double> levels;
  // points[controller][speed][level]
  std::vector<std::vector<std::vector<SweepPoint>>> points;
};

struct SensorSweepResult {
  std::vector<SweepController> controllers;
  std::vector<double> speeds_mps;
  std::vector<double> duration_s;  // per belt speed: experiment 7's (1 m of travel or 10 s)
  std::vector<SweepStart> starts;
  double latency_sweep_noise_px = 0;
  SweepTable noise, latency;  // empty levels where that sweep was not run
  int runs = 0;               // simulation runs (a setting both sweeps share is run once)
  double wall_s = 0;
};

// The median of per-start errors, a lost run's error +infinity: the middle one (the mean of the
// two middle ones for an even count, +infinity if either is).
double sweepMedianPx(std::vector<double> errors_px);

// Runs the sweeps (in parallel, as experiment 7's cases). Throws ScenarioError if the arm cannot
// reach a start.
SensorSweepResult runSensorSweeps(const ModelView& model, const ExperimentOptions& options,
                                  const SensorSweepOptions& sweep, std::ostream& progress);

// The report's subsection "### Sensor: error against corner noise and latency" for a result: the
// two figures (drawn by hostsim/scripts/plot_sweep.py beside options.plot_script into
// options.figures_dir, from CSVs in options.logs_dir; not drawn without a figures folder) and tables.
std::string sensorSweepMarkdown(const SensorSweepResult& result, const ExperimentOptions& options, std::ostream& progress);

// Both together with the default sweep: what runExperiments() appends to experiment 7.
std::string sensorSweeps(const ModelView& model, const ExperimentOptions& options, std::ostream& progress);

}  // namespace ilvs::sim
