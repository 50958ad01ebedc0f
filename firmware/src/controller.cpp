#include "ilvs/controller.hpp"

#include <cassert>
#include <cmath>

namespace ilvs {

namespace {
bool positiveAndFinite(const Twist& t) { return (t.array() > 0).all() && t.allFinite(); }

// Checked whatever the mode: the host may select kKalman later.
bool kalmanConfigValid(const KalmanConfig& k) {
  return positiveAndFinite(k.process_noise) && positiveAndFinite(k.measurement_variance) &&
         positiveAndFinite(k.initial_epsilon_variance) && positiveAndFinite(k.initial_disturbance_variance) &&
         positiveAndFinite(k.limit);
}

bool configValid(const ControllerConfig& c) {
  const bool limits_positive = (c.limits.max_velocity.array() > 0).all() && (c.limits.max_acceleration.array() > 0).all() &&
                               (c.limits.max_jerk.array() > 0).all();
  return c.rate_hz > 0 && std::isfinite(c.rate_hz) && c.integral_gain > 0 && (c.integral_limit.array() > 0).all() &&
         limits_positive && c.limits.max_velocity.allFinite() && c.limits.max_acceleration.allFinite() &&
         c.limits.max_jerk.allFinite() && c.feature_timeout_us > 0 && kalmanConfigValid(c.kalman) &&
         static_cast<std::uint8_t>(c.mode) < kCompensationModeCount && c.assumed_set_age_s >= 0 && c.assumed_set_age_s <= 1;
}
}  // namespace

// Cold and not inlined: it runs once at start-up, off the control path, and is optimized for size
// (the model's validation and CRC over every table value, the configuration checks: at -O3 their
// unrolled loops took some 11 KB of the Cortex-M7 image's 64 KiB of flash: docs/cross_targets.md).
__attribute__((cold, noinline)) ModelCheck Controller::init(const ModelView& model, const ControllerConfig& config) {
  model_ = model;
  config_ = config;
  const ModelCheck check = validateModel(model);
  model_ok_ = check == ModelCheck::kOk;
  config_ok_ = configValid(config);
  dt_s_ = config_ok_ ? Scalar(1) / config.rate_hz : Scalar(0.002);
  law_config_.mode = config.mode;
  law_config_.lambda = (config.lambda > 0 || !model_ok_) ? config.lambda : model.geometry->lambda;
  law_config_.integral_gain = config.integral_gain;
  law_config_.integral_limit = config.integral_limit;
  law_config_.kalman = config.kalman;
  law_config_.plus_assumed_latency_s = config.assumed_set_age_s;
  if (model_ok_ && model.hasIlvsPlus()) setIlvsPlusFilters(*model.geometry, *model.plus, law_config_);
  enabled_ = config.start_enabled;
  supervisor_ = SupervisorState{};
  // In place (a LawState{} temporary would put its motion history on the stack): what restart()
  // leaves is set when the filters start; the sensor estimate starts afresh.
  law_state_.restart();
  law_state_.sensor = IlvsPlusSensor{};
  output_ = OutputState{};
  output_limited_ = false;
  have_features_ = false;
  last_overruns_ = 0;
  initialized_ = true;
  return check;
}

bool Controller::featuresValid(const FeatureSet& features) const {
  const CameraIntrinsics& camera = model_.geometry->camera;
  for (int i = 0; i < kCorners; ++i) {
    const float u = features.corners_px[2 * i];
    const float v = features.corners_px[2 * i + 1];
    // Written so that NaN fails every comparison and is rejected.
    if (!(u >= 0.0f && u < float(camera.width_px) && v >= 0.0f && v < float(camera.height_px))) return false;
  }
  return true;
}

bool Controller::modeAvailable() const {
  if (law_config_.mode == CompensationMode::kGmr) return !model_.gmr.empty();
  if (law_config_.mode == CompensationMode::kIlvsPlus) return model_.hasIlvsPlus();
  return true;
}

void Controller::applyCommand(const HostCommand& command) {
  switch (command.request) {
    case HostRequest::kKeepAlive: break;
    case HostRequest::kEnable: enabled_ = true; break;
    case HostRequest::kStop: enabled_ = false; break;
    case HostRequest::kSetMode:
      // A mode change while servoing would be a step in the command: honoured only at rest.
      if (supervisor_.state != ControllerState::kServoing &&
          static_cast<std::uint8_t>(command.mode) < kCompensationModeCount) {
        law_config_.mode = command.mode;
      }
      break;
  }
}

void Controller::stepInto(std::uint64_t now_us, const ControllerInputs& inputs, ControllerOutputs& out) {
  assert(initialized_ && "Controller::step() before init()");
  if (!initialized_) {  // misuse in a release build: report a latched fault, command nothing
    out = ControllerOutputs{};
    out.status.state = ControllerState::kSafeStop;
    out.status.reason = StopReason::kBadConfig;
    return;
  }
  // The law's fields are written below when it is evaluated; a step that does not evaluate it
  // clears them once (not every step).
  const bool law_was_evaluated = out.law_evaluated;
  out.law_evaluated = false;
  const int commands = inputs.command_count < kMaxCommandsPerStep ? inputs.command_count : kMaxCommandsPerStep;
  for (int i = 0; i < commands; ++i) applyCommand(inputs.commands[i]);

  SupervisorInputs seen;
  seen.model_ok = model_ok_;
  seen.config_ok = config_ok_;
  seen.enabled = enabled_;
  seen.mode_available = modeAvailable();
  seen.output_at_rest = isAtRest(output_);
  if (inputs.features != nullptr && model_ok_) {
    if (featuresValid(*inputs.features)) {
      for (int i = 0; i < kFeatureDim; ++i) last_features_px_(i) = Scalar(inputs.features->corners_px[i]);
      last_features_us_ = now_us;
      // The set's age: the controller's time less its camera time, both modulo 4096 ms (an age of a
      // second or more, a camera clock ahead of this one, is kept as it is: ILVS+ reports it in Status).
      last_features_timing_.camera_time_ms = inputs.features->camera_time_ms;
      last_features_timing_.age_known = config_.camera_time_on_controller_clock;
      last_features_timing_.age_s =
          Scalar(cameraTimeDifferenceMs(static_cast<std::uint32_t>((now_us / 1000u) % kCameraClockModulo_ms),
                                        inputs.features->camera_time_ms)) *
          Scalar(1e-3);
      have_features_ = true;
      seen.fresh_valid_features = true;
    } else {
      seen.invalid_features = true;
    }
  }
  const std::uint64_t age_us = have_features_ ? now_us - last_features_us_ : UINT64_MAX;
  out.feature_age_us = age_us > UINT32_MAX ? UINT32_MAX : static_cast<std::uint32_t>(age_us);
  seen.features_stale = age_us > config_.feature_timeout_us;

  SupervisorState next = nextSupervisorState(supervisor_, seen);
  Twist desired = Twist::Zero();
  if (next.state == ControllerState::kServoing) {
    // Servoing (re)starts: fresh integral, the Kalman filter restarts from this set.
    if (supervisor_.state != ControllerState::kServoing) law_state_.restart();
    // output_ is still the previous step's command: what moved the camera since the last step.
    computeLawInto(last_features_px_, model_, law_config_, law_state_, dt_s_, output_limited_, seen.fresh_valid_features,
                   output_.velocity, out.law, last_features_timing_);
    out.law_evaluated = true;
    if (out.law.gmr_status == GmrStatus::kOk && out.law.velocity.allFinite()) {
      desired = out.law.velocity;
    } else {
      seen.non_finite_command = true;
      next = nextSupervisorState(next, seen);
    }
  }
  supervisor_ = next;
  if (!out.law_evaluated && law_was_evaluated) out.law = LawOutput{};

  LimitReport limit_report;
  output_ = limitOutput(desired, output_, config_.limits, dt_s_, &limit_report);
  output_limited_ = limit_report.limited;
  out.velocity = output_.velocity;

  std::uint8_t faults = 0;
  if (seen.features_stale && enabled_) faults |= fault_bits::kStaleFeatures;
  if (seen.invalid_features) faults |= fault_bits::kInvalidFeatures;
  if (seen.non_finite_command) faults |= fault_bits::kNonFiniteCommand;
  if (!model_ok_) faults |= fault_bits::kModelIntegrity;
  if (!seen.mode_available) faults |= fault_bits::kModelUnavailable;
  if (limit_report.limited) faults |= fault_bits::kOutputSaturated;
  if (inputs.overruns != last_overruns_) faults |= fault_bits::kOverrun;
  if (out.law_evaluated && law_config_.mode == CompensationMode::kIlvsPlus && out.law.sensor_outside) {
    faults |= fault_bits::kSensorOutsideModel;
  }
  last_overruns_ = inputs.overruns;

  out.status.state = supervisor_.state;
  out.status.reason = supervisor_.reason;
  out.status.mode = law_config_.mode;
  out.status.enabled = enabled_;
  out.status.fault_bits = faults;
  out.status.rejected_frames = inputs.rejected_frames;
  out.status.overruns = inputs.overruns;
}

}  // namespace ilvs
