// The simulated arm: a URDF loaded into Simbody (ArmModel), driven by a 1 kHz joint-velocity
// controller like the Franka's, with an eye-in-hand camera frame as the tip.
//
// Each control tick (period T):
//   1. the commanded q̇d is limited per joint (see limitCommand() in arm_sim.cpp):
//        |q̇d| <= v_max;  |q̇d − q̇d_prev| <= a_max·T;
//        toward a position limit, q̇d <= min(sqrt(2·β·a_max·d), Kp·d) with d the distance from q
//        to the limit (less a margin): the joint can always brake in time and creeps up to the
//        limit; nothing further in once there.
//   2. τ = g(q) + M(q)·Kv·(q̇d − q̇) (+ c(q, q̇) if compensate_coriolis), clamped to the URDF
//      effort limits, held for the tick;
//   3. the rigid-body dynamics (gravity −9.81 z, Simbody's forward dynamics) are integrated over the
//      tick in one fixed step (ArmIntegrator): by default the acceleration at the tick's start held
//      over the tick, one evaluation of the dynamics. The torque is held over the tick and the
//      closed-loop velocity dynamics (time constant 1/Kv = 10 ms) are ten times slower than the
//      step: over 10 s of the closed loop q stays within 1e-3 rad of Runge–Kutta–Merson at 1e-10,
//      the camera within 1 mm (tested), at about half the trapezoid's cost.
// Time advances in whole ticks. Not thread-safe, const accessors included (Simbody fills caches).
#pragma once

#include <map>
#include <memory>
#include <string>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "arm_model.hpp"

namespace ilvs::sim {

using Twist6d = Eigen::Matrix<double, 6, 1>;                   // (v [m/s], ω [rad/s])
using CameraJacobian = Eigen::Matrix<double, 6, Eigen::Dynamic>;  // q̇ [rad/s] → (v, ω) in the camera frame

// How a tick's dynamics are integrated (ArmSimConfig::integrator), y = (q, u), f = Simbody's forward dynamics:
enum class ArmIntegrator {
  kConstantAcceleration,  // u₁ = u₀ + h·u̇(t₀, y₀), q₁ = q₀ + (h/2)(u₀ + u₁) (Pins: q̇ = u): one evaluation of f
  kTrapezoid,          // y₁ = y₀ + (h/2)·(f(y₀) + f(y₀ + h·f(y₀))), Simbody's RK2 tableau: two evaluations
  kSimbodyRungeKutta2,      // the trapezoid through Simbody's RungeKutta2Integrator (kTrapezoid's reference, to the bit)
  kSimbodyRungeKuttaMerson  // Simbody's error-controlled Runge–Kutta–Merson at `reference_accuracy` (accuracy's reference)
};
// How cameraJacobian() / frameJacobian() are computed (the same matrix to rounding; tested):
enum class ArmJacobian {
  kJointAxes,  // column i: (zᵢ × (p − oᵢ); zᵢ) from joint i's world axis zᵢ and origin oᵢ, already known
  kSimbody     // SimbodyMatterSubsystem::calcFrameJacobian
};

struct ArmSimConfig {
  std::string tip_frame = "camera_optical";  // URDF link used by cameraPose() / cameraJacobian()
  double control_period_s = 1e-3;
  double velocity_gain_per_s = 100.0;  // Kv
  // Not URDF fields: per joint name; every revolute joint of the URDF must be listed.
  std::map<std::string, double> acceleration_limits_rad_s2 = pandaJointAccelerationLimits();
  // Commanded motion settles this far inside the position limits (a safety band for the loop's
  // lag; the joint never reaches the hard limit).
  double position_limit_margin_rad = 0.01;
  // β: braking toward a position limit plans with this fraction of a_max, leaving headroom for
  // the loop's lag (the joint runs slightly ahead of a falling command).
  double braking_fraction = 0.5;
  // Kp: within the last stretch before a limit the command is Kp·distance, an exponential stop.
  // Kp·v <= 2β·a_max where this takes over, so it never needs more than a_max either (β = 1/2);
  // Kp << Kv keeps the approach overdamped.
  double limit_approach_gain_per_s = 10.0;
  // Adds the Coriolis/centrifugal torques c(q, q̇) to the law (computed torque): the loop is then
  // first order up to the torque being held over a tick. Off (the law as specified), the
  // uncompensated c(q, q̇) leaves a small velocity error ≈ (Kv·M)⁻¹·c (≈ 1 % at 1–2 rad/s).
  bool compensate_coriolis = false;
  ArmIntegrator integrator = ArmIntegrator::kConstantAcceleration;
  double reference_accuracy = 1e-10;  // kSimbodyRungeKuttaMerson's
  ArmJacobian jacobian = ArmJacobian::kJointAxes;
};

class ArmSim {
 public:
  // Throws UrdfError for a bad URDF or an unknown tip frame, std::invalid_argument for a bad config.
  explicit ArmSim(const std::string& urdf_path, ArmSimConfig config = {});
  ArmSim(ArmModel model, ArmSimConfig config);
  ~ArmSim();
  ArmSim(const ArmSim&) = delete;
  ArmSim& operator=(const ArmSim&) = delete;

  int dof() const;
  const ArmModel& model() const;
  const ArmSimConfig& config() const;
  const JointLimits& jointLimits() const;  // incl. acceleration limits from the config

  // Teleports the arm: q [rad] (must be within the position limits), q̇ = 0, q̇d = 0.
  void setJointPositions(const Eigen::VectorXd& q_rad);
  // Requested joint velocities [rad/s], held until the next command; limited every tick.
  void commandJointVelocities(const Eigen::VectorXd& qd_rad_s);
  // Runs the controller and the dynamics for `seconds` (≥ 0), in whole control ticks; the part
  // of a tick left over carries to the next call.
  void advance(double seconds);

  double time() const;            // [s], a whole number of ticks
  Eigen::VectorXd q() const;      // [rad]
  Eigen::VectorXd qdot() const;   // [rad/s]
  const Eigen::VectorXd& requestedJointVelocities() const;  // as last commanded [rad/s]
  const Eigen::VectorXd& limitedJointVelocities() const;    // q̇d after the limits, last tick [rad/s]
  const Eigen::VectorXd& jointTorques() const;              // τ applied during the last tick [N·m]

  // Pose of any URDF link frame in the world (the URDF root frame).
  Eigen::Isometry3d worldPose(const std::string& frame_name) const;
  Eigen::Isometry3d cameraPose() const;  // world_T_cam (the tip frame)
  // Forward kinematics at any q (limits not checked), leaving the simulation untouched.
  Eigen::Isometry3d worldPoseAt(const Eigen::VectorXd& q_rad, const std::string& frame_name) const;
  // Maps q̇ to the camera twist (v, ω), both expressed in the camera frame: v is the velocity of
  // the camera origin, ω the angular velocity.
  CameraJacobian cameraJacobian() const;
  CameraJacobian frameJacobian(const std::string& frame_name) const;  // same, for any frame

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace ilvs::sim
