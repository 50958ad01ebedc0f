#include "policies.hpp"

#include <memory>

#include "ilvs/control_law.hpp"
#include "ilvs/limits.hpp"
#include "port/loopback/loopback_bus.hpp"

namespace ilvs::sim {

Policy controllerPolicy(Controller& controller) {
  return [&controller](std::uint64_t now_us, const FeatureSet* features, ControllerState* state) {
    ControllerInputs inputs;
    inputs.features = features;
    const ControllerOutputs out = controller.step(now_us, inputs);
    if (state != nullptr) *state = out.status.state;
    return Twist6d(out.velocity.cast<double>());
  };
}

Policy canNodePolicy(CanNode& node) {
  struct HostSide {
    port::LoopbackBus bus;
    can::E2eSender sender;
    can::HostRx receiver;
    bool enabled = false;
    Twist6d twist = Twist6d::Zero();
  };
  auto host = std::make_shared<HostSide>();
  return [&node, host](std::uint64_t now_us, const FeatureSet* features, ControllerState* state) {
    port::CanBus& host_port = host->bus.host();
    port::CanBus& firmware_port = host->bus.firmware();
    if (!host->enabled) {
      host_port.send(can::encodeHostCommand({HostRequest::kEnable, CompensationMode::kNone}, host->sender));
      host->enabled = true;
    }
    if (features != nullptr) {
      for (const can::CanFrame& frame : can::encodeFeatureSet(*features, host->sender)) host_port.send(frame);
    }
    // Firmware side: drain the bus, step once, send.
    can::CanFrame rx[port::LoopbackBus::kQueueFrames];
    std::size_t rx_count = 0;
    while (rx_count < port::LoopbackBus::kQueueFrames && firmware_port.receive(rx[rx_count])) ++rx_count;
    can::CanFrame tx[kMaxTxFramesPerStep];
    const std::size_t sent = node.step(now_us, rx, rx_count, 0, tx, kMaxTxFramesPerStep);
    for (std::size_t i = 0; i < sent; ++i) firmware_port.send(tx[i]);
    // Host side: apply the newest complete twist.
    can::CanFrame frame;
    while (host_port.receive(frame)) {
      can::HostRxEvent event;
      if (host->receiver.accept(frame, event) == can::FrameCheck::kOk && event.has_twist) {
        for (int j = 0; j < kTwistDim; ++j) host->twist(j) = event.twist[j];
      }
    }
    if (state != nullptr) *state = node.outputs().status.state;
    return host->twist;
  };
}

Policy oraclePolicy(std::function<Features8d()> target_feature_rate, const ModelView& model, double lambda,
                    double control_rate_hz) {
  struct OracleState {
    OutputState output;
    LawState law;
    FeatureVector s_px = FeatureVector::Zero();
    bool seen = false;
  };
  auto state = std::make_shared<OracleState>();
  ModelView geometry_only;
  geometry_only.geometry = model.geometry;
  const GeometryTables* geometry = model.geometry;
  return [state, geometry, geometry_only, target_feature_rate, lambda, control_rate_hz](
             std::uint64_t, const FeatureSet* features, ControllerState* reported) {
    const Scalar dt = Scalar(1.0 / control_rate_hz);
    if (features != nullptr) {
      state->s_px = Eigen::Map<const FeatureVectorT<float>>(features->corners_px).cast<Scalar>();
      state->seen = true;
    }
    Twist desired = Twist::Zero();
    if (state->seen) {
      LawConfig ibvs;
      ibvs.mode = CompensationMode::kNone;
      ibvs.lambda = Scalar(lambda);
      const LawOutput law = computeLaw(state->s_px, geometry_only, ibvs, state->law, dt, false);
      using PinvMap = Eigen::Map<const Eigen::Matrix<Scalar, kTwistDim, kFeatureDim, Eigen::RowMajor>>;
      const FeatureVector de_dt = target_feature_rate().cast<Scalar>();
      desired = law.velocity - PinvMap(&geometry->lplus[0][0]) * de_dt;  // eq. 3
    }
    state->output = limitOutput(desired, state->output, pandaCartesianLimits(), dt);
    if (reported != nullptr) *reported = state->seen ? ControllerState::kServoing : ControllerState::kWaitingForFeatures;
    return Twist6d(state->output.velocity.cast<double>());
  };
}

}  // namespace ilvs::sim
