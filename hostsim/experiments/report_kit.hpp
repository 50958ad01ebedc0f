// What the experiment units share: number formatting, statistics, and the Runner that loads a
// scenario, runs it over the link (the firmware core behind the loopback bus, or ilvs-firmware
// processes), logs it and draws its figures. Runner::run may be called from several threads.
#pragma once

#include <limits>
#include <mutex>
#include <ostream>
#include <string>
#include <vector>

#include "experiments.hpp"

namespace ilvs::sim {

inline constexpr double kConvergedPx = 5.0;  // the paper's threshold (Sec. 4.3)
inline constexpr double kDeg = 3.14159265358979323846 / 180.0;

std::string fmt(const char* format, double a, double b = 0, double c = 0);

struct MeanStd {
  double mean = 0, std = 0;
  int count = 0;
};
MeanStd meanStd(const std::vector<double>& x);
std::string pm(const MeanStd& m, const char* unit_format = "%.3f");
double percentile(std::vector<double> x, double p);  // p in [0, 1], linear between ranks; NaN if empty

// Mean over the 4 corners of ‖s_i − s*_i‖ [px]: the paper's "visual error".
double cornerErrorPx(const Features8d& s, const Features8d& desired);

Scenario withController(Scenario sc, ControllerKind kind, double lambda);

class Runner {
 public:
  Runner(const ModelView& model, const ExperimentOptions& options, std::ostream& progress);

  Scenario scenario(const std::string& file) const;  // from options.scenario_dir, ideal in quick runs
  // Runs, logs, and (with figures on) plots a scenario; `tag` names its files. `model` null: the
  // experiments' model.
  RunResult run(const Scenario& sc, const std::string& tag, bool figure, const ModelView* model = nullptr);
  // Logs and plots, under `tag`, a result another tag's run already gave (the same scenario run
  // again would give it step for step: the simulation is deterministic).
  void reuse(const RunResult& result, const Scenario& sc, const std::string& tag, const std::string& same_as, bool figure);
  std::string figureLinks(const std::string& tag) const;
  void say(const std::string& line);  // a progress line, whole, whichever thread says it

  const Features8d& desired() const { return desired_; }
  const ModelView& model() const { return model_; }
  const ExperimentOptions& options() const { return options_; }
  std::ostream& progress() { return progress_; }

 private:
  const ModelView& model_;
  const ExperimentOptions& options_;
  std::ostream& progress_;
  std::mutex mutex_;
  Features8d desired_;
  void writeOutputs(const RunResult& result, const Scenario& sc, const ModelView& m, const std::string& tag, bool figure);
};

// The experiment units, in the report's order. Each writes its section to `md`.
void paperExperiments(Runner& runner, std::ostream& md, ExperimentReport& report);  // 1–5
void monteCarloExperiment(Runner& runner, std::ostream& md);                         // 6
void envelopeExperiment(Runner& runner, std::ostream& md, ExperimentReport& report); // 7

}  // namespace ilvs::sim
