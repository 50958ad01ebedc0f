// Output stage: per-axis velocity saturation and a rate limiter on acceleration and jerk.
//
// A step in commanded velocity is what real arms reject ("acceleration discontinuity"), so
// every command the controller sends passes through limitOutput(), including the ramp to zero
// of a safe stop.
//
// Guarantees, per axis i, for finite `last` within the limits:
//   |v_i| ≤ max_velocity_i,  |v_i − last.v_i| ≤ max_acceleration_i · dt,
//   and |a_i − last.a_i| ≤ max_jerk_i · dt unless breaking it is needed to keep the velocity
//   limit (priority: velocity, then acceleration, then jerk).
// A non-finite desired velocity is treated as a request to stop (zero) and reported.
// Stopping from any admissible state takes at most stopTimeBound(limits, dt).
//
// Real-time: pure function, no state of its own (the caller keeps OutputState), no allocation.
#pragma once

#include "ilvs/types.hpp"

namespace ilvs {

struct OutputLimits {
  Twist max_velocity;      // [m/s] ×3, [rad/s] ×3
  Twist max_acceleration;  // [m/s²] ×3, [rad/s²] ×3
  Twist max_jerk;          // [m/s³] ×3, [rad/s³] ×3
};

// Franka Panda Cartesian limits (translation 1.7 m/s, 13 m/s², 6500 m/s³;
// rotation 2.5 rad/s, 25 rad/s², 12500 rad/s³), applied per axis of the camera twist.
OutputLimits pandaCartesianLimits();

struct OutputState {
  Twist velocity = Twist::Zero();      // last commanded twist
  Twist acceleration = Twist::Zero();  // its last change rate
};

struct LimitReport {
  bool limited = false;        // saturation or rate limiting changed the command
  bool non_finite_input = false;
};

// Next command towards `desired` from `last`, after dt [s] (dt > 0).
OutputState limitOutput(const Twist& desired, const OutputState& last, const OutputLimits& limits, Scalar dt,
                        LimitReport* report = nullptr);

// Upper bound [s] on the time limitOutput() needs to bring any admissible state to rest:
// max over axes of v_max/a_max + 3·a_max/j_max, plus two steps of discretization
// (Panda defaults at 500 Hz: 0.1408 s).
Scalar stopTimeBound(const OutputLimits& limits, Scalar dt);

bool isAtRest(const OutputState& state);

}  // namespace ilvs
