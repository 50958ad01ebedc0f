// Controllers as seen by a simulation: the boundary between the simulated robot and its
// controller is "timestamped features in, camera twist out".
#pragma once

#include <cstdint>
#include <functional>

#include <Eigen/Core>

#include "ilvs/can_node.hpp"
#include "ilvs/controller.hpp"

namespace ilvs::sim {

using Twist6d = Eigen::Matrix<double, 6, 1>;
using Features8d = Eigen::Matrix<double, 8, 1>;

// A policy: given the time and the feature set that arrived since its last call (or nullptr),
// return the camera twist to apply until the next call.
using Policy = std::function<Twist6d(std::uint64_t now_us, const FeatureSet* features, ControllerState* state)>;

// The firmware controller as a policy (in-process, no bus).
Policy controllerPolicy(Controller& controller);

// The firmware behind its CAN interface as a policy: feature sets are encoded into frames and
// sent over an in-process loopback bus; the node steps on what it receives, and its twist frames
// are decoded as a host would. The host sends the enable command with the first frame.
Policy canNodePolicy(CanNode& node);

// The oracle of paper eq. 3: v = −λ L̂⁺ e − L̂⁺ ∂e/∂t, with ∂e/∂t (the feature motion caused by the
// target alone) known from the simulation through `target_feature_rate`;
// −λ L̂⁺ e is the firmware's own law (plain IBVS), the command goes through its output stage.
Policy oraclePolicy(std::function<Features8d()> target_feature_rate, const ModelView& model, double lambda,
                    double control_rate_hz);

}  // namespace ilvs::sim
