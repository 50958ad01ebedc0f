// Two run logs (ilvs-sim run --log) compared step by step: how far apart the commanded twists and
// the image errors are. Used to check that a run over a bus gives the commands of a run in-process.
//
// Error contract: throws ScenarioError naming the file and line of anything that is not a run log.
#pragma once

#include <cstddef>
#include <string>

namespace ilvs::sim {

struct RunLogComparison {
  std::size_t steps_a = 0, steps_b = 0;
  std::size_t steps = 0;                  // compared: min(steps_a, steps_b), matched by time
  double max_twist_diff = 0;              // max over steps and the 6 components [m/s, rad/s]
  std::string max_twist_component;        // where it is ("vx_mps", …)
  double max_twist_diff_t_s = 0;
  std::size_t twist_steps_differing = 0;  // steps whose twists are not identical
  double max_error_diff_px = 0;           // RMS image error, max |a − b|
};

RunLogComparison compareRunLogs(const std::string& path_a, const std::string& path_b);

}  // namespace ilvs::sim
