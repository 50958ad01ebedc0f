#include "arm_sim.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

// Debian's Simbody is built without NDEBUG, and with it StateImpl.h gives CacheEntryInfo
// debug-only members. Every State member is inline in that header, so this file compiles them:
// it must see the library's layout, or a write to a State (updY) corrupts the library's caches.
// A Simbody built Release (with NDEBUG) takes ILVS_SIMBODY_NDEBUG (CMake option of that name).
#if defined(ILVS_SIMBODY_NDEBUG)
#include <Simbody.h>
#elif defined(NDEBUG)
#undef NDEBUG
#include <Simbody.h>
#define NDEBUG
#include <cassert>  // assert() off again for the code below
#else
#include <Simbody.h>
#endif

namespace ilvs::sim {
namespace {

SimTK::Vec3 toVec3(const Eigen::Vector3d& v) { return SimTK::Vec3(v.x(), v.y(), v.z()); }

SimTK::Rotation toRotation(const Eigen::Matrix3d& R) {
  SimTK::Mat33 m;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) m(r, c) = R(r, c);
  return SimTK::Rotation(m);  // re-orthonormalises, harmless for a proper rotation
}

SimTK::Transform toTransform(const Eigen::Isometry3d& X) {
  return SimTK::Transform(toRotation(X.linear()), toVec3(X.translation()));
}

Eigen::Isometry3d toEigen(const SimTK::Transform& X) {
  Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
  for (int r = 0; r < 3; ++r) {
    out.translation()(r) = X.p()[r];
    for (int c = 0; c < 3; ++c) out.linear()(r, c) = X.R().asMat33()(r, c);
  }
  return out;
}

std::string vectorSizeMessage(const char* what, Eigen::Index got, int expected) {
  std::ostringstream os;
  os << what << ": expected " << expected << " values, got " << got;
  return os.str();
}

}  // namespace

struct ArmSim::Impl {
  Impl(ArmModel model_in, ArmSimConfig config_in)
      : model(std::move(model_in)), config(std::move(config_in)), matter(system), forces(system) {
    if (!(config.control_period_s > 0)) throw std::invalid_argument("ArmSimConfig: control_period_s must be > 0");
    if (!(config.velocity_gain_per_s > 0)) throw std::invalid_argument("ArmSimConfig: velocity_gain_per_s must be > 0");
    if (!(config.braking_fraction > 0 && config.braking_fraction <= 1))
      throw std::invalid_argument("ArmSimConfig: braking_fraction must be in (0, 1]");
    if (!(config.limit_approach_gain_per_s > 0))
      throw std::invalid_argument("ArmSimConfig: limit_approach_gain_per_s must be > 0");
    if (!(config.position_limit_margin_rad >= 0))
      throw std::invalid_argument("ArmSimConfig: position_limit_margin_rad must be >= 0");
    if (model.frames.count(config.tip_frame) == 0)
      throw UrdfError("tip frame '" + config.tip_frame + "' is not a link of robot '" + model.robot_name + "'");

    const int n = model.dof();
    limits = model.limits;
    for (int i = 0; i < n; ++i) {
      const std::string& name = limits.joint_names[i];
      const auto it = config.acceleration_limits_rad_s2.find(name);
      if (it == config.acceleration_limits_rad_s2.end() || !(it->second > 0))
        throw std::invalid_argument("ArmSimConfig: no positive acceleration limit for joint '" + name + "'");
      limits.acceleration_rad_s2(i) = it->second;
    }
    for (int i = 0; i < n; ++i)
      if (limits.upper_rad(i) - limits.lower_rad(i) <= 2 * config.position_limit_margin_rad)
        throw std::invalid_argument("ArmSimConfig: position_limit_margin_rad leaves no range for joint '" +
                                    limits.joint_names[i] + "'");

    buildSimbody();
    requested = Eigen::VectorXd::Zero(n);
    limited = Eigen::VectorXd::Zero(n);
    torques = Eigen::VectorXd::Zero(n);
    // Start at mid-range of every joint, at rest.
    resetState(0.5 * (limits.lower_rad + limits.upper_rad), 0.0);
  }

  void buildSimbody() {
    gravity = SimTK::Force::Gravity(forces, matter, -SimTK::ZAxis, 9.81);
    joint_torques = SimTK::Force::DiscreteForces(forces, matter);
    for (const ArmBody& body : model.bodies) {
      // Simbody wants the inertia about the body origin (the loader already shifted it there).
      const Eigen::Matrix3d& I = body.inertia_about_origin_body_kgm2;
      const SimTK::Inertia inertia_about_origin(I(0, 0), I(1, 1), I(2, 2), I(0, 1), I(0, 2), I(1, 2));
      const SimTK::Body::Rigid body_info(
          SimTK::MassProperties(body.mass_kg, toVec3(body.com_body_m), inertia_about_origin));
      // A Pin turns about the common z of its F (on the parent) and M (on the body) frames; rotate
      // both so that z is the URDF axis. At q = 0, F = M, so the body frame is the joint frame.
      const SimTK::Rotation joint_R_pin(SimTK::UnitVec3(toVec3(body.axis_joint)), SimTK::ZAxis);
      const SimTK::Transform parent_X_F = toTransform(body.parent_T_joint) * SimTK::Transform(joint_R_pin);
      const SimTK::Transform body_X_M(joint_R_pin);
      SimTK::MobilizedBody& parent =
          body.parent_body < 0 ? matter.updGround() : mobods[static_cast<std::size_t>(body.parent_body)];
      mobods.push_back(SimTK::MobilizedBody::Pin(parent, parent_X_F, body_info, body_X_M));
    }
    system.realizeTopology();
    u_index.clear();
    const SimTK::State& defaults = system.getDefaultState();
    for (const SimTK::MobilizedBody& mobod : mobods) u_index.push_back(mobod.getFirstUIndex(defaults));
    const int nu = defaults.getNU();
    accel_desired.resize(nu), tau_unclamped.resize(nu), gravity_generalized.resize(nu), tau.resize(nu);
    q_now.resize(model.dof()), qdot_now.resize(model.dof());
    for (const SimTK::MobilizedBody& mobod : mobods) q_index.push_back(mobod.getFirstQIndex(defaults));
    if (config.integrator == ArmIntegrator::kSimbodyRungeKutta2) {
      integrator = std::make_unique<SimTK::RungeKutta2Integrator>(system);
      integrator->setFixedStepSize(config.control_period_s);
    } else if (config.integrator == ArmIntegrator::kSimbodyRungeKuttaMerson) {
      if (!(config.reference_accuracy > 0 && config.reference_accuracy < 1))
        throw std::invalid_argument("ArmSimConfig: reference_accuracy must be in (0, 1)");
      integrator = std::make_unique<SimTK::RungeKuttaMersonIntegrator>(system);
      integrator->setAccuracy(config.reference_accuracy);
    }
    // Torques change at every tick: never hand back states interpolated across a tick boundary.
    if (integrator) integrator->setAllowInterpolation(false);
    // The joints between each body and the ground, for the joint-axes Jacobian.
    ancestors.assign(model.bodies.size(), {});
    for (std::size_t b = 0; b < model.bodies.size(); ++b)
      for (int a = static_cast<int>(b); a >= 0; a = model.bodies[static_cast<std::size_t>(a)].parent_body)
        ancestors[b].push_back(a);
  }

  void resetState(const Eigen::VectorXd& q_rad, double time_s) {
    SimTK::State s = system.getDefaultState();
    s.setTime(time_s);
    for (std::size_t i = 0; i < mobods.size(); ++i) {
      mobods[i].setOneQ(s, SimTK::MobilizerQIndex(0), q_rad(static_cast<Eigen::Index>(i)));
      mobods[i].setOneU(s, SimTK::MobilizerUIndex(0), 0.0);
    }
    joint_torques.clearAllForces(s);
    system.realize(s, SimTK::Stage::Position);
    if (integrator) {
      integrator->initialize(s);
    } else {
      own_state = s;
      system.realize(own_state, SimTK::Stage::Velocity);
    }
  }

  const SimTK::State& state() const { return integrator ? integrator->getState() : own_state; }
  SimTK::State& updState() { return integrator ? integrator->updAdvancedState() : own_state; }

  // One step of the explicit trapezoid rule to t1, Simbody's RungeKutta2Integrator's tableau
  // (0 | ; 1 | 1 ; ½ ½) with its arithmetic, so the same state to the bit:
  //   f0 = f(t0, y0),  f1 = f(t1, y0 + h·f0),  y1 = y0 + (h/2)·(f0 + f1);
  // the end state realized through Velocity, as the integrator leaves it. No error norm, no
  // projection: the step is fixed and the tree has no constraints (Pins have no quaternions).
  void stepTrapezoid(double t1) {
    SimTK::State& s = own_state;
    const double h = t1 - s.getTime();
    system.realize(s, SimTK::Stage::Acceleration);
    y0 = s.getY();
    f0 = s.getYDot();
    SimTK::Vector& y = s.updY();
    for (int i = 0; i < y.size(); ++i) y[i] = y0[i] + h * f0[i];
    s.updTime() = t1;
    system.realize(s, SimTK::Stage::Acceleration);
    f1 = s.getYDot();
    SimTK::Vector& y1 = s.updY();
    for (int i = 0; i < y1.size(); ++i) y1[i] = y0[i] + (h / 2) * (f0[i] + f1[i]);
    system.realize(s, SimTK::Stage::Velocity);
  }

  // The acceleration at the tick's start held over it: u₁ = u₀ + h·u̇₀, q₁ = q₀ + (h/2)·(u₀ + u₁)
  // (a Pin's q̇ is its u), exact when u̇ is constant, as it nearly is under a torque held over the
  // tick. The end state realized through Velocity, as the other steps leave it. The State's time
  // is left where resetState() put it: no force here depends on time, and advancing it would
  // invalidate the Time stage at every tick (7 k instructions a tick on Debian's Simbody);
  // ArmSim::time() counts ticks.
  void stepConstantAcceleration(double h) {
    SimTK::State& s = own_state;
    system.realize(s, SimTK::Stage::Acceleration);
    f0 = s.getUDot();  // copied: updU() invalidates the cache it lives in
    SimTK::Vector& u = s.updU();
    y0 = u;  // u₀
    for (int i = 0; i < u.size(); ++i) u[i] += h * f0[i];
    SimTK::Vector& q = s.updQ();
    for (std::size_t j = 0; j < mobods.size(); ++j) q[q_index[j]] += (h / 2) * (y0[u_index[j]] + u[u_index[j]]);
    system.realize(s, SimTK::Stage::Velocity);
  }

  const FrameOnBody& frame(const std::string& name) const {
    const auto it = model.frames.find(name);
    if (it == model.frames.end())
      throw std::invalid_argument("no frame '" + name + "' in robot '" + model.robot_name + "'");
    return it->second;
  }

  Eigen::Isometry3d worldPose(const SimTK::State& s, const FrameOnBody& frame) const {
    if (frame.body < 0) return frame.body_T_frame;
    system.realize(s, SimTK::Stage::Position);
    return toEigen(mobods[static_cast<std::size_t>(frame.body)].getBodyTransform(s)) * frame.body_T_frame;
  }

  void readJointValues(bool velocities, Eigen::VectorXd& out) const {
    out.resize(model.dof());
    const SimTK::Vector& values = velocities ? state().getU() : state().getQ();
    for (std::size_t i = 0; i < mobods.size(); ++i)
      out(static_cast<Eigen::Index>(i)) = values[velocities ? int(u_index[i]) : int(q_index[i])];
  }
  Eigen::VectorXd jointValues(bool velocities) const {
    Eigen::VectorXd out;
    readJointValues(velocities, out);
    return out;
  }

  // Per joint, in this order:
  //   velocity:      |q̇d| <= v_max
  //   position:      toward a limit, q̇d <= b(d) = min(sqrt(2·β·a_max·d), Kp·d), d = distance from q to
  //                  the limit less the margin: the joint can always brake at β·a_max, and near the
  //                  limit it settles exponentially (time constant 1/Kp) instead of slamming to 0
  //   acceleration:  |q̇d − q̇d_prev| <= a_max·T; consistent with b: along b the command falls at
  //                  β·a_max (sqrt part) or at Kp·b <= 2β·a_max (linear part, b <= 2β·a_max/Kp
  //                  there), so with β = 1/2 braking stays within a_max
  //   at the limit:  d <= 0 → no command further in (only binds if the above was violated)
  void limitCommand(const Eigen::VectorXd& q_rad) {
    const double T = config.control_period_s;
    const double Kp = config.limit_approach_gain_per_s;
    for (int i = 0; i < model.dof(); ++i) {
      const double v_max = limits.velocity_rad_s(i);
      const double a_max = limits.acceleration_rad_s2(i);
      const double braking = config.braking_fraction * a_max;
      const auto bound = [&](double d) { return d <= 0 ? 0.0 : std::min(std::sqrt(2 * braking * d), Kp * d); };
      const double to_upper = limits.upper_rad(i) - config.position_limit_margin_rad - q_rad(i);
      const double to_lower = q_rad(i) - (limits.lower_rad(i) + config.position_limit_margin_rad);

      double v = std::clamp(requested(i), -v_max, v_max);
      v = std::clamp(v, -bound(to_lower), bound(to_upper));
      v = std::clamp(v, limited(i) - a_max * T, limited(i) + a_max * T);
      if (to_upper <= 0) v = std::min(v, 0.0);
      if (to_lower <= 0) v = std::max(v, 0.0);
      limited(i) = v;
    }
  }

  void tick() {
    const SimTK::State& s = state();
    system.realize(s, SimTK::Stage::Velocity);
    readJointValues(false, q_now);
    readJointValues(true, qdot_now);
    limitCommand(q_now);

    accel_desired = 0.0;
    for (int i = 0; i < model.dof(); ++i)
      accel_desired[u_index[i]] = config.velocity_gain_per_s * (limited(i) - qdot_now(i));
    const SimTK::Vector_<SimTK::SpatialVec>& gravity_forces = gravity.getBodyForces(s);
    if (config.compensate_coriolis) {
      // Inverse dynamics: τ = M·q̈d + c(q, q̇) − Jᵀ·F_gravity, with q̈d = Kv·(q̇d − q̇).
      matter.calcResidualForceIgnoringConstraints(s, SimTK::Vector(), gravity_forces, accel_desired, tau_unclamped);
    } else {
      // τ = g(q) + M(q)·Kv·(q̇d − q̇); gravity's generalized force is Jᵀ·F_gravity, holding needs −that.
      matter.multiplyBySystemJacobianTranspose(s, gravity_forces, gravity_generalized);
      matter.multiplyByM(s, accel_desired, tau_unclamped);
      tau_unclamped -= gravity_generalized;
    }

    tau = 0.0;
    for (int i = 0; i < model.dof(); ++i) {
      const SimTK::UIndex u = u_index[i];
      const double effort = limits.effort_Nm(i);
      torques(i) = std::clamp(tau_unclamped[u], -effort, effort);
      tau[u] = torques(i);
    }
    // Held for the whole tick (a discrete state variable, so the integrator sees the change).
    joint_torques.setAllMobilityForces(updState(), tau);

    ++tick_count;
    const double t_next = static_cast<double>(tick_count) * config.control_period_s;
    if (config.integrator == ArmIntegrator::kConstantAcceleration) return stepConstantAcceleration(config.control_period_s);
    if (config.integrator == ArmIntegrator::kTrapezoid) return stepTrapezoid(t_next);
    // The first call after initialize() only reports the start of the interval.
    for (int calls = 0; integrator->getTime() < t_next; ++calls) {
      if (calls > 100000) throw std::runtime_error("ArmSim: Simbody integrator does not reach the next control tick");
      integrator->stepTo(t_next);
    }
  }

  ArmModel model;
  ArmSimConfig config;
  JointLimits limits;

  SimTK::MultibodySystem system;
  SimTK::SimbodyMatterSubsystem matter;
  SimTK::GeneralForceSubsystem forces;
  SimTK::Force::Gravity gravity;
  SimTK::Force::DiscreteForces joint_torques;
  std::vector<SimTK::MobilizedBody> mobods;  // joint i moves mobods[i]
  std::vector<SimTK::UIndex> u_index;        // joint i ↔ Simbody u
  std::vector<SimTK::QIndex> q_index;        // joint i ↔ Simbody q
  std::vector<std::vector<int>> ancestors;   // body b and the bodies between it and the ground
  std::unique_ptr<SimTK::Integrator> integrator;  // only with the kSimbody… integrators
  SimTK::State own_state;                         // otherwise: the step advances this
  SimTK::Vector y0, f0, f1;                       // the steps' scratch
  SimTK::Vector accel_desired, tau_unclamped, gravity_generalized, tau;  // tick()'s
  Eigen::VectorXd q_now, qdot_now;                                       // tick()'s

  long long tick_count = 0;
  double pending_s = 0;  // requested time not yet run (less than a tick)
  Eigen::VectorXd requested, limited, torques;
};

ArmSim::ArmSim(const std::string& urdf_path, ArmSimConfig config)
    : ArmSim(loadArmModelFromFile(urdf_path), std::move(config)) {}

ArmSim::ArmSim(ArmModel model, ArmSimConfig config)
    : impl_(std::make_unique<Impl>(std::move(model), std::move(config))) {}

ArmSim::~ArmSim() = default;

int ArmSim::dof() const { return impl_->model.dof(); }
const ArmModel& ArmSim::model() const { return impl_->model; }
const ArmSimConfig& ArmSim::config() const { return impl_->config; }
const JointLimits& ArmSim::jointLimits() const { return impl_->limits; }

void ArmSim::setJointPositions(const Eigen::VectorXd& q_rad) {
  if (q_rad.size() != dof()) throw std::invalid_argument(vectorSizeMessage("setJointPositions", q_rad.size(), dof()));
  const JointLimits& limits = impl_->limits;
  for (int i = 0; i < dof(); ++i)
    if (!(q_rad(i) >= limits.lower_rad(i) && q_rad(i) <= limits.upper_rad(i))) {
      std::ostringstream os;
      os << "setJointPositions: " << limits.joint_names[i] << " = " << q_rad(i) << " rad is outside ["
         << limits.lower_rad(i) << ", " << limits.upper_rad(i) << "]";
      throw std::invalid_argument(os.str());
    }
  impl_->requested.setZero();
  impl_->limited.setZero();
  impl_->torques.setZero();
  impl_->resetState(q_rad, time());
}

void ArmSim::commandJointVelocities(const Eigen::VectorXd& qd_rad_s) {
  if (qd_rad_s.size() != dof())
    throw std::invalid_argument(vectorSizeMessage("commandJointVelocities", qd_rad_s.size(), dof()));
  if (!qd_rad_s.allFinite()) throw std::invalid_argument("commandJointVelocities: non-finite value");
  impl_->requested = qd_rad_s;
}

void ArmSim::advance(double seconds) {
  if (!(seconds >= 0)) throw std::invalid_argument("advance: seconds must be >= 0");
  const double T = impl_->config.control_period_s;
  impl_->pending_s += seconds;
  // The 1e-9 absorbs rounding, so advance(0.001) runs one 1 ms tick.
  const auto ticks = static_cast<long long>(std::floor(impl_->pending_s / T + 1e-9));
  impl_->pending_s = std::max(0.0, impl_->pending_s - static_cast<double>(ticks) * T);
  for (long long k = 0; k < ticks; ++k) impl_->tick();
}

double ArmSim::time() const { return static_cast<double>(impl_->tick_count) * impl_->config.control_period_s; }
Eigen::VectorXd ArmSim::q() const { return impl_->jointValues(false); }
Eigen::VectorXd ArmSim::qdot() const { return impl_->jointValues(true); }
const Eigen::VectorXd& ArmSim::requestedJointVelocities() const { return impl_->requested; }
const Eigen::VectorXd& ArmSim::limitedJointVelocities() const { return impl_->limited; }
const Eigen::VectorXd& ArmSim::jointTorques() const { return impl_->torques; }

Eigen::Isometry3d ArmSim::worldPose(const std::string& frame_name) const {
  return impl_->worldPose(impl_->state(), impl_->frame(frame_name));
}

Eigen::Isometry3d ArmSim::worldPoseAt(const Eigen::VectorXd& q_rad, const std::string& frame_name) const {
  if (q_rad.size() != dof()) throw std::invalid_argument(vectorSizeMessage("worldPoseAt", q_rad.size(), dof()));
  const FrameOnBody& frame = impl_->frame(frame_name);
  SimTK::State s = impl_->system.getDefaultState();
  for (std::size_t i = 0; i < impl_->mobods.size(); ++i)
    impl_->mobods[i].setOneQ(s, SimTK::MobilizerQIndex(0), q_rad(static_cast<Eigen::Index>(i)));
  return impl_->worldPose(s, frame);
}

Eigen::Isometry3d ArmSim::cameraPose() const { return worldPose(impl_->config.tip_frame); }

CameraJacobian ArmSim::frameJacobian(const std::string& frame_name) const {
  const FrameOnBody& frame = impl_->frame(frame_name);
  const Eigen::Isometry3d world_T_frame = impl_->worldPose(impl_->state(), frame);
  CameraJacobian J = CameraJacobian::Zero(6, dof());
  if (frame.body < 0) return J;
  const SimTK::State& s = impl_->state();
  const Eigen::Matrix3d frame_R_world = world_T_frame.linear().transpose();
  if (impl_->config.jacobian == ArmJacobian::kJointAxes) {
    // A Pin turns its body about the body's own axis_joint through the body origin (buildSimbody()),
    // so joint j moves the frame's origin p at zⱼ × (p − oⱼ) per rad/s and turns it at zⱼ.
    for (const int j : impl_->ancestors[static_cast<std::size_t>(frame.body)]) {
      const SimTK::Transform& world_X_body = impl_->mobods[static_cast<std::size_t>(j)].getBodyTransform(s);
      const Eigen::Isometry3d world_T_body = toEigen(world_X_body);
      const Eigen::Vector3d axis_world = world_T_body.linear() * impl_->model.bodies[static_cast<std::size_t>(j)].axis_joint;
      J.block<3, 1>(0, j) = frame_R_world * axis_world.cross(world_T_frame.translation() - world_T_body.translation());
      J.block<3, 1>(3, j) = frame_R_world * axis_world;
    }
    return J;
  }
  // Simbody: rows (ω; v) of the frame origin, in Ground, columns by u.
  SimTK::Matrix JF;
  impl_->matter.calcFrameJacobian(s, impl_->mobods[static_cast<std::size_t>(frame.body)].getMobilizedBodyIndex(),
                                  toVec3(frame.body_T_frame.translation()), JF);
  for (int i = 0; i < dof(); ++i) {
    const int u = impl_->u_index[i];
    const Eigen::Vector3d omega_world(JF(0, u), JF(1, u), JF(2, u));
    const Eigen::Vector3d v_world(JF(3, u), JF(4, u), JF(5, u));
    // Ours: (v; ω) in the frame itself.
    J.block<3, 1>(0, i) = frame_R_world * v_world;
    J.block<3, 1>(3, i) = frame_R_world * omega_world;
  }
  return J;
}

CameraJacobian ArmSim::cameraJacobian() const { return frameJacobian(impl_->config.tip_frame); }

}  // namespace ilvs::sim
