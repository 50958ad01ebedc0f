// The firmware controller: one deterministic step(now, inputs) → outputs, called at a fixed rate.
//
// Per step: apply host commands → validate the feature set (if one arrived) → watchdog →
// control law (control_law.hpp) → supervisor (supervisor.hpp) → output stage (limits.hpp).
// Outside kServoing the desired twist is zero, so the command ramps down to rest.
//
// Error contract: bad data never reaches the actuator command. Non-finite or out-of-image
// features, stale features, a non-finite law output or a failed model check lead to kSafeStop
// with a reason (types.hpp); the command sent is always finite and within the limits.
// A rejected configuration (rate_hz ≤ 0, non-positive limits, …) latches kSafeStop(kBadConfig);
// step() before init() is misuse: an assert in debug builds, a zero command otherwise.
//
// Real-time: init() validates the model and may take time; step() and the accessors do not
// allocate, block, log or make OS calls.
#pragma once

#include <cstdint>

#include "ilvs/control_law.hpp"
#include "ilvs/limits.hpp"
#include "ilvs/model.hpp"
#include "ilvs/supervisor.hpp"
#include "ilvs/types.hpp"

namespace ilvs {

struct ControllerConfig {
  Scalar rate_hz = 500;                         // loop rate; dt = 1/rate_hz is used for integration and limits
  CompensationMode mode = CompensationMode::kNone;
  Scalar lambda = 0;                            // λ [1/s]; ≤ 0 takes the model's λ
  Scalar integral_gain = 1;                     // k_i for kIntegral [1/s²]
  Twist integral_limit = Twist::Constant(Scalar(0.5));  // [m/s, rad/s]
  KalmanConfig kalman{};                        // q, r, P₀ and the limit of kKalman (control_law.hpp)
  std::uint32_t feature_timeout_us = 100000;    // watchdog: a 30 Hz camera may miss 2 frames
  OutputLimits limits = pandaCartesianLimits();
  bool start_enabled = false;                   // true: no host enable needed (in-process use)
  // The feature sets' camera times are on this controller's clock (in-process, or bus-synchronous:
  // the host's Sync time is the step's time): a set's age at arrival is measured and ILVS+ uses it.
  // Otherwise ILVS+ takes every set as LawConfig::plus_assumed_latency_s old.
  bool camera_time_on_controller_clock = false;
  Scalar assumed_set_age_s = 0;  // ILVS+: the sets' age when the clocks differ (the camera's known latency) [s]
};

inline constexpr int kMaxCommandsPerStep = 4;

struct ControllerInputs {
  const FeatureSet* features = nullptr;  // a complete set that arrived since the last step, if any
  HostCommand commands[kMaxCommandsPerStep] = {};
  int command_count = 0;                 // commands beyond kMaxCommandsPerStep are dropped
  std::uint32_t overruns = 0;            // the loop's missed deadlines so far (from the port)
  std::uint32_t rejected_frames = 0;     // the decoder's rejections so far (from the CAN node)
};

struct ControllerOutputs {
  Twist velocity = Twist::Zero();  // camera twist to send (v [m/s], ω [rad/s]), finite, within limits
  ControllerStatus status{};
  LawOutput law;                   // e, ε, ρ̂ and v before limits of the last law evaluation
  bool law_evaluated = false;      // whether `law` is from this step
  std::uint32_t feature_age_us = 0;  // now − arrival of the last valid set (saturates)
};

class Controller {
 public:
  // Validates the model (CRC, shapes) and resets all state. Returns the model check; a failed
  // check leaves the controller latched in kSafeStop(kModelIntegrity) but still steppable.
  ModelCheck init(const ModelView& model, const ControllerConfig& config);

  // One control period. stepInto() writes into `out`, which must be a default ControllerOutputs or
  // this controller's previous outputs (a CanNode keeps its own): no fresh ControllerOutputs is
  // zeroed and copied in the control loop. `out.law` is this step's evaluation if law_evaluated,
  // else all zero.
  void stepInto(std::uint64_t now_us, const ControllerInputs& inputs, ControllerOutputs& out);
  ControllerOutputs step(std::uint64_t now_us, const ControllerInputs& inputs) {
    ControllerOutputs out;
    stepInto(now_us, inputs, out);
    return out;
  }

  const ControllerConfig& config() const { return config_; }
  const ModelView& model() const { return model_; }
  SupervisorState supervisor() const { return supervisor_; }

 private:
  bool featuresValid(const FeatureSet& features) const;
  bool modeAvailable() const;
  void applyCommand(const HostCommand& command);

  ModelView model_{};
  ControllerConfig config_{};
  LawConfig law_config_{};
  Scalar dt_s_ = 0;
  bool initialized_ = false;
  bool model_ok_ = false;
  bool config_ok_ = false;
  bool enabled_ = false;
  SupervisorState supervisor_{};
  LawState law_state_{};
  OutputState output_{};
  bool output_limited_ = false;
  bool have_features_ = false;
  FeatureVector last_features_px_ = FeatureVector::Zero();
  SetTiming last_features_timing_{};
  std::uint64_t last_features_us_ = 0;
  std::uint32_t last_overruns_ = 0;
};

}  // namespace ilvs
