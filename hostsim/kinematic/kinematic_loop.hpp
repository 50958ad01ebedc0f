// Closed loop of a controller policy around the kinematic camera: a camera at a fixed frame
// rate produces feature sets, a policy is stepped at the control rate and its twist is applied.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include "ilvs/can_node.hpp"
#include "ilvs/controller.hpp"
#include "kinematic_camera.hpp"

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

// A policy: given the time and the feature set that arrived since its last call (or nullptr),
// return the camera twist to apply until the next call.
using Policy = std::function<Twist6d(std::uint64_t now_us, const FeatureSet* features, ControllerState* state)>;

struct LoopConfig {
  double duration_s = 10;
  double camera_rate_hz = 30;
  double control_rate_hz = 500;
  std::uint8_t first_sequence = 0;
};

std::vector<LoopSample> runLoop(KinematicCameraSim& sim, const GeometryTables& geometry, const LoopConfig& config,
                                const Policy& policy);

// The firmware controller as a policy (in-process, no bus).
Policy controllerPolicy(Controller& controller);

// The firmware behind its CAN interface as a policy: feature sets are encoded into frames and
// sent over an in-process loopback bus; the node steps on what it receives, and its twist frames
// are decoded as a host would. The host sends the enable command with the first frame.
Policy canNodePolicy(CanNode& node);

// The oracle of paper eq. 3: v = −λ L̂⁺ e − L̂⁺ ∂e/∂t, with ∂e/∂t known from the simulation;
// −λ L̂⁺ e is the firmware's own law (plain IBVS), the command goes through its output stage.
Policy oraclePolicy(const KinematicCameraSim& sim, const ModelView& model, double lambda, double control_rate_hz);

// Mean of error_rms_px over samples with t ≥ from_s (all of them visible), or -1 if the tag
// was lost in that window.
double steadyStateErrorPx(const std::vector<LoopSample>& samples, double from_s);

}  // namespace ilvs::sim
