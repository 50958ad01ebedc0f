// Panda arm simulation: URDF loading, forward kinematics, camera Jacobian, the 1 kHz joint-velocity
// controller and its limits, and camera-twist IK.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <random>
#include <string>
#include <vector>

#include <Eigen/SVD>
#include <gtest/gtest.h>

#include "arm_model.hpp"
#include "arm_sim.hpp"
#include "camera_ik.hpp"

namespace ilvs::sim {
namespace {

constexpr double kPi = 3.14159265358979323846;

Eigen::VectorXd vec7(double a, double b, double c, double d, double e, double f, double g) {
  Eigen::VectorXd v(7);
  v << a, b, c, d, e, f, g;
  return v;
}

const Eigen::VectorXd kReadyPose = vec7(0, -kPi / 4, 0, -3 * kPi / 4, 0, kPi / 2, kPi / 4);
// Non-trivial: every joint away from 0 and from the ready pose.
const Eigen::VectorXd kOddPose = vec7(0.3, -0.5, 0.2, -2.0, 0.3, 1.8, 0.5);

// log of a rotation: the rotation vector θ·axis.
Eigen::Vector3d rotationLog(const Eigen::Matrix3d& R) {
  const Eigen::AngleAxisd aa(R);
  return aa.angle() * aa.axis();
}

Eigen::Isometry3d cameraMount() {
  Eigen::Isometry3d flange_T_cam = Eigen::Isometry3d::Identity();
  flange_T_cam.translation() = Eigen::Vector3d(0, 0, 0.05);
  flange_T_cam.linear() = Eigen::AngleAxisd(-kPi / 4, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  return flange_T_cam;
}

ArmSim& panda() {
  static ArmSim sim(defaultPandaUrdfPath());
  return sim;
}

ArmSim& pandaWithCoriolis() {
  static ArmSim sim(defaultPandaUrdfPath(), [] {
    ArmSimConfig config;
    config.compensate_coriolis = true;
    return config;
  }());
  return sim;
}

// ---------------------------------------------------------------------------------------------
// Loading

TEST(ArmModel, LoadsThePanda) {
  const ArmModel model = loadArmModelFromFile(defaultPandaUrdfPath());
  EXPECT_EQ(model.robot_name, "panda");
  EXPECT_EQ(model.root_link, "panda_link0");
  ASSERT_EQ(model.dof(), 7);
  for (int i = 0; i < 7; ++i) {
    EXPECT_EQ(model.bodies[i].joint_name, "panda_joint" + std::to_string(i + 1));
    EXPECT_EQ(model.bodies[i].parent_body, i - 1);
  }
  EXPECT_DOUBLE_EQ(model.limits.lower_rad(3), -3.0718);
  EXPECT_DOUBLE_EQ(model.limits.upper_rad(5), 3.7525);
  EXPECT_DOUBLE_EQ(model.limits.velocity_rad_s(6), 2.61);
  EXPECT_DOUBLE_EQ(model.limits.effort_Nm(0), 87);
  EXPECT_TRUE(std::isnan(model.limits.acceleration_rad_s2(0)));  // not a URDF field
  // Link 7 carries the hand (welded through the flange): 0.735522 + 0.73 kg.
  EXPECT_NEAR(model.bodies[6].mass_kg, 1.465522, 1e-12);
  EXPECT_NEAR(model.bodies[0].mass_kg, 4.970684, 1e-12);
  EXPECT_EQ(model.frames.at("camera_optical").body, 6);
  EXPECT_EQ(model.frames.at("panda_link0").body, -1);

  ArmSim& sim = panda();
  EXPECT_DOUBLE_EQ(sim.jointLimits().acceleration_rad_s2(1), 7.5);
  EXPECT_DOUBLE_EQ(sim.jointLimits().acceleration_rad_s2(6), 20);
}

struct BrokenUrdf {
  const char* what;
  std::string xml;
  std::vector<std::string> message_parts;
};

std::string inertial() {
  return R"(<inertial><origin xyz="0 0 0.1"/><mass value="1"/>)"
         R"(<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>)";
}

std::string twoLinkRobot(const std::string& joint_type, const std::string& extra = "") {
  return R"(<robot name="r"><link name="base"/><link name="arm">)" + inertial() +
         R"(</link><joint name="j1" type=")" + joint_type +
         R"("><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>)"
         R"(<limit lower="-1" upper="1" velocity="1" effort="10"/></joint>)" +
         extra + "</robot>";
}

TEST(ArmModel, RejectsMalformedUrdfsNamingTheElement) {
  const std::vector<BrokenUrdf> cases = {
      {"XML error", R"(<robot name="r"><link name="base"></robot>)", {"urdfdom could not parse"}},
      {"not a robot", R"(<model name="r"/>)", {"urdfdom could not parse", "robot"}},
      {"prismatic joint", twoLinkRobot("prismatic"), {"joint 'j1'", "prismatic"}},
      {"continuous joint", twoLinkRobot("continuous"), {"joint 'j1'", "continuous"}},
      {"floating joint", twoLinkRobot("floating"), {"joint 'j1'", "floating"}},
      {"missing inertial",
       R"(<robot name="r"><link name="base"/><link name="arm"/><joint name="j1" type="revolute">)"
       R"(<parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>)"
       R"(<limit lower="-1" upper="1" velocity="1" effort="10"/></joint></robot>)",
       {"link 'arm'", "j1", "<inertial>"}},
      {"zero axis",
       R"(<robot name="r"><link name="base"/><link name="arm">)" + inertial() +
           R"(</link><joint name="j1" type="revolute"><parent link="base"/><child link="arm"/>)"
           R"(<axis xyz="0 0 0"/><limit lower="-1" upper="1" velocity="1" effort="10"/></joint></robot>)",
       {"joint 'j1'", "<axis>"}},
      {"infeasible inertia",
       R"(<robot name="r"><link name="base"/><link name="arm"><inertial><mass value="1"/>)"
       R"(<inertia ixx="0.01" iyy="0.01" izz="0.05" ixy="0" ixz="0" iyz="0"/></inertial></link>)"
       R"(<joint name="j1" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>)"
       R"(<limit lower="-1" upper="1" velocity="1" effort="10"/></joint></robot>)",
       {"link 'arm'", "triangle inequality"}},
      {"unknown child link", twoLinkRobot("revolute", R"(<joint name="j2" type="fixed"><parent link="arm"/>)"
                                                      R"(<child link="ghost"/></joint>)"),
       {"urdfdom could not parse", "ghost"}},
      {"loop", twoLinkRobot("revolute", R"(<joint name="j2" type="fixed"><parent link="arm"/>)"
                                        R"(<child link="base"/></joint>)"),
       {"urdfdom could not parse"}},
      {"bad limits", twoLinkRobot("revolute").replace(twoLinkRobot("revolute").find("upper=\"1\""), 9, "upper=\"-2\""),
       {"joint 'j1'", "lower < upper"}},
  };
  for (const BrokenUrdf& c : cases) {
    SCOPED_TRACE(c.what);
    try {
      loadArmModelFromString(c.xml, "test.urdf");
      ADD_FAILURE() << "accepted";
    } catch (const UrdfError& e) {
      const std::string message = e.what();
      std::cout << "  " << c.what << ": " << message << "\n";
      EXPECT_NE(message.find("test.urdf"), std::string::npos) << message;
      for (const std::string& part : c.message_parts) EXPECT_NE(message.find(part), std::string::npos) << message;
    }
  }
}

TEST(ArmModel, RejectsMissingFileAndUnknownTip) {
  try {
    loadArmModelFromFile("/nonexistent/robot.urdf");
    ADD_FAILURE() << "accepted";
  } catch (const UrdfError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/robot.urdf"), std::string::npos) << e.what();
  }
  ArmSimConfig config;
  config.tip_frame = "no_such_link";
  try {
    ArmSim sim(defaultPandaUrdfPath(), config);
    ADD_FAILURE() << "accepted";
  } catch (const UrdfError& e) {
    EXPECT_NE(std::string(e.what()).find("'no_such_link'"), std::string::npos) << e.what();
  }
}

// A joint about a tilted axis: Simbody's Pin turns about z, the loader rotates its frames.
TEST(ArmModel, RevoluteAboutAnyAxis) {
  const Eigen::Vector3d axis = Eigen::Vector3d(1, 2, 2) / 3;
  const std::string xml = R"(<robot name="r"><link name="base"/><link name="arm">)" + inertial() +
                          R"(</link><link name="tip"/><joint name="j1" type="revolute">)"
                          R"(<origin xyz="0.1 0 0.2" rpy="0.3 0 0"/><parent link="base"/><child link="arm"/>)"
                          R"(<axis xyz="1 2 2"/><limit lower="-2" upper="2" velocity="1" effort="10"/></joint>)"
                          R"(<joint name="j2" type="fixed"><origin xyz="0 0.3 0.1"/><parent link="arm"/>)"
                          R"(<child link="tip"/></joint></robot>)";
  ArmSimConfig config;
  config.tip_frame = "tip";
  config.acceleration_limits_rad_s2 = {{"j1", 10.0}};
  ArmSim sim(loadArmModelFromString(xml), config);
  const double angle = 0.7;
  Eigen::VectorXd q(1);
  q << angle;
  Eigen::Isometry3d base_T_joint = Eigen::Isometry3d::Identity();
  base_T_joint.translation() = Eigen::Vector3d(0.1, 0, 0.2);
  base_T_joint.linear() = Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitX()).toRotationMatrix();
  Eigen::Isometry3d joint_T_arm = Eigen::Isometry3d::Identity();
  joint_T_arm.linear() = Eigen::AngleAxisd(angle, axis).toRotationMatrix();
  Eigen::Isometry3d arm_T_tip = Eigen::Isometry3d::Identity();
  arm_T_tip.translation() = Eigen::Vector3d(0, 0.3, 0.1);
  const Eigen::Isometry3d expected = base_T_joint * joint_T_arm * arm_T_tip;
  const Eigen::Isometry3d got = sim.worldPoseAt(q, "tip");
  EXPECT_LT((got.matrix() - expected.matrix()).norm(), 1e-12);
}

// ---------------------------------------------------------------------------------------------
// Kinematics

TEST(ArmKinematics, FlangeAtReferencePoses) {
  ArmSim& sim = panda();
  const Eigen::Vector3d flange_at_zero = sim.worldPoseAt(Eigen::VectorXd::Zero(7), "panda_link8").translation();
  EXPECT_LT((flange_at_zero - Eigen::Vector3d(0.088, 0, 0.926)).norm(), 1e-4) << flange_at_zero.transpose();

  sim.setJointPositions(kReadyPose);
  const Eigen::Isometry3d world_T_flange = sim.worldPose("panda_link8");
  EXPECT_LT((world_T_flange.translation() - Eigen::Vector3d(0.3069, 0, 0.5903)).norm(), 1e-4)
      << world_T_flange.translation().transpose();

  // The camera is the flange ∘ mount, and at the ready pose it looks straight down.
  const Eigen::Isometry3d world_T_cam = sim.cameraPose();
  EXPECT_LT((world_T_cam.matrix() - (world_T_flange * cameraMount()).matrix()).norm(), 1e-12);
  EXPECT_LT((world_T_cam.linear().col(2) - Eigen::Vector3d(0, 0, -1)).norm(), 1e-12);
  std::printf("world_T_cam at the ready pose:\n");
  for (int r = 0; r < 3; ++r)
    std::printf("  [% .6f % .6f % .6f | % .6f]\n", world_T_cam(r, 0), world_T_cam(r, 1), world_T_cam(r, 2),
                world_T_cam(r, 3));
}

TEST(ArmKinematics, CameraJacobianMatchesFiniteDifferences) {
  ArmSim& sim = panda();
  for (const Eigen::VectorXd& q : {kReadyPose, kOddPose}) {
    sim.setJointPositions(q);
    const CameraJacobian J = sim.cameraJacobian();
    const Eigen::Isometry3d world_T_cam = sim.cameraPose();
    CameraJacobian J_fd(6, 7);
    const double h = 1e-6;
    for (int i = 0; i < 7; ++i) {
      Eigen::VectorXd q_plus = q, q_minus = q;
      q_plus(i) += h;
      q_minus(i) -= h;
      const Eigen::Isometry3d plus = sim.worldPoseAt(q_plus, "camera_optical");
      const Eigen::Isometry3d minus = sim.worldPoseAt(q_minus, "camera_optical");
      // v in the camera frame; ω from the relative rotation, which is already in the camera frame.
      J_fd.block<3, 1>(0, i) = world_T_cam.linear().transpose() * (plus.translation() - minus.translation()) / (2 * h);
      J_fd.block<3, 1>(3, i) = rotationLog(minus.linear().transpose() * plus.linear()) / (2 * h);
    }
    const double relative_error = (J - J_fd).norm() / J.norm();
    EXPECT_LT(relative_error, 1e-5) << "J:\n" << J << "\nJ_fd:\n" << J_fd;
  }
}

// The joint-axes Jacobian (the default) is Simbody's calcFrameJacobian to rounding, for the
// camera and for a frame half-way up the chain (its later joints' columns zero).
TEST(ArmKinematics, TheJointAxesJacobianIsSimbodys) {
  ArmSimConfig simbody_config;
  simbody_config.jacobian = ArmJacobian::kSimbody;
  ArmSim simbody(defaultPandaUrdfPath(), simbody_config);
  ArmSim& sim = panda();
  ASSERT_EQ(sim.config().jacobian, ArmJacobian::kJointAxes);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const JointLimits& limits = sim.jointLimits();
  double worst = 0;
  for (int trial = 0; trial < 50; ++trial) {
    Eigen::VectorXd q(7);
    for (int i = 0; i < 7; ++i) q(i) = limits.lower_rad(i) + unit(rng) * (limits.upper_rad(i) - limits.lower_rad(i));
    sim.setJointPositions(q);
    simbody.setJointPositions(q);
    for (const char* frame : {"camera_optical", "panda_link4"}) {
      const CameraJacobian ours = sim.frameJacobian(frame), theirs = simbody.frameJacobian(frame);
      worst = std::max(worst, (ours - theirs).cwiseAbs().maxCoeff());
      ASSERT_LT((ours - theirs).cwiseAbs().maxCoeff(), 1e-14) << frame << "\n" << ours << "\n" << theirs;
    }
    EXPECT_EQ(sim.frameJacobian("panda_link4").rightCols<3>().cwiseAbs().maxCoeff(), 0.0);
  }
  std::printf("joint-axes Jacobian vs calcFrameJacobian, 50 poses: largest difference %.2e\n", worst);
}

// ---------------------------------------------------------------------------------------------
// Joint control

// The step ArmSim takes itself is Simbody's RungeKutta2Integrator's, to the bit: the same
// commands (changing every tick, so the acceleration limit binds) give the same q, q̇ and τ.
TEST(ArmControl, TheTrapezoidStepIsSimbodysRungeKutta2ToTheBit) {
  ArmSimConfig reference_config, trapezoid_config;
  reference_config.integrator = ArmIntegrator::kSimbodyRungeKutta2;
  trapezoid_config.integrator = ArmIntegrator::kTrapezoid;
  ArmSim reference(defaultPandaUrdfPath(), reference_config);
  ArmSim sim(defaultPandaUrdfPath(), trapezoid_config);
  sim.setJointPositions(kOddPose);
  reference.setJointPositions(kOddPose);
  std::mt19937 rng(5);
  std::normal_distribution<double> command(0.0, 1.0);
  for (int tick = 0; tick < 1500; ++tick) {
    Eigen::VectorXd qd(7);
    for (int i = 0; i < 7; ++i) qd(i) = command(rng);
    sim.commandJointVelocities(qd);
    reference.commandJointVelocities(qd);
    sim.advance(0.001);
    reference.advance(0.001);
    ASSERT_EQ(sim.time(), reference.time());
    for (int i = 0; i < 7; ++i) {
      ASSERT_EQ(sim.q()(i), reference.q()(i)) << "tick " << tick << " joint " << i;
      ASSERT_EQ(sim.qdot()(i), reference.qdot()(i)) << "tick " << tick << " joint " << i;
      ASSERT_EQ(sim.jointTorques()(i), reference.jointTorques()(i)) << "tick " << tick << " joint " << i;
    }
  }
  EXPECT_GT((sim.q() - kOddPose).cwiseAbs().maxCoeff(), 0.05);  // it did move
}

TEST(ArmControl, GravityCompensatedHoldDoesNotDrift) {
  ArmSim& sim = panda();
  sim.setJointPositions(kOddPose);
  sim.commandJointVelocities(Eigen::VectorXd::Zero(7));
  const double t0 = sim.time();
  const auto wall_start = std::chrono::steady_clock::now();
  sim.advance(5.0);
  const double wall_us = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - wall_start).count();
  EXPECT_NEAR(sim.time() - t0, 5.0, 1e-9);
  const double drift = (sim.q() - kOddPose).cwiseAbs().maxCoeff();
  EXPECT_LT(drift, 1e-3);
  std::printf("hold: drift %.3g rad over 5 s; %.1f us per 1 ms control step\n", drift, wall_us / 5000);
  RecordProperty("us_per_step", std::to_string(wall_us / 5000));

  // Stopped after a motion (no position feedback in the loop: q stays where the arm stopped).
  sim.commandJointVelocities(vec7(0.3, -0.3, 0.3, 0.3, -0.3, 0.3, 0.3));
  sim.advance(0.2);
  sim.commandJointVelocities(Eigen::VectorXd::Zero(7));
  sim.advance(0.2);
  EXPECT_LT(sim.qdot().cwiseAbs().maxCoeff(), 1e-6);
  const Eigen::VectorXd q_stopped = sim.q();
  sim.advance(5.0);
  const double drift_after_motion = (sim.q() - q_stopped).cwiseAbs().maxCoeff();
  std::printf("hold after a motion: drift %.3g rad over 5 s\n", drift_after_motion);
  EXPECT_LT(drift_after_motion, 1e-3);
}


// The hold torques are the static gravity torques, computed here independently from the link
// poses and the URDF masses: τ_j = −z_jᵀ Σ_{bodies i moved by j} (c_i − o_j) × m_i·g.
TEST(ArmControl, HoldTorquesAreTheGravityTorques) {
  ArmSim& sim = panda();
  sim.setJointPositions(kOddPose);
  sim.commandJointVelocities(Eigen::VectorXd::Zero(7));
  sim.advance(0.001);
  const ArmModel& model = sim.model();
  const Eigen::Vector3d gravity(0, 0, -9.81);
  Eigen::VectorXd expected = Eigen::VectorXd::Zero(7);
  for (int j = 0; j < 7; ++j) {
    const Eigen::Isometry3d world_T_joint = sim.worldPose(model.bodies[j].link_name);  // z = joint axis
    for (int i = j; i < 7; ++i) {
      const Eigen::Vector3d com_world = sim.worldPose(model.bodies[i].link_name) * model.bodies[i].com_body_m;
      expected(j) -= world_T_joint.linear().col(2).dot(
          (com_world - world_T_joint.translation()).cross(model.bodies[i].mass_kg * gravity));
    }
  }
  EXPECT_LT((sim.jointTorques() - expected).cwiseAbs().maxCoeff(), 1e-9)
      << sim.jointTorques().transpose() << "\n" << expected.transpose();
  EXPECT_GT(expected.cwiseAbs().maxCoeff(), 5.0);  // the pose does load the joints
}

// Runs `seconds` of control ticks, checking the limits on every tick.
struct LimitMonitor {
  double worst_velocity_ratio = 0;      // max |q̇d| / v_max
  double worst_acceleration_ratio = 0;  // max |Δq̇d| / (a_max·T)
  double worst_actual_acceleration_ratio = 0;  // max |Δq̇| / (a_max·T)
  Eigen::VectorXd q_min, q_max;

  void run(ArmSim& sim, double seconds) {
    const JointLimits& limits = sim.jointLimits();
    const double T = sim.config().control_period_s;
    if (q_min.size() == 0) q_min = q_max = sim.q();
    const int ticks = static_cast<int>(std::lround(seconds / T));
    for (int k = 0; k < ticks; ++k) {
      const Eigen::VectorXd command_before = sim.limitedJointVelocities();
      const Eigen::VectorXd qdot_before = sim.qdot();
      sim.advance(T);
      const Eigen::VectorXd& command = sim.limitedJointVelocities();
      worst_velocity_ratio =
          std::max(worst_velocity_ratio, (command.array().abs() / limits.velocity_rad_s.array()).maxCoeff());
      worst_acceleration_ratio = std::max(
          worst_acceleration_ratio,
          ((command - command_before).array().abs() / (limits.acceleration_rad_s2.array() * T)).maxCoeff());
      worst_actual_acceleration_ratio = std::max(
          worst_actual_acceleration_ratio,
          ((sim.qdot() - qdot_before).array().abs() / (limits.acceleration_rad_s2.array() * T)).maxCoeff());
      q_min = q_min.cwiseMin(sim.q());
      q_max = q_max.cwiseMax(sim.q());
    }
  }
};

// A step in the requested q̇ is rate-limited to a_max, then tracked by the velocity loop
// (time constant 1/Kv = 10 ms). Returns the worst |q̇ − q̇d| from 150 to 350 ms after the step.
double stepTrackingError(ArmSim& sim, LimitMonitor& monitor) {
  sim.setJointPositions(kOddPose);
  const Eigen::VectorXd request = vec7(0.4, -0.3, 0.5, 0.3, -0.6, 0.5, 0.8);
  sim.commandJointVelocities(request);
  monitor.run(sim, 0.15);
  double worst_error = 0;
  for (int k = 0; k < 200; ++k) {
    monitor.run(sim, 0.001);
    worst_error = std::max(worst_error, (sim.qdot() - request).cwiseAbs().maxCoeff());
  }
  std::printf("step (%s): worst |q̇ − q̇d| %.2e rad/s from 150 to 350 ms; worst Δq̇d/(a_max·T) %.3f, "
              "Δq̇/(a_max·T) %.3f\n",
              sim.config().compensate_coriolis ? "with Coriolis" : "default", worst_error,
              monitor.worst_acceleration_ratio, monitor.worst_actual_acceleration_ratio);
  EXPECT_LE(monitor.worst_acceleration_ratio, 1 + 1e-9);
  EXPECT_LE(monitor.worst_actual_acceleration_ratio, 1.1);  // the lagging loop adds little on top
  EXPECT_LE(monitor.worst_velocity_ratio, 1 + 1e-12);
  return worst_error;
}

// The default law τ = g + M·Kv·(q̇d − q̇) leaves the Coriolis torques c(q, q̇) to the loop:
// a steady error ≈ (Kv·M)⁻¹·c, here < 2 % of the command (0.8 rad/s).
TEST(ArmControl, TracksAVelocityStepWithinLimits) {
  LimitMonitor monitor;
  EXPECT_LT(stepTrackingError(panda(), monitor), 0.016);
}

// With c(q, q̇) compensated the loop is first order: e(t) = e₀·exp(−Kv·t) after the ramp, plus
// what the torque held over a tick misses while q moves (< 1e-3 rad/s here).
TEST(ArmControl, TracksAVelocityStepWithCoriolisCompensation) {
  LimitMonitor monitor;
  EXPECT_LT(stepTrackingError(pandaWithCoriolis(), monitor), 1e-3);
}

// A ramp q̇d = α·t below the acceleration limit lags by α/Kv − α·T once settled: first-order loop,
// sampled (the command for tick k, α·k·T, is already the value due at the tick's end).
double rampTrackingError(ArmSim& sim) {
  sim.setJointPositions(kOddPose);
  const double alpha = 2.0;  // rad/s² on joints 2 and 4 (limits 7.5 and 12.5)
  double worst_error = 0;
  for (int k = 1; k <= 300; ++k) {
    const double t = k * 1e-3;
    sim.commandJointVelocities(vec7(0, alpha * t, 0, alpha * t, 0, 0, 0));
    sim.advance(1e-3);
    if (t >= 0.1) {
      const double lag = alpha / sim.config().velocity_gain_per_s - alpha * 1e-3;
      worst_error = std::max(worst_error, std::abs(sim.qdot()(1) - (alpha * t - lag)));
      worst_error = std::max(worst_error, std::abs(sim.qdot()(3) - (alpha * t - lag)));
    }
  }
  std::printf("ramp (%s): worst error vs α·t − (α/Kv − α·T) from 100 to 300 ms: %.2e rad/s\n",
              sim.config().compensate_coriolis ? "with Coriolis" : "default", worst_error);
  return worst_error;
}

TEST(ArmControl, TracksAVelocityRamp) {
  EXPECT_LT(rampTrackingError(panda()), 0.01);
  EXPECT_LT(rampTrackingError(pandaWithCoriolis()), 1e-3);
}

TEST(ArmControl, VelocityLimitHolds) {
  ArmSim& sim = panda();
  Eigen::VectorXd q0 = kOddPose;
  q0(0) = -2.5;  // room for a fast sweep of joint 1
  sim.setJointPositions(q0);
  sim.commandJointVelocities(vec7(10, 0, 0, 0, 0, 0, 0));
  LimitMonitor monitor;
  monitor.run(sim, 1.0);
  EXPECT_NEAR(sim.limitedJointVelocities()(0), 2.175, 1e-12);
  EXPECT_LT(std::abs(sim.qdot()(0) - 2.175), 0.02);  // 1 %: joint 1's centrifugal load on the others
  EXPECT_LE(monitor.worst_velocity_ratio, 1 + 1e-12);
  EXPECT_LE(monitor.worst_acceleration_ratio, 1 + 1e-9);
}

// Driving into a position limit: the command brakes in time and stops at the limit less the
// margin; the joint never crosses the hard limit; backing out is allowed.
TEST(ArmControl, PositionLimitsStopTheCommand) {
  ArmSim& sim = panda();
  const JointLimits& limits = sim.jointLimits();
  const double margin = sim.config().position_limit_margin_rad;
  Eigen::VectorXd q0 = kOddPose;
  q0(3) = -0.6;  // joint 4, upper limit −0.0698
  q0(6) = 2.0;   // joint 7, upper limit 2.8973
  sim.setJointPositions(q0);
  sim.commandJointVelocities(vec7(0, 0, 0, 2.0, 0, 0, 2.5));
  LimitMonitor monitor;
  monitor.run(sim, 2.0);
  for (int j : {3, 6}) {
    SCOPED_TRACE(limits.joint_names[j]);
    EXPECT_LT(monitor.q_max(j), limits.upper_rad(j));
    EXPECT_NEAR(sim.q()(j), limits.upper_rad(j) - margin, 3e-3);
    EXPECT_NEAR(sim.qdot()(j), 0, 1e-3);
    EXPECT_LE(sim.limitedJointVelocities()(j), 1e-6);
  }
  std::printf("limit: joint 4 max %.5f (upper %.4f), joint 7 max %.5f (upper %.4f)\n", monitor.q_max(3),
              limits.upper_rad(3), monitor.q_max(6), limits.upper_rad(6));
  EXPECT_LE(monitor.worst_acceleration_ratio, 1 + 1e-9);
  EXPECT_LE(monitor.worst_velocity_ratio, 1 + 1e-12);

  sim.commandJointVelocities(vec7(0, 0, 0, -0.5, 0, 0, -0.5));
  const Eigen::VectorXd q_at_limit = sim.q();
  sim.advance(0.3);
  EXPECT_LT(sim.q()(3), q_at_limit(3) - 0.05);
  EXPECT_LT(sim.q()(6), q_at_limit(6) - 0.05);
}

TEST(ArmControl, RejectsBadInput) {
  ArmSim& sim = panda();
  EXPECT_THROW(sim.setJointPositions(Eigen::VectorXd::Zero(7)), std::invalid_argument);  // q4 = 0 above its limit
  EXPECT_THROW(sim.setJointPositions(Eigen::VectorXd::Zero(6)), std::invalid_argument);
  EXPECT_THROW(sim.commandJointVelocities(Eigen::VectorXd::Zero(3)), std::invalid_argument);
  EXPECT_THROW(sim.advance(-1), std::invalid_argument);
  EXPECT_THROW(sim.worldPose("nowhere"), std::invalid_argument);
}

// ---------------------------------------------------------------------------------------------
// Camera-twist IK

Twist6d someTwist() {
  Twist6d twist;
  twist << 0.05, -0.02, 0.03, 0.1, -0.2, 0.05;
  return twist;
}

TEST(CameraIk, ProducesTheRequestedTwist) {
  ArmSim& sim = panda();
  for (const Eigen::VectorXd& q : {kReadyPose, kOddPose}) {
    sim.setJointPositions(q);
    const CameraJacobian J = sim.cameraJacobian();
    const Twist6d twist = someTwist();
    const Eigen::VectorXd qdot = cameraTwistToJointVelocities(J, twist, q, sim.jointLimits());
    const Eigen::VectorXd sigma = Eigen::JacobiSVD<Eigen::MatrixXd>(J).singularValues();
    std::printf("singular values of J_cam: %s\n", [&] {
      std::string out;
      for (int i = 0; i < sigma.size(); ++i) out += std::to_string(sigma(i)) + " ";
      return out;
    }().c_str());
    EXPECT_GT(sigma(5), CameraIkOptions{}.singular_threshold);  // away from singularities: no extra damping
    EXPECT_LT((J * qdot - twist).norm() / twist.norm(), 1e-3);  // μ₀ = 1e-3 damps a little
    CameraIkOptions exact;
    exact.damping = 0;
    exact.null_space_gain = 0;
    const Eigen::VectorXd qdot_exact = cameraTwistToJointVelocities(J, twist, q, sim.jointLimits(), exact);
    EXPECT_LT((J * qdot_exact - twist).norm() / twist.norm(), 1e-9);
  }
}

// The normal equations (the default) give the SVD's q̇ to rounding: on random Jacobians, on the
// arm's own at random poses, on Jacobians whose σ_min crosses the singular threshold (the extra
// damping fading in) and on singular ones (σ_min ≤ pinv_tolerance: the SVD itself, to the bit).
TEST(CameraIk, TheNormalEquationsGiveTheSvdsJointVelocities) {
  ArmSim& sim = panda();
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> coefficient(-1, 1), unit(0, 1);
  CameraIkOptions svd;
  svd.solver = CameraIkOptions::Solver::kSvd;
  const JointLimits& limits = sim.jointLimits();
  double worst = 0;
  int singular = 0;
  for (int i = 0; i < 4000; ++i) {
    CameraJacobian J(6, 7);
    Eigen::VectorXd q(7);
    for (int j = 0; j < 7; ++j) q(j) = limits.lower_rad(j) + unit(rng) * (limits.upper_rad(j) - limits.lower_rad(j));
    if (i % 4 == 0) {
      sim.setJointPositions(q);
      J = sim.cameraJacobian();
    } else {
      J = CameraJacobian::NullaryExpr(6, 7, [&] { return coefficient(rng); });
    }
    if (i % 4 == 2) {  // σ_min moved to anywhere in [0, 2ε]: around the singular threshold, and to 0
      Eigen::JacobiSVD<Eigen::MatrixXd> d(J, Eigen::ComputeFullU | Eigen::ComputeFullV);
      Eigen::VectorXd sigma = d.singularValues();
      sigma(5) = (i % 8 == 2) ? 0.0 : 2 * svd.singular_threshold * unit(rng);
      J = d.matrixU() * sigma.asDiagonal() * d.matrixV().leftCols(6).transpose();
    }
    const Twist6d twist = Twist6d::NullaryExpr([&] { return coefficient(rng); });
    const Eigen::VectorXd ours = cameraTwistToJointVelocities(J, twist, q, limits);
    const Eigen::VectorXd reference = cameraTwistToJointVelocities(J, twist, q, limits, svd);
    const double relative = (ours - reference).norm() / reference.norm();
    worst = std::max(worst, relative);
    ASSERT_LT(relative, 1e-9) << "case " << i << "\nours " << ours.transpose() << "\nsvd  " << reference.transpose();
    if (Eigen::JacobiSVD<Eigen::MatrixXd>(J).singularValues()(5) <= svd.pinv_tolerance) {
      ++singular;
      for (int j = 0; j < 7; ++j) ASSERT_EQ(ours(j), reference(j)) << "singular case " << i;
    }
  }
  EXPECT_GT(singular, 100);
  std::printf("normal equations vs SVD over 4000 Jacobians (%d singular): largest relative difference %.2e\n",
              singular, worst);
}

TEST(CameraIk, NullSpaceMotionLeavesTheTwistAlone) {
  ArmSim& sim = panda();
  sim.setJointPositions(kOddPose);
  const CameraJacobian J = sim.cameraJacobian();
  CameraIkOptions without, with;
  without.null_space_gain = 0;
  with.null_space_gain = 2.0;
  const Eigen::VectorXd qdot_without = cameraTwistToJointVelocities(J, someTwist(), kOddPose, sim.jointLimits(), without);
  const Eigen::VectorXd qdot_with = cameraTwistToJointVelocities(J, someTwist(), kOddPose, sim.jointLimits(), with);
  EXPECT_GT((qdot_with - qdot_without).norm(), 1e-2);  // the secondary task does something
  EXPECT_LT((J * (qdot_with - qdot_without)).norm(), 1e-10);
}

TEST(CameraIk, NullSpaceMovesAwayFromAJointLimit) {
  ArmSim& sim = panda();
  const JointLimits& limits = sim.jointLimits();
  Eigen::VectorXd q = kReadyPose;
  q(0) = 2.75;  // joint 1 near its upper limit 2.8973
  sim.setJointPositions(q);
  const CameraJacobian J = sim.cameraJacobian();
  const Eigen::VectorXd qdot = cameraTwistToJointVelocities(J, Twist6d::Zero(), q, limits);
  EXPECT_LT(qdot(0), -1e-3);                                      // away from the limit
  EXPECT_LT(jointLimitCostGradient(q, limits).dot(qdot), 0.0);     // H descends
  EXPECT_LT((J * qdot).norm(), 1e-10);                            // the camera stays put

  // Closed loop: 1 s of self-motion moves joint 1 away while the camera barely moves.
  const Eigen::Isometry3d world_T_cam_start = sim.cameraPose();
  const double cost_start = jointLimitCost(sim.q(), limits);
  for (int k = 0; k < 1000; ++k) {
    sim.commandJointVelocities(
        cameraTwistToJointVelocities(sim.cameraJacobian(), Twist6d::Zero(), sim.q(), limits));
    sim.advance(1e-3);
  }
  EXPECT_LT(sim.q()(0), q(0) - 0.05);
  EXPECT_LT(jointLimitCost(sim.q(), limits), cost_start);
  const Eigen::Isometry3d world_T_cam_end = sim.cameraPose();
  EXPECT_LT((world_T_cam_end.translation() - world_T_cam_start.translation()).norm(), 1e-3);
  EXPECT_LT(rotationLog(world_T_cam_start.linear().transpose() * world_T_cam_end.linear()).norm(), 1e-2);
}

// The IK driving the simulated arm: the camera moves with the requested twist.
TEST(CameraIk, ClosedLoopCameraTwist) {
  ArmSim& sim = panda();
  sim.setJointPositions(kReadyPose);
  const Twist6d twist = someTwist();
  double worst_relative_error = 0;
  for (int k = 0; k < 400; ++k) {
    sim.commandJointVelocities(
        cameraTwistToJointVelocities(sim.cameraJacobian(), twist, sim.q(), sim.jointLimits()));
    sim.advance(1e-3);
    if (k >= 200) {
      const Twist6d measured = sim.cameraJacobian() * sim.qdot();
      worst_relative_error = std::max(worst_relative_error, (measured - twist).norm() / twist.norm());
    }
  }
  std::printf("closed loop: worst camera twist error %.2e (relative) from 200 to 400 ms\n", worst_relative_error);
  EXPECT_LT(worst_relative_error, 1e-2);
}

// Near a singularity the adaptive damping keeps q̇ bounded where the pseudo-inverse explodes.
TEST(CameraIk, DampingBoundsTheSolutionNearSingularities) {
  ArmSim& sim = panda();
  sim.setJointPositions(kReadyPose);
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(sim.cameraJacobian(), Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::VectorXd sigma = svd.singularValues();
  sigma(5) = 1e-7;  // nearly singular
  const CameraJacobian J_singular = svd.matrixU() * sigma.asDiagonal() * svd.matrixV().leftCols(6).transpose();
  const Twist6d twist = 0.01 * svd.matrixU().col(5);  // along the direction being lost
  CameraIkOptions damped;
  damped.null_space_gain = 0;
  damped.scale_to_velocity_limits = false;
  CameraIkOptions undamped = damped;
  undamped.damping = 0;
  undamped.singular_damping = 0;
  const Eigen::VectorXd qdot_damped =
      cameraTwistToJointVelocities(J_singular, twist, kReadyPose, sim.jointLimits(), damped);
  const Eigen::VectorXd qdot_undamped =
      cameraTwistToJointVelocities(J_singular, twist, kReadyPose, sim.jointLimits(), undamped);
  EXPECT_NEAR(qdot_undamped.norm(), 0.01 / 1e-7, 1);  // |v|/σ: 1e5 rad/s
  // σ/(σ² + μ²)·|v| with μ² ≈ μ₀² + μ_s² = 1e-6 + 2.5e-3: ≈ 4e-7 rad/s.
  EXPECT_NEAR(qdot_damped.norm(), 1e-7 / (1e-6 + 2.5e-3) * 0.01, 1e-8);
}

}  // namespace
}  // namespace ilvs::sim
