// Camera twist → joint velocities for a redundant arm (differential inverse kinematics).
//
//   q̇ = J#·v + (I − J⁺J)·q̇₀,     q̇₀ = −k·∇H(q)
//
// J# is damped least squares, J# = Jᵀ(J·Jᵀ + μ²I)⁻¹ = Σ σᵢ/(σᵢ² + μ²)·vᵢ·uᵢᵀ (SVD J = U·Σ·Vᵀ), with
// the damping raised near singularities (Nakamura–Hanafusa / Chiaverini):
//   μ² = μ₀² + μ_s²·(1 − (σ_min/ε)²)   if σ_min < ε,   μ₀² otherwise.
// J⁺ is the plain pseudo-inverse (σᵢ below a tolerance count as 0), so I − J⁺J projects exactly
// onto the null space of J and the secondary task does not change the camera twist.
// H is a joint-limit distance cost, zero at mid-range:
//   H(q) = ½·Σᵢ ((qᵢ − q̄ᵢ)/(Δᵢ/2))²,   q̄ᵢ = (lowerᵢ + upperᵢ)/2,  Δᵢ = upperᵢ − lowerᵢ,
//   ∂H/∂qᵢ = 4·(qᵢ − q̄ᵢ)/Δᵢ²,
// so the null-space motion always descends H (∇Hᵀ·q̇ = −k·∇Hᵀ(I − J⁺J)∇H ≤ 0 when v = 0).
// J's rows mix m/s and rad/s, so its singular values (and μ, ε) are in mixed units (≈ m).
#pragma once

#include <Eigen/Core>

#include "arm_model.hpp"
#include "arm_sim.hpp"

namespace ilvs::sim {

struct CameraIkOptions {
  double damping = 1e-3;                // μ₀
  double singular_damping = 0.05;       // μ_s, the extra damping reached at σ_min = 0
  double singular_threshold = 0.02;     // ε: below this σ_min the extra damping fades in
  double pinv_tolerance = 1e-6;         // σᵢ below this count as 0 in J⁺ (null-space projector)
  double null_space_gain = 0.5;         // k [rad²/s]; at a limit ∂H/∂qᵢ = 2/Δᵢ, so q̇₀ᵢ = −k·2/Δᵢ
  // If any |q̇ᵢ| exceeds the joint velocity limit, scale the whole q̇ down (keeps its direction).
  bool scale_to_velocity_limits = true;
  // How J# and the null space are computed (the same q̇ up to rounding; tested against each other):
  //   kNormalEquations  7 joints with σ_min > pinv_tolerance: J# v = Jᵀ (J·Jᵀ + μ²I)⁻¹ v through a
  //                     6 × 6 LDLT, σ_min² the least eigenvalue of J·Jᵀ, and the null space's one
  //                     direction the last column of Q in the Householder QR of Jᵀ (about a third of
  //                     the SVD's cost, at every 1 ms tick); otherwise the SVD below
  //   kSvd              the SVD, J = U·Σ·Vᵀ, for any n (the reference)
  enum class Solver { kNormalEquations, kSvd };
  Solver solver = Solver::kNormalEquations;
};

// J_cam: 6×n, q̇ → (v, ω) in the camera frame (ArmSim::cameraJacobian()); twist_cam: (v [m/s],
// ω [rad/s]) in the camera frame; q, limits: for the joint-limit task. Returns q̇ [rad/s].
Eigen::VectorXd cameraTwistToJointVelocities(const CameraJacobian& J_cam, const Twist6d& twist_cam,
                                             const Eigen::VectorXd& q_rad, const JointLimits& limits,
                                             const CameraIkOptions& options = {});

double jointLimitCost(const Eigen::VectorXd& q_rad, const JointLimits& limits);                  // H(q)
Eigen::VectorXd jointLimitCostGradient(const Eigen::VectorXd& q_rad, const JointLimits& limits);  // ∇H [1/rad]

}  // namespace ilvs::sim
