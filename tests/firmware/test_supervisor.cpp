// Every transition of the supervisor's state machine, as a pure function.
#include <gtest/gtest.h>

#include "ilvs/supervisor.hpp"

namespace ilvs {
namespace {

SupervisorInputs healthy() {
  SupervisorInputs in;
  in.model_ok = true;
  in.config_ok = true;
  in.enabled = true;
  in.mode_available = true;
  return in;
}

constexpr SupervisorState kBoot{ControllerState::kBoot, StopReason::kNone};
constexpr SupervisorState kWaiting{ControllerState::kWaitingForFeatures, StopReason::kNone};
constexpr SupervisorState kServo{ControllerState::kServoing, StopReason::kNone};

void expectState(const SupervisorState& got, ControllerState state, StopReason reason) {
  EXPECT_EQ(got.state, state) << toString(got.state);
  EXPECT_EQ(got.reason, reason) << toString(got.reason);
}

TEST(Supervisor, BootGoesToWaitingWhenModelAndConfigAreGood) {
  expectState(nextSupervisorState(kBoot, healthy()), ControllerState::kWaitingForFeatures, StopReason::kNone);
  SupervisorInputs in = healthy();
  in.enabled = false;
  expectState(nextSupervisorState(kBoot, in), ControllerState::kWaitingForFeatures, StopReason::kNotEnabled);
}

TEST(Supervisor, BootLatchesModelAndConfigFaults) {
  SupervisorInputs in = healthy();
  in.model_ok = false;
  const SupervisorState model_fault = nextSupervisorState(kBoot, in);
  expectState(model_fault, ControllerState::kSafeStop, StopReason::kModelIntegrity);
  in = healthy();
  in.config_ok = false;
  const SupervisorState config_fault = nextSupervisorState(kBoot, in);
  expectState(config_fault, ControllerState::kSafeStop, StopReason::kBadConfig);
  // Latched: nothing brings them back, not even rest, enable and fresh features.
  SupervisorInputs everything = healthy();
  everything.output_at_rest = true;
  everything.fresh_valid_features = true;
  for (const SupervisorState& latched : {model_fault, config_fault}) {
    SupervisorState s = latched;
    for (int i = 0; i < 10; ++i) s = nextSupervisorState(s, everything);
    expectState(s, ControllerState::kSafeStop, latched.reason);
  }
}

TEST(Supervisor, WaitingNeedsEnableModeAndFreshFeatures) {
  SupervisorInputs in = healthy();
  expectState(nextSupervisorState(kWaiting, in), ControllerState::kWaitingForFeatures, StopReason::kNone);
  in.fresh_valid_features = true;
  expectState(nextSupervisorState(kWaiting, in), ControllerState::kServoing, StopReason::kNone);
  in.enabled = false;
  expectState(nextSupervisorState(kWaiting, in), ControllerState::kWaitingForFeatures, StopReason::kNotEnabled);
  in.enabled = true;
  in.mode_available = false;
  expectState(nextSupervisorState(kWaiting, in), ControllerState::kWaitingForFeatures, StopReason::kModelUnavailable);
}

TEST(Supervisor, ServoingStopsOnEachFaultWithItsReason) {
  struct Case {
    void (*apply)(SupervisorInputs&);
    StopReason reason;
  };
  const Case cases[] = {
      {[](SupervisorInputs& in) { in.enabled = false; }, StopReason::kHostStop},
      {[](SupervisorInputs& in) { in.invalid_features = true; }, StopReason::kInvalidFeatures},
      {[](SupervisorInputs& in) { in.features_stale = true; }, StopReason::kStaleFeatures},
      {[](SupervisorInputs& in) { in.non_finite_command = true; }, StopReason::kNonFiniteCommand},
      {[](SupervisorInputs& in) { in.mode_available = false; }, StopReason::kModelUnavailable},
  };
  for (const Case& c : cases) {
    SupervisorInputs in = healthy();
    c.apply(in);
    expectState(nextSupervisorState(kServo, in), ControllerState::kSafeStop, c.reason);
  }
  expectState(nextSupervisorState(kServo, healthy()), ControllerState::kServoing, StopReason::kNone);
}

TEST(Supervisor, HostStopOutranksInputFaults) {
  SupervisorInputs in = healthy();
  in.enabled = false;
  in.features_stale = true;
  in.non_finite_command = true;
  expectState(nextSupervisorState(kServo, in), ControllerState::kSafeStop, StopReason::kHostStop);
}

TEST(Supervisor, SafeStopWaitsForRestThenWaitsForFeatures) {
  const SupervisorState stopped{ControllerState::kSafeStop, StopReason::kStaleFeatures};
  SupervisorInputs in = healthy();
  in.fresh_valid_features = true;  // features are back, but the ramp is not over
  expectState(nextSupervisorState(stopped, in), ControllerState::kSafeStop, StopReason::kStaleFeatures);
  in.output_at_rest = true;
  // At rest: back to waiting, never straight to servoing.
  expectState(nextSupervisorState(stopped, in), ControllerState::kWaitingForFeatures, StopReason::kNone);
  const SupervisorState host_stopped{ControllerState::kSafeStop, StopReason::kHostStop};
  in.enabled = false;
  expectState(nextSupervisorState(host_stopped, in), ControllerState::kWaitingForFeatures, StopReason::kNotEnabled);
}

TEST(Supervisor, CorruptedStateFailsSafe) {
  const SupervisorState corrupted{static_cast<ControllerState>(42), StopReason::kNone};
  expectState(nextSupervisorState(corrupted, healthy()), ControllerState::kSafeStop, StopReason::kModelIntegrity);
}

}  // namespace
}  // namespace ilvs
