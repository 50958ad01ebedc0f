#include "report_kit.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <numeric>

namespace ilvs::sim {

std::string fmt(const char* format, double a, double b, double c) {
  char text[128];
  std::snprintf(text, sizeof text, format, a, b, c);
  return text;
}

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

std::string pm(const MeanStd& m, const char* unit_format) {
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

double cornerErrorPx(const Features8d& s, const Features8d& desired) {
  double sum = 0;
  for (int c = 0; c < 4; ++c) sum += (s.segment<2>(2 * c) - desired.segment<2>(2 * c)).norm();
  return sum / 4;
}

Scenario withController(Scenario sc, ControllerKind kind, double lambda) {
  sc.controller.kind = kind;
  sc.controller.lambda = lambda;
  return sc;
}

Runner::Runner(const ModelView& model, const ExperimentOptions& options, std::ostream& progress)
    : model_(model), options_(options), progress_(progress) {
  desired_ = Eigen::Map<const FeatureVector>(model.geometry->desired_px).cast<double>();
}

Scenario Runner::scenario(const std::string& file) const {
  Scenario sc = readScenario(options_.scenario_dir + "/" + file);
  if (options_.quick || options_.ideal_features) sc.camera.source = FeatureSource::kIdeal;
  return sc;
}

void Runner::say(const std::string& line) {
  std::lock_guard<std::mutex> lock(mutex_);
  progress_ << line << std::flush;
}

RunResult Runner::run(const Scenario& sc, const std::string& tag, bool figure, const ModelView* model) {
  const ModelView& m = model != nullptr ? *model : model_;
  const auto start = std::chrono::steady_clock::now();
  ArmScene scene(sc, m, options_.urdf_path);
  RunResult result = runOverLink(scene, sc, m, options_.link, sc.q0);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  say("  " + tag + ": " + describe(outcomeOf(result, sc.duration_s)) + " (" + fmt("%.1f", wall) + " s)\n");
  writeOutputs(result, sc, m, tag, figure);
  return result;
}

void Runner::reuse(const RunResult& result, const Scenario& sc, const std::string& tag, const std::string& same_as,
                   bool figure) {
  say("  " + tag + ": " + describe(outcomeOf(result, sc.duration_s)) + " (the run of " + same_as + ")\n");
  writeOutputs(result, sc, model_, tag, figure);
}

void Runner::writeOutputs(const RunResult& result, const Scenario& sc, const ModelView& m, const std::string& tag,
                          bool figure) {
  if (options_.logs_dir.empty()) return;
  const std::string log = options_.logs_dir + "/" + tag + ".csv";
  writeRunLog(log, result, *m.geometry, sc);
  if (figure && !options_.figures_dir.empty()) {
    std::string command = "/usr/bin/python3 '" + options_.plot_script + "' '" + log + "' -o '" + options_.figures_dir +
                          "/" + tag + "' --title '" + tag + "'";
    if (!options_.demos_path.empty()) command += " --demos '" + options_.demos_path + "'";
    command += " > /dev/null";
    if (std::system(command.c_str()) != 0) say("  (plotting " + tag + " failed)\n");
  }
}

std::string Runner::figureLinks(const std::string& tag) const {
  if (options_.figures_dir.empty()) return "";
  return "![" + tag + " features](results/" + tag + "_features.png) ![" + tag + " error](results/" + tag +
         "_error.png)\n\n";
}

}  // namespace ilvs::sim
