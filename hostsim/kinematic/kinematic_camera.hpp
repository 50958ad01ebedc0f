// A free-flying pinhole camera above an AprilTag on a conveyor: the kinematic plant used by the
// firmware's closed-loop tests and by the built-in demo scenario. (The Simbody arm simulation
// replaces it for the paper's experiments.)
//
// Frames: world z up, the belt moves along world +x. The camera frame is x right, y down,
// z along the optical axis; at the nominal pose it looks straight down with camera x = world x.
// The camera integrates the commanded twist (v, ω) exactly as given, in the camera frame.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "conveyor.hpp"
#include "ilvs/types.hpp"

namespace ilvs::sim {

using Vec3 = Eigen::Vector3d;
using Twist6d = Eigen::Matrix<double, 6, 1>;
using Features8d = Eigen::Matrix<double, 8, 1>;

struct KinematicCameraConfig {
  CameraIntrinsicsT<double> camera{};
  double tag_size_m = 0.03;
  ConveyorProfile conveyor{};
};

class KinematicCameraSim {
 public:
  explicit KinematicCameraSim(const KinematicCameraConfig& config);

  // Camera pose in the world: position of the optical centre and world_R_cam.
  void reset(const Vec3& world_p_cam, const Eigen::Matrix3d& world_R_cam);
  // Nominal pose: looking straight down at the tag centre from height `height_m`, offset in world.
  static Eigen::Matrix3d lookingDown();

  // Moves the camera by the twist (camera frame) held for dt and advances the belt.
  void advance(const Twist6d& twist_cam, double dt_s);

  double time() const { return t_s_; }
  Vec3 tagCentre() const;  // world
  Vec3 tagVelocity() const;
  const Vec3& cameraPosition() const { return world_p_cam_; }
  const Eigen::Matrix3d& cameraRotation() const { return world_R_cam_; }

  // Pixel coordinates of the 4 corners (libapriltag order), with the tag displaced by
  // `tag_shift` [m, world]. False if any corner is behind the camera or outside the image.
  bool project(Features8d& s_px, const Vec3& tag_shift = Vec3::Zero()) const;

  // ∂s/∂t caused by the tag's motion alone, the camera held still [px/s] (what the oracle of
  // paper eq. 3 knows and a real controller does not).
  Features8d featureRateFromTarget() const;

 private:
  KinematicCameraConfig config_;
  double t_s_ = 0;
  Vec3 world_p_cam_ = Vec3::Zero();
  Eigen::Matrix3d world_R_cam_ = Eigen::Matrix3d::Identity();
};

}  // namespace ilvs::sim
