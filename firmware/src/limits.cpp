#include "ilvs/limits.hpp"

#include <algorithm>
#include <cmath>

namespace ilvs {

OutputLimits pandaCartesianLimits() {
  OutputLimits limits;
  limits.max_velocity << 1.7f, 1.7f, 1.7f, 2.5f, 2.5f, 2.5f;
  limits.max_acceleration << 13.0f, 13.0f, 13.0f, 25.0f, 25.0f, 25.0f;
  limits.max_jerk << 6500.0f, 6500.0f, 6500.0f, 12500.0f, 12500.0f, 12500.0f;
  return limits;
}

namespace {
// fmin/fmax, not std::min/max: one VMINNM/VMAXNM each on a Cortex-M7 (FPv5) instead of a compare, a
// flag transfer and a conditional move. They differ only for NaN, and every value here is finite.
Scalar clampAbs(Scalar value, Scalar bound) { return std::fmin(std::fmax(value, -bound), bound); }
}  // namespace

OutputState limitOutput(const Twist& desired, const OutputState& last, const OutputLimits& limits, Scalar dt,
                        LimitReport* report) {
  OutputState next;
  LimitReport local;
  for (int i = 0; i < kTwistDim; ++i) {
    const Scalar v_max = limits.max_velocity(i);
    const Scalar a_max = limits.max_acceleration(i);
    const Scalar j_max = limits.max_jerk(i);
    Scalar target = desired(i);
    if (!std::isfinite(target)) {
      local.non_finite_input = true;
      target = 0;
    }
    const Scalar saturated = clampAbs(target, v_max);
    const Scalar error = saturated - last.velocity(i);
    // Acceleration that closes the velocity error without overshoot under the jerk limit: the
    // error left while the acceleration ramps down from a is a²/(2 j_max), hence a = √(2 j_max |error|);
    // never more than closes the error in this one step.
    const Scalar a_closing = std::fabs(error) / dt;
    const Scalar a_profile = std::fmin(a_max, std::sqrt(Scalar(2) * j_max * std::fabs(error)));
    const bool closes_now = a_closing <= a_profile;
    const Scalar a_wanted = std::copysign(closes_now ? a_closing : a_profile, error);
    const Scalar a_lo = last.acceleration(i) - j_max * dt;
    const Scalar a_hi = last.acceleration(i) + j_max * dt;
    const bool jerk_ok = a_wanted >= a_lo && a_wanted <= a_hi;
    Scalar a = clampAbs(std::fmin(std::fmax(a_wanted, a_lo), a_hi), a_max);
    // Land exactly on the target when this step closes the error, so a stop ends at exactly zero.
    Scalar v = (closes_now && jerk_ok) ? saturated : last.velocity(i) + a * dt;
    if (std::fabs(v) > v_max) {  // velocity has priority over the jerk limit
      v = clampAbs(v, v_max);
      a = (v - last.velocity(i)) / dt;
    }
    next.velocity(i) = v;
    next.acceleration(i) = a;
    if (v != target) local.limited = true;
  }
  if (report != nullptr) *report = local;
  return next;
}

Scalar stopTimeBound(const OutputLimits& limits, Scalar dt) {
  Scalar worst = 0;
  for (int i = 0; i < kTwistDim; ++i) {
    // Braking at a_max from v_max, plus up to 3 a_max/j_max of acceleration ramps: undoing an
    // acceleration that points away from rest (a/j) and the speed it still adds (a/2j), then
    // building up and releasing the braking acceleration (a/j), with margin.
    worst = std::max(worst, limits.max_velocity(i) / limits.max_acceleration(i) +
                                Scalar(3) * limits.max_acceleration(i) / limits.max_jerk(i));
  }
  return worst + Scalar(2) * dt;
}

bool isAtRest(const OutputState& state) {
  return state.velocity.isZero(Scalar(0)) && state.acceleration.isZero(Scalar(0));
}

}  // namespace ilvs
