// The visual-servoing control law with a selectable compensation term.
//
//   e = s − s*                        visual error [px]
//   ε = L̂⁺ e                          (paper eq. 7, input of the regression)
//   v = −λ L̂⁺ e + ρ̂(ε) = −λ ε + ρ̂(ε)  (paper eq. 5; with ρ̂ = 0 it is plain IBVS, eq. 1)
// with ρ̂ chosen by CompensationMode:
//   kNone      ρ̂ = 0
//   kGmr       ρ̂ = r_GMR(ε)                                (paper eq. 8, gmr.hpp)
//   kIntegral  ρ̂ = −k_i ∫ ε dt                              (classic PI baseline)
// L̂⁺ is the constant table of the model (its value at s*, Z*), never recomputed here.
//
// PI anti-windup: each axis of k_i ∫ε is clamped to ±integral_limit, and integration is
// frozen while the output stage is limiting the command and integrating would grow |∫ε|.
//
// Real-time: computeLaw() runs in the control loop; no allocation. It returns non-finite
// values only if its inputs are non-finite; the caller (the controller) checks.
#pragma once

#include "ilvs/gmr.hpp"
#include "ilvs/model.hpp"
#include "ilvs/types.hpp"

namespace ilvs {

struct LawConfig {
  CompensationMode mode = CompensationMode::kNone;
  Scalar lambda = 2;             // λ [1/s]
  Scalar integral_gain = 1;      // k_i [1/s²]; λ²/4 makes the PI loop critically damped
  Twist integral_limit = Twist::Constant(Scalar(0.5));  // bound on |k_i ∫ε| per axis [m/s, rad/s]
};

struct LawState {
  Twist integral = Twist::Zero();  // ∫ ε dt [m·s, rad·s]
};

struct LawOutput {
  FeatureVector error_px = FeatureVector::Zero();  // e
  Twist epsilon = Twist::Zero();                   // ε
  Twist compensation = Twist::Zero();              // ρ̂(ε)
  Twist velocity = Twist::Zero();                  // v before the output stage
  GmrStatus gmr_status = GmrStatus::kOk;
};

// One evaluation of the law for features s, updating the PI state over dt [s].
// `output_limited` says whether the output stage limited the previous command (anti-windup).
LawOutput computeLaw(const FeatureVector& s_px, const GeometryTables& geometry, const GmrView& gmr,
                     const LawConfig& config, LawState& state, Scalar dt, bool output_limited);

}  // namespace ilvs
