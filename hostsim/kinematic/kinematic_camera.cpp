#include "kinematic_camera.hpp"

#include <algorithm>
#include <cmath>

namespace ilvs::sim {

KinematicCameraSim::KinematicCameraSim(const KinematicCameraConfig& config) : config_(config) {}

Eigen::Matrix3d KinematicCameraSim::lookingDown() {
  Eigen::Matrix3d r;  // columns: camera x, y, z in world
  r << 1, 0, 0,  //
      0, -1, 0,  //
      0, 0, -1;
  return r;
}

void KinematicCameraSim::reset(const Vec3& world_p_cam, const Eigen::Matrix3d& world_R_cam) {
  t_s_ = 0;
  world_p_cam_ = world_p_cam;
  world_R_cam_ = world_R_cam;
}

void KinematicCameraSim::advance(const Twist6d& twist_cam, double dt_s) {
  world_p_cam_ += world_R_cam_ * twist_cam.head<3>() * dt_s;
  const Vec3 omega = twist_cam.tail<3>();
  const double angle = omega.norm() * dt_s;
  if (angle > 0) world_R_cam_ = world_R_cam_ * Eigen::AngleAxisd(angle, omega.normalized()).toRotationMatrix();
  t_s_ += dt_s;
}

Vec3 KinematicCameraSim::tagCentre() const { return config_.conveyor.tagCentreAt(t_s_); }

Vec3 KinematicCameraSim::tagVelocity() const { return config_.conveyor.tagVelocityAt(t_s_); }

bool KinematicCameraSim::project(Features8d& s_px, const Vec3& tag_shift) const {
  const double a = config_.tag_size_m / 2;
  // Bottom-left, bottom-right, top-right, top-left as seen by the nominal downward camera.
  const Vec3 offsets[4] = {{-a, -a, 0}, {a, -a, 0}, {a, a, 0}, {-a, a, 0}};
  const auto& cam = config_.camera;
  bool inside = true;
  for (int i = 0; i < 4; ++i) {
    const Vec3 p_cam = world_R_cam_.transpose() * (tagCentre() + tag_shift + offsets[i] - world_p_cam_);
    if (p_cam.z() <= 1e-6) return false;
    s_px(2 * i) = cam.cx_px + cam.fx_px * p_cam.x() / p_cam.z();
    s_px(2 * i + 1) = cam.cy_px + cam.fy_px * p_cam.y() / p_cam.z();
    inside = inside && s_px(2 * i) >= 0 && s_px(2 * i) < cam.width_px && s_px(2 * i + 1) >= 0 &&
             s_px(2 * i + 1) < cam.height_px;
  }
  return inside;
}

Features8d KinematicCameraSim::featureRateFromTarget() const {
  const double h = 1e-4;  // [s]
  Features8d ahead, behind;
  project(ahead, tagVelocity() * h);
  project(behind, -tagVelocity() * h);
  return (ahead - behind) / (2 * h);
}

}  // namespace ilvs::sim
