// A serial arm read from a URDF and reduced to what the Simbody simulation needs: one rigid body
// per revolute joint (its child link with the mass of all links welded to it by fixed joints),
// the joint frames and limits, and where every URDF link frame sits on those bodies.
//
// Supported: revolute joints about any non-zero axis, fixed joints, a tree rooted at the URDF
// root link (the root and everything fixed to it is welded to the world at the identity).
// Rejected with UrdfError naming the element: unreadable file, XML or urdfdom errors,
// prismatic/continuous/floating/planar joints, a revolute child without <inertial>, infeasible
// inertias, bad limits, loops.
#pragma once

#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace ilvs::sim {

class UrdfError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Per-joint limits, in joint order (the order of ArmModel::bodies).
struct JointLimits {
  std::vector<std::string> joint_names;
  Eigen::VectorXd lower_rad;
  Eigen::VectorXd upper_rad;
  Eigen::VectorXd velocity_rad_s;
  Eigen::VectorXd acceleration_rad_s2;  // not a URDF field: filled from a table (see ArmSimConfig)
  Eigen::VectorXd effort_Nm;

  int size() const { return static_cast<int>(joint_names.size()); }
};

// One moving body: the child link of a revolute joint plus the links fixed to it.
// The body frame is that child link's frame.
struct ArmBody {
  std::string joint_name;
  std::string link_name;
  int parent_body = -1;                   // index into ArmModel::bodies; -1 = world (ground)
  Eigen::Isometry3d parent_T_joint;       // joint frame (= child link frame at q = 0) in the parent body
  Eigen::Vector3d axis_joint{0, 0, 1};    // unit rotation axis, in the joint frame
  double mass_kg = 0;
  Eigen::Vector3d com_body_m = Eigen::Vector3d::Zero();
  Eigen::Matrix3d inertia_about_origin_body_kgm2 = Eigen::Matrix3d::Zero();  // about the body origin
};

// Where a URDF link frame is: on which body, and its pose in that body's frame.
struct FrameOnBody {
  int body = -1;  // -1 = world
  Eigen::Isometry3d body_T_frame = Eigen::Isometry3d::Identity();
};

struct ArmModel {
  std::string robot_name;
  std::string root_link;
  std::vector<ArmBody> bodies;                // parents before children; joint i moves bodies[i]
  std::map<std::string, FrameOnBody> frames;  // every URDF link, by name
  JointLimits limits;                         // acceleration_rad_s2 left NaN by the loader

  int dof() const { return static_cast<int>(bodies.size()); }
};

ArmModel loadArmModelFromFile(const std::string& urdf_path);
// `source_name` only labels error messages.
ArmModel loadArmModelFromString(const std::string& urdf_xml, const std::string& source_name = "<string>");

// Franka Panda joint acceleration limits [rad/s²] by joint name (Franka control-parameter docs);
// URDF has no field for them.
const std::map<std::string, double>& pandaJointAccelerationLimits();

// hostsim/models/panda.urdf in the source tree this library was built from.
std::string defaultPandaUrdfPath();

}  // namespace ilvs::sim
