// Oracle demonstrations on the kinematic plant: the paper's data set D (eq. 6) recorded from
// the oracle of eq. 3 (λ, the constant L̂⁺ and the exact belt velocity), from nearby starts.
#pragma once

#include <vector>

#include "demonstrations.hpp"
#include "kinematic_loop.hpp"

namespace ilvs::sim {

struct OracleDemoConfig {
  double duration_s = 15;
  double camera_rate_hz = 60;  // one sample per camera frame
  double belt_speed_mps = 0.1;
  double belt_ramp_s = 1.0;
  // Camera start offsets from the nominal pose above the tag at Z* [m, world].
  std::vector<Vec3> starts = {{0.004, 0.002, 0.010}, {-0.003, 0.004, 0.012}, {0.002, -0.004, 0.008}};
};

model_export::Demonstrations recordOracleDemos(const ModelView& model, const OracleDemoConfig& config);

}  // namespace ilvs::sim
