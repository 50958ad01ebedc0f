#include "kinematic_loop.hpp"

#include <cmath>
#include <memory>

#include "ilvs/control_law.hpp"
#include "ilvs/limits.hpp"
#include "port/loopback/loopback_bus.hpp"

namespace ilvs::sim {

std::vector<LoopSample> runLoop(KinematicCameraSim& sim, const GeometryTables& geometry, const LoopConfig& config,
                                const Policy& policy) {
  const double dt = 1.0 / config.control_rate_hz;
  const auto steps = static_cast<long>(std::llround(config.duration_s * config.control_rate_hz));
  const Features8d desired = Eigen::Map<const FeatureVector>(geometry.desired_px).cast<double>();
  std::vector<LoopSample> log;
  log.reserve(static_cast<std::size_t>(steps));
  std::uint8_t sequence = config.first_sequence;
  double next_frame_s = 0;
  for (long k = 0; k < steps; ++k) {
    const double t = k * dt;
    const auto now_us = static_cast<std::uint64_t>(std::llround(t * 1e6));
    LoopSample sample;
    sample.t_s = t;
    sample.visible = sim.project(sample.s_px);
    sample.error_rms_px = std::sqrt((sample.s_px - desired).squaredNorm() / kFeatureDim);
    FeatureSet set{};
    const FeatureSet* arrived = nullptr;
    if (t + 1e-9 >= next_frame_s) {
      next_frame_s += 1.0 / config.camera_rate_hz;
      if (sample.visible) {  // no detection, no features: nothing is sent
        set.sequence = sequence++;
        set.camera_time_ms = static_cast<std::uint16_t>((now_us / 1000) % 4096);
        for (int i = 0; i < kFeatureDim; ++i) set.corners_px[i] = static_cast<float>(sample.s_px(i));
        arrived = &set;
        sample.frame = true;
      }
    }
    sample.twist = policy(now_us, arrived, &sample.state);
    log.push_back(sample);
    sim.advance(sample.twist, dt);
  }
  return log;
}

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

Policy oraclePolicy(const KinematicCameraSim& sim, const ModelView& model, double lambda, double control_rate_hz) {
  struct OracleState {
    OutputState output;
    LawState law;
    FeatureVector s_px = FeatureVector::Zero();
    bool seen = false;
  };
  auto state = std::make_shared<OracleState>();
  const GeometryTables* geometry = model.geometry;
  return [state, geometry, &sim, lambda, control_rate_hz](std::uint64_t, const FeatureSet* features,
                                                           ControllerState* reported) {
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
      const LawOutput law = computeLaw(state->s_px, *geometry, GmrView{}, ibvs, state->law, dt, false);
      using PinvMap = Eigen::Map<const Eigen::Matrix<Scalar, kTwistDim, kFeatureDim, Eigen::RowMajor>>;
      const FeatureVector de_dt = sim.featureRateFromTarget().cast<Scalar>();
      desired = law.velocity - PinvMap(&geometry->lplus[0][0]) * de_dt;  // eq. 3
    }
    state->output = limitOutput(desired, state->output, pandaCartesianLimits(), dt);
    if (reported != nullptr) *reported = state->seen ? ControllerState::kServoing : ControllerState::kWaitingForFeatures;
    return Twist6d(state->output.velocity.cast<double>());
  };
}

double steadyStateErrorPx(const std::vector<LoopSample>& samples, double from_s) {
  double sum = 0;
  int count = 0;
  for (const LoopSample& s : samples) {
    if (s.t_s < from_s) continue;
    if (!s.visible) return -1;
    sum += s.error_rms_px;
    ++count;
  }
  return count > 0 ? sum / count : -1;
}

}  // namespace ilvs::sim
