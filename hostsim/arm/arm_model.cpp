#include "arm_model.hpp"

#include <cmath>
#include <fstream>
#include <limits>
#include <mutex>
#include <set>
#include <sstream>

#include <Eigen/Eigenvalues>
#include <console_bridge/console.h>
#include <urdf_parser/urdf_parser.h>

namespace ilvs::sim {
namespace {

// urdfdom reports why it failed only through console_bridge; collect those messages so the
// exception can carry them. console_bridge's handler is global, hence the lock.
class CapturingLogHandler : public console_bridge::OutputHandler {
 public:
  void log(const std::string& text, console_bridge::LogLevel level, const char*, int) override {
    if (level >= console_bridge::CONSOLE_BRIDGE_LOG_WARN) {
      messages_ += messages_.empty() ? "" : "; ";
      messages_ += text;
    }
  }
  const std::string& messages() const { return messages_; }

 private:
  std::string messages_;
};

urdf::ModelInterfaceSharedPtr parseWithMessages(const std::string& xml, std::string& messages) {
  static std::mutex console_mutex;
  std::lock_guard<std::mutex> lock(console_mutex);
  CapturingLogHandler handler;
  console_bridge::useOutputHandler(&handler);
  urdf::ModelInterfaceSharedPtr model;
  try {
    model = urdf::parseURDF(xml);
  } catch (...) {
    console_bridge::restorePreviousOutputHandler();
    throw;
  }
  console_bridge::restorePreviousOutputHandler();
  messages = handler.messages();
  return model;
}

Eigen::Isometry3d toIsometry(const urdf::Pose& pose) {
  Eigen::Isometry3d parent_T_child = Eigen::Isometry3d::Identity();
  parent_T_child.translation() = Eigen::Vector3d(pose.position.x, pose.position.y, pose.position.z);
  parent_T_child.linear() =
      Eigen::Quaterniond(pose.rotation.w, pose.rotation.x, pose.rotation.y, pose.rotation.z).normalized()
          .toRotationMatrix();
  return parent_T_child;
}

const char* jointTypeName(int type) {
  switch (type) {
    case urdf::Joint::REVOLUTE: return "revolute";
    case urdf::Joint::CONTINUOUS: return "continuous";
    case urdf::Joint::PRISMATIC: return "prismatic";
    case urdf::Joint::FLOATING: return "floating";
    case urdf::Joint::PLANAR: return "planar";
    case urdf::Joint::FIXED: return "fixed";
    default: return "unknown";
  }
}

// Inertia about the CoM must be symmetric positive semi-definite with principal moments obeying
// the triangle inequality (I1 <= I2 + I3), or Simbody rejects it / the dynamics are unphysical.
void checkInertia(const std::string& where, const urdf::Inertial& inertial) {
  if (!(inertial.mass >= 0) || !std::isfinite(inertial.mass))
    throw UrdfError(where + ": <mass> must be finite and >= 0, got " + std::to_string(inertial.mass));
  Eigen::Matrix3d inertia_com;
  inertia_com << inertial.ixx, inertial.ixy, inertial.ixz,  //
      inertial.ixy, inertial.iyy, inertial.iyz,             //
      inertial.ixz, inertial.iyz, inertial.izz;
  if (!inertia_com.allFinite()) throw UrdfError(where + ": <inertia> has non-finite entries");
  const Eigen::Vector3d moments = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(inertia_com).eigenvalues();
  const double tol = 1e-9 * std::max(1e-12, moments.cwiseAbs().maxCoeff());
  if (moments.minCoeff() < -tol)
    throw UrdfError(where + ": <inertia> is not positive semi-definite");
  if (moments(2) > moments(0) + moments(1) + tol)
    throw UrdfError(where + ": <inertia> violates the triangle inequality (principal moments " +
                    std::to_string(moments(0)) + ", " + std::to_string(moments(1)) + ", " +
                    std::to_string(moments(2)) + ")");
}

class ModelBuilder {
 public:
  ModelBuilder(const urdf::ModelInterface& urdf, std::string source) : urdf_(urdf), source_(std::move(source)) {}

  ArmModel build() {
    ArmModel model;
    model.robot_name = urdf_.getName();
    const urdf::LinkConstSharedPtr root = urdf_.getRoot();
    if (!root) throw UrdfError(source_ + ": no root link");
    model.root_link = root->name;
    visitLink(model, *root, /*body=*/-1, Eigen::Isometry3d::Identity());
    for (std::size_t i = 0; i < model.bodies.size(); ++i) finishMass(model.bodies[i], sums_[i]);
    return model;
  }

 private:
  // Accumulated mass of a body in its own frame: Σm, Σm·c, Σ inertia about the body origin.
  struct MassSum {
    double mass = 0;
    Eigen::Vector3d first_moment = Eigen::Vector3d::Zero();
    Eigen::Matrix3d inertia_about_origin = Eigen::Matrix3d::Zero();
  };

  void visitLink(ArmModel& model, const urdf::Link& link, int body, const Eigen::Isometry3d& body_T_link) {
    if (!visited_.insert(link.name).second)
      throw UrdfError(source_ + ": kinematic loop: link '" + link.name + "' is reached twice");
    model.frames[link.name] = FrameOnBody{body, body_T_link};
    if (body >= 0) addInertial(link, body, body_T_link);

    for (const urdf::JointSharedPtr& joint : link.child_joints) {
      const std::string where = source_ + ": joint '" + joint->name + "'";
      urdf::LinkConstSharedPtr child = urdf_.getLink(joint->child_link_name);
      if (!child) throw UrdfError(where + ": child link '" + joint->child_link_name + "' not found");
      const Eigen::Isometry3d parent_T_joint = toIsometry(joint->parent_to_joint_origin_transform);

      if (joint->type == urdf::Joint::FIXED) {
        visitLink(model, *child, body, body_T_link * parent_T_joint);
      } else if (joint->type == urdf::Joint::REVOLUTE) {
        if (!child->inertial)
          throw UrdfError(source_ + ": link '" + child->name + "' (moved by revolute joint '" + joint->name +
                          "') has no <inertial>");
        model.bodies.push_back(makeRevoluteBody(model, *joint, *child, body, body_T_link * parent_T_joint));
        sums_.emplace_back();
        visitLink(model, *child, model.dof() - 1, Eigen::Isometry3d::Identity());
      } else {
        throw UrdfError(where + " has type '" + jointTypeName(joint->type) +
                        "'; the arm loader supports only revolute and fixed joints");
      }
    }
  }

  ArmBody makeRevoluteBody(ArmModel& model, const urdf::Joint& joint, const urdf::Link& child, int parent_body,
                           const Eigen::Isometry3d& parent_T_joint) {
    const std::string where = source_ + ": joint '" + joint.name + "'";
    ArmBody body;
    body.joint_name = joint.name;
    body.link_name = child.name;
    body.parent_body = parent_body;
    body.parent_T_joint = parent_T_joint;
    const Eigen::Vector3d axis(joint.axis.x, joint.axis.y, joint.axis.z);
    if (!(axis.norm() > 1e-9)) throw UrdfError(where + ": <axis> is zero");
    body.axis_joint = axis.normalized();

    if (!joint.limits) throw UrdfError(where + ": revolute joint without <limit>");
    const urdf::JointLimits& limit = *joint.limits;
    if (!(limit.lower < limit.upper))
      throw UrdfError(where + ": <limit> needs lower < upper, got lower " + std::to_string(limit.lower) +
                      ", upper " + std::to_string(limit.upper));
    if (!(limit.velocity > 0)) throw UrdfError(where + ": <limit> velocity must be > 0");
    if (!(limit.effort > 0)) throw UrdfError(where + ": <limit> effort must be > 0");

    JointLimits& limits = model.limits;
    const int n = limits.size() + 1;
    limits.joint_names.push_back(joint.name);
    auto append = [n](Eigen::VectorXd& v, double value) {
      v.conservativeResize(n);
      v(n - 1) = value;
    };
    append(limits.lower_rad, limit.lower);
    append(limits.upper_rad, limit.upper);
    append(limits.velocity_rad_s, limit.velocity);
    append(limits.acceleration_rad_s2, std::numeric_limits<double>::quiet_NaN());
    append(limits.effort_Nm, limit.effort);
    return body;
  }

  void addInertial(const urdf::Link& link, int body, const Eigen::Isometry3d& body_T_link) {
    if (!link.inertial) return;  // a massless frame welded to a body
    const urdf::Inertial& inertial = *link.inertial;
    checkInertia(source_ + ": link '" + link.name + "'", inertial);
    Eigen::Matrix3d inertia_com_inertial;
    inertia_com_inertial << inertial.ixx, inertial.ixy, inertial.ixz,  //
        inertial.ixy, inertial.iyy, inertial.iyz,                      //
        inertial.ixz, inertial.iyz, inertial.izz;
    const Eigen::Isometry3d body_T_inertial = body_T_link * toIsometry(inertial.origin);
    const Eigen::Matrix3d& R = body_T_inertial.linear();
    const Eigen::Vector3d c = body_T_inertial.translation();
    const double m = inertial.mass;
    // Parallel axis theorem: I_o = R·I_c·Rᵀ + m·(|c|²·E − c·cᵀ).
    MassSum& sum = sums_[body];
    sum.mass += m;
    sum.first_moment += m * c;
    sum.inertia_about_origin += R * inertia_com_inertial * R.transpose() +
                                m * (c.squaredNorm() * Eigen::Matrix3d::Identity() - c * c.transpose());
  }

  void finishMass(ArmBody& body, const MassSum& sum) const {
    if (!(sum.mass > 0))
      throw UrdfError(source_ + ": body of joint '" + body.joint_name + "' (link '" + body.link_name +
                      "' and the links fixed to it) has no mass");
    body.mass_kg = sum.mass;
    body.com_body_m = sum.first_moment / sum.mass;
    body.inertia_about_origin_body_kgm2 = 0.5 * (sum.inertia_about_origin + sum.inertia_about_origin.transpose());
  }

  const urdf::ModelInterface& urdf_;
  std::string source_;
  std::set<std::string> visited_;
  std::vector<MassSum> sums_;  // parallel to ArmModel::bodies
};

}  // namespace

ArmModel loadArmModelFromString(const std::string& urdf_xml, const std::string& source_name) {
  std::string messages;
  const urdf::ModelInterfaceSharedPtr urdf = parseWithMessages(urdf_xml, messages);
  if (!urdf)
    throw UrdfError(source_name + ": urdfdom could not parse the URDF" +
                    (messages.empty() ? std::string() : ": " + messages));
  return ModelBuilder(*urdf, source_name).build();
}

ArmModel loadArmModelFromFile(const std::string& urdf_path) {
  std::ifstream file(urdf_path);
  if (!file) throw UrdfError("cannot open URDF file '" + urdf_path + "'");
  std::ostringstream text;
  text << file.rdbuf();
  return loadArmModelFromString(text.str(), urdf_path);
}

const std::map<std::string, double>& pandaJointAccelerationLimits() {
  static const std::map<std::string, double> limits_rad_s2 = {
      {"panda_joint1", 15.0}, {"panda_joint2", 7.5},  {"panda_joint3", 10.0}, {"panda_joint4", 12.5},
      {"panda_joint5", 15.0}, {"panda_joint6", 20.0}, {"panda_joint7", 20.0},
  };
  return limits_rad_s2;
}

std::string defaultPandaUrdfPath() { return ILVS_SIM_PANDA_URDF_PATH; }

}  // namespace ilvs::sim
