#include "run_log_compare.hpp"

#include <cmath>
#include <fstream>
#include <sstream>
#include <vector>

#include "scenario.hpp"

namespace ilvs::sim {

namespace {

const char* const kTwistColumns[6] = {"vx_mps", "vy_mps", "vz_mps", "wx_radps", "wy_radps", "wz_radps"};

struct Step {
  double t_s;
  double twist[6];
  double error_px;
};

std::vector<Step> readRunLog(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw ScenarioError(path + ": cannot open");
  std::string line;
  int number = 0;
  std::vector<int> twist_at(6, -1);
  int time_at = -1, error_at = -1;
  std::vector<Step> steps;
  while (std::getline(in, line)) {
    ++number;
    if (line.empty() || line[0] == '#') continue;
    std::vector<std::string> cells;
    std::stringstream split(line);
    for (std::string cell; std::getline(split, cell, ',');) cells.push_back(cell);
    if (time_at < 0) {  // the header
      for (int i = 0; i < static_cast<int>(cells.size()); ++i) {
        if (cells[i] == "time_s") time_at = i;
        if (cells[i] == "error_rms_px") error_at = i;
        for (int k = 0; k < 6; ++k) {
          if (cells[i] == kTwistColumns[k]) twist_at[k] = i;
        }
      }
      for (int k = 0; k < 6; ++k) {
        if (twist_at[k] < 0) throw ScenarioError(path + ":" + std::to_string(number) + ": no column " + kTwistColumns[k]);
      }
      if (time_at < 0 || error_at < 0) throw ScenarioError(path + ":" + std::to_string(number) + ": not a run log header");
      continue;
    }
    Step step{};
    auto cell = [&](int at) {
      if (at >= static_cast<int>(cells.size())) throw ScenarioError(path + ":" + std::to_string(number) + ": short row");
      std::size_t used = 0;
      double value = 0;
      try {
        value = std::stod(cells[at], &used);
      } catch (const std::exception&) {
        used = 0;
      }
      if (used != cells[at].size()) {
        throw ScenarioError(path + ":" + std::to_string(number) + ": '" + cells[at] + "' is not a number");
      }
      return value;
    };
    step.t_s = cell(time_at);
    for (int k = 0; k < 6; ++k) step.twist[k] = cell(twist_at[k]);
    step.error_px = cell(error_at);
    steps.push_back(step);
  }
  if (time_at < 0) throw ScenarioError(path + ": no run log header (time_s, ...)");
  return steps;
}

}  // namespace

RunLogComparison compareRunLogs(const std::string& path_a, const std::string& path_b) {
  const std::vector<Step> a = readRunLog(path_a);
  const std::vector<Step> b = readRunLog(path_b);
  RunLogComparison c;
  c.steps_a = a.size();
  c.steps_b = b.size();
  const std::size_t n = std::min(a.size(), b.size());
  for (std::size_t i = 0; i < n; ++i) {
    if (std::abs(a[i].t_s - b[i].t_s) > 1e-6) {
      throw ScenarioError(path_b + ": step " + std::to_string(i) + " is at another time than in " + path_a);
    }
    bool identical = true;
    for (int k = 0; k < 6; ++k) {
      const double d = std::abs(a[i].twist[k] - b[i].twist[k]);
      identical = identical && a[i].twist[k] == b[i].twist[k];
      if (d > c.max_twist_diff) {
        c.max_twist_diff = d;
        c.max_twist_component = kTwistColumns[k];
        c.max_twist_diff_t_s = a[i].t_s;
      }
    }
    if (!identical) ++c.twist_steps_differing;
    c.max_error_diff_px = std::max(c.max_error_diff_px, std::abs(a[i].error_px - b[i].error_px));
  }
  c.steps = n;
  if (c.max_twist_component.empty()) c.max_twist_component = "none";
  return c;
}

}  // namespace ilvs::sim
