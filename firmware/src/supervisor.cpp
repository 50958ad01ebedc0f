#include "ilvs/supervisor.hpp"

namespace ilvs {

namespace {
SupervisorState waiting(const SupervisorInputs& in) {
  if (!in.enabled) return {ControllerState::kWaitingForFeatures, StopReason::kNotEnabled};
  if (!in.mode_available) return {ControllerState::kWaitingForFeatures, StopReason::kModelUnavailable};
  return {ControllerState::kWaitingForFeatures, StopReason::kNone};
}
}  // namespace

SupervisorState nextSupervisorState(const SupervisorState& current, const SupervisorInputs& in) {
  switch (current.state) {
    case ControllerState::kBoot:
      if (!in.model_ok) return {ControllerState::kSafeStop, StopReason::kModelIntegrity};
      if (!in.config_ok) return {ControllerState::kSafeStop, StopReason::kBadConfig};
      return waiting(in);

    case ControllerState::kWaitingForFeatures: {
      const SupervisorState next = waiting(in);
      const bool may_servo = next.reason == StopReason::kNone;
      if (may_servo && in.fresh_valid_features) return {ControllerState::kServoing, StopReason::kNone};
      return next;
    }

    case ControllerState::kServoing:
      // Order = priority of the reported reason when several hold at once.
      if (!in.enabled) return {ControllerState::kSafeStop, StopReason::kHostStop};
      if (in.invalid_features) return {ControllerState::kSafeStop, StopReason::kInvalidFeatures};
      if (in.features_stale) return {ControllerState::kSafeStop, StopReason::kStaleFeatures};
      if (in.non_finite_command) return {ControllerState::kSafeStop, StopReason::kNonFiniteCommand};
      if (!in.mode_available) return {ControllerState::kSafeStop, StopReason::kModelUnavailable};
      return current;

    case ControllerState::kSafeStop:
      if (current.reason == StopReason::kModelIntegrity || current.reason == StopReason::kBadConfig) {
        return current;  // latched for good
      }
      if (in.output_at_rest) return waiting(in);
      return current;
  }
  return {ControllerState::kSafeStop, StopReason::kModelIntegrity};  // unreachable: corrupted state
}

const char* toString(ControllerState state) {
  switch (state) {
    case ControllerState::kBoot: return "boot";
    case ControllerState::kWaitingForFeatures: return "waiting-for-features";
    case ControllerState::kServoing: return "servoing";
    case ControllerState::kSafeStop: return "safe-stop";
  }
  return "unknown";
}

const char* toString(StopReason reason) {
  switch (reason) {
    case StopReason::kNone: return "none";
    case StopReason::kNotEnabled: return "not-enabled";
    case StopReason::kHostStop: return "host-stop";
    case StopReason::kStaleFeatures: return "stale-features";
    case StopReason::kInvalidFeatures: return "invalid-features";
    case StopReason::kNonFiniteCommand: return "non-finite-command";
    case StopReason::kModelIntegrity: return "model-integrity";
    case StopReason::kModelUnavailable: return "model-unavailable";
    case StopReason::kBadConfig: return "bad-config";
    case StopReason::kMissingKey: return "missing-key";
  }
  return "unknown";
}

}  // namespace ilvs
