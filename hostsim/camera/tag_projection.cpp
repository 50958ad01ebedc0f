#include "tag_projection.hpp"

#include <cmath>
#include <stdexcept>

namespace ilvs::sim {

std::array<Eigen::Vector3d, 4> tagCornersInTag(double size_m) {
  const double a = size_m / 2;
  return {Eigen::Vector3d(-a, -a, 0), Eigen::Vector3d(a, -a, 0), Eigen::Vector3d(a, a, 0), Eigen::Vector3d(-a, a, 0)};
}

bool projectTagCorners(const CameraIntrinsicsT<double>& camera, const Eigen::Isometry3d& cam_T_tag, double size_m,
                       Features8d& s_px) {
  if (!(size_m > 0) || !std::isfinite(size_m)) throw std::invalid_argument("projectTagCorners: tag size must be > 0");
  if (!(camera.fx_px > 0) || !(camera.fy_px > 0))
    throw std::invalid_argument("projectTagCorners: focal lengths must be > 0");
  const auto corners = tagCornersInTag(size_m);
  Features8d s;
  bool inside = true;
  for (int i = 0; i < 4; ++i) {
    const Eigen::Vector3d p_cam = cam_T_tag * corners[i];
    if (!(p_cam.z() > kMinDepth_m)) return false;
    const double u = camera.cx_px + camera.fx_px * p_cam.x() / p_cam.z();  // u = cx + fx·X/Z
    const double v = camera.cy_px + camera.fy_px * p_cam.y() / p_cam.z();  // v = cy + fy·Y/Z
    s(2 * i) = u;
    s(2 * i + 1) = v;
    inside = inside && u >= 0 && u < camera.width_px && v >= 0 && v < camera.height_px;
  }
  s_px = s;
  return inside;
}

void addPixelNoise(Features8d& s_px, double sigma_px, std::mt19937_64& rng) {
  if (!(sigma_px >= 0)) throw std::invalid_argument("addPixelNoise: sigma must be >= 0");
  if (sigma_px == 0) return;
  std::normal_distribution<double> noise(0.0, sigma_px);
  for (int i = 0; i < 8; ++i) s_px(i) += noise(rng);
}

FeatureNoise::FeatureNoise(double sigma_px, std::uint64_t seed) : sigma_px_(sigma_px), rng_(seed) {
  if (!(sigma_px >= 0)) throw std::invalid_argument("FeatureNoise: sigma must be >= 0");
}

}  // namespace ilvs::sim
