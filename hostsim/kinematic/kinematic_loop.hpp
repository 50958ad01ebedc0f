// Closed loop of a controller policy around the kinematic camera: a camera at a fixed frame
// rate produces feature sets, a policy is stepped at the control rate and its twist is applied.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include "kinematic_camera.hpp"
#include "policies.hpp"

namespace ilvs::sim {

struct LoopSample {
  double t_s = 0;
  bool visible = false;
  bool frame = false;               // a feature set was sent to the policy in this step
  Features8d s_px = Features8d::Zero();
  Twist6d twist = Twist6d::Zero();  // commanded (camera frame)
  ControllerState state = ControllerState::kBoot;
  double error_rms_px = 0;          // RMS over the 8 coordinates of s − s*
};

struct LoopConfig {
  double duration_s = 10;
  double camera_rate_hz = 30;
  double control_rate_hz = 500;
  std::uint8_t first_sequence = 0;
};

std::vector<LoopSample> runLoop(KinematicCameraSim& sim, const GeometryTables& geometry, const LoopConfig& config,
                                const Policy& policy);

// Mean of error_rms_px over samples with t ≥ from_s (all of them visible), or -1 if the tag
// was lost in that window.
double steadyStateErrorPx(const std::vector<LoopSample>& samples, double from_s);

}  // namespace ilvs::sim
