// The ViSP controller of the simulation (scenario kind = "visp"): the plugin behind
// visp_servo.hpp opened at run time, and its law as a controller policy.
#pragma once

#include <memory>
#include <string>

#include "policies.hpp"
#include "visp_servo.hpp"

namespace ilvs::sim {

// The ViSP controller's adaptive gain unless a scenario sets one ([controller] adaptive_gain =
// [λ₀, λ∞, λ'₀]). Chosen by measurement, docs/visp.md.
AdaptiveGain defaultVispAdaptiveGain();

// Opens the plugin (ILVS_VISP_PLUGIN if set, else next to the executable, else where this build
// put it) and builds a task. Throws std::runtime_error naming what is missing and the install
// command if it cannot.
std::unique_ptr<VispServo> makeVispServo(const VispServoConfig& config);

// Where this build put the plugin (for messages and tests).
std::string vispPluginPath();

// The geometry's camera, s* and Z* with `gain`: the ViSP task of the same set-up as the firmware's.
VispServoConfig vispServoConfig(const GeometryTables& geometry, const AdaptiveGain& gain);

// ViSP's law as a controller policy: each feature set's twist from `servo`, held until the next
// set (the firmware holds a set the same way), through the firmware's output stage at
// `control_rate_hz`. Reports kServoing once a set has arrived; a set whose twist is not finite
// (non-finite corners) brings the command to rest and reports kSafeStop until a good set. Like the
// oracle's, it runs in the simulation's process, outside the bus.
Policy vispPolicy(std::shared_ptr<VispServo> servo, double control_rate_hz);

}  // namespace ilvs::sim
