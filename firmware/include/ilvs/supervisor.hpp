// Supervisor: the controller's state machine, as one pure transition function.
//
//   kBoot ──model ok──▶ kWaitingForFeatures ──enabled ∧ mode available ∧ fresh valid set──▶ kServoing
//     │                        ▲                                                            │
//     │ model or config fails            └──────── output at rest ∧ fault not latched ◀── kSafeStop ◀─┘
//     ▼                                                                        host stop, stale or
//   kSafeStop (kModelIntegrity / kBadConfig, latched for good)                              invalid features,
//                                                                              non-finite command
// - In kSafeStop the command ramps to zero through the output stage (limits.hpp), so it reaches
//   rest within stopTimeBound(); only then may the controller wait for features again.
// - Re-entering kServoing needs a feature set that arrived in that very step (fresh) and the
//   host's enable; a host stop clears the enable, input faults do not (servoing resumes when
//   valid input returns).
//
// Real-time: nextSupervisorState() is a pure function; no allocation.
#pragma once

#include "ilvs/types.hpp"

namespace ilvs {

struct SupervisorState {
  ControllerState state = ControllerState::kBoot;
  StopReason reason = StopReason::kNone;
};

// What the controller observed in this step.
struct SupervisorInputs {
  bool model_ok = false;             // validateModel() passed at init
  bool config_ok = false;            // the controller configuration passed its check at init
  bool enabled = false;              // the host's enable is standing
  bool mode_available = false;       // the selected compensation can run (GMR needs tables)
  bool fresh_valid_features = false; // a valid complete feature set arrived in this step
  bool invalid_features = false;     // a feature set arrived in this step and failed validation
  bool features_stale = false;       // the last valid set is older than the watchdog timeout
  bool non_finite_command = false;   // the law produced NaN/Inf in this step
  bool output_at_rest = false;       // the commanded twist and its rate are exactly zero
};

SupervisorState nextSupervisorState(const SupervisorState& current, const SupervisorInputs& in);

const char* toString(ControllerState state);
const char* toString(StopReason reason);

}  // namespace ilvs
