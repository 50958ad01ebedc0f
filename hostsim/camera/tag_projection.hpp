// Ideal camera: exact pinhole projection of the 4 AprilTag corners, plus optional pixel noise.
//
// Tag frame: origin at the tag centre, x and y in the tag plane, z the outward normal (towards a
// camera that sees the printed face); the printed tag is upright with tag +x right and tag +y up.
// `size_m` is the edge of the black square, whose outer corners are what libapriltag returns.
// Corners, in libapriltag's order (the same order TagDetector returns), a = size_m / 2:
//   p0 = (−a, −a), p1 = (+a, −a), p2 = (+a, +a), p3 = (−a, +a)   [tag x, y]
// A camera looking straight down at an upright tag (cam x = tag x, cam y = −tag y) sees p0
// bottom-left, p1 bottom-right, p2 top-right, p3 top-left.
#pragma once

#include <array>
#include <cstdint>
#include <random>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "ilvs/types.hpp"

namespace ilvs::sim {

using Features8d = Eigen::Matrix<double, 8, 1>;  // s = (u0, v0, ..., u3, v3) [px]

// Corner i of a tag of edge `size_m`, in the tag frame (z = 0).
std::array<Eigen::Vector3d, 4> tagCornersInTag(double size_m);

inline constexpr double kMinDepth_m = 1e-6;  // a corner nearer than this counts as behind the camera

// Pinhole projection u = cx + fx·X/Z, v = cy + fy·Y/Z of the 4 corners. Returns false if a corner
// is not in front of the camera (Z <= kMinDepth_m) or outside the image [0, width) × [0, height).
// s_px is written whenever all corners are in front of the camera (also when one is out of the image).
// Throws std::invalid_argument on a non-positive tag size or focal length.
bool projectTagCorners(const CameraIntrinsicsT<double>& camera, const Eigen::Isometry3d& cam_T_tag, double size_m,
                       Features8d& s_px);

// Adds independent N(0, sigma_px²) to each of the 8 coordinates, drawing from the caller's generator.
void addPixelNoise(Features8d& s_px, double sigma_px, std::mt19937_64& rng);

// The same with a generator of its own: same seed, same sequence of noisy features.
class FeatureNoise {
 public:
  explicit FeatureNoise(double sigma_px, std::uint64_t seed = 0);
  void apply(Features8d& s_px) { addPixelNoise(s_px, sigma_px_, rng_); }
  double sigma_px() const { return sigma_px_; }

 private:
  double sigma_px_;
  std::mt19937_64 rng_;
};

}  // namespace ilvs::sim
