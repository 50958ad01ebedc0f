// Rendered camera: an 8-bit image of one tag36h11 AprilTag on a uniform gray box top, seen
// through an exact pinhole (no lens distortion), antialiased by supersampling.
//
// Geometry as in tag_projection.hpp. The printed bitmap is libapriltag's own (apriltag_to_image):
// 10 × 10 cells of size_m / 8, i.e. the 8 × 8-cell black square (black ring + 6 × 6 data) and a
// 1-cell white ring; outside it the box top has the background level. Bitmap row 0 is the tag's
// top edge (+y), column 0 its left edge (−x), so libapriltag returns the corners in the order of
// projectTagCorners().
//
// Pixel convention (libapriltag's): pixel (i, j) is the unit square [i, i + 1) × [j, j + 1) of the
// frame of u = cx + fx·X/Z, so the image spans [0, width] × [0, height] and cx = width/2 is its
// centre. Pixels that straddle an edge average n² sub-samples (one per cell of an n × n grid,
// n-rooks placement); the others take their one cell's level.
#pragma once

#include <array>
#include <cstdint>
#include <random>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "gray_image.hpp"
#include "ilvs/types.hpp"

namespace ilvs::sim {

struct TagRendererConfig {
  int tag_id = 0;                       // tag36h11 id
  double tag_size_m = 0.03;             // edge of the black square
  int supersample = 4;                  // n: n × n sub-samples per edge pixel (1 = hard edges)
  // Pixels are first shaded in blocks of block_px²: a block inside one cell is filled at once.
  // The image is the same for every block size (1 = pixel by pixel); only the time differs.
  int block_px = 8;
  // A block or pixel whose corners fall in cells of one level within a 2 × 2 square of cells
  // takes that level at once (two neighbouring black data cells part no edge). The same image either way;
  // false is the path before this rule (the bench's old column).
  bool level_squares = true;
  std::uint8_t background_level = 128;  // the box top around the tag, and everything else
  std::uint8_t black_level = 0;
  std::uint8_t white_level = 255;
  double blur_sigma_px = 0;             // Gaussian blur of the tag region (optics); 0 = off
  // Per-pixel Gaussian noise over the whole image [gray levels], rounded to whole levels; 0 = off.
  double noise_sigma_levels = 0;
  std::uint64_t noise_seed = 0;
};

class TagRenderer {
 public:
  // Image size from the intrinsics. Throws std::invalid_argument on a bad configuration.
  explicit TagRenderer(const CameraIntrinsicsT<double>& camera, const TagRendererConfig& config = {});

  // Renders the tag at cam_T_tag into the renderer's image and returns it (valid until the next
  // call). A tag behind the camera or seen from its back gives the plain background.
  const GrayImage& render(const Eigen::Isometry3d& cam_T_tag);

  // A sensor integrating over its exposure: the tag rendered at each pose (equal weights: the
  // poses at the midpoints of equal slices of the exposure, in time order) and the mean written
  // back, rounded to whole levels, over the union of their regions (lastRegion()). Summed in 16
  // bits (255 · 128 < 2¹⁶), so at most kMaxExposureSamples poses; one pose is render(pose), to
  // the bit. The configured noise (noise_sigma_levels) is added once, to the mean. Throws
  // std::invalid_argument on no pose, too many or a non-finite one.
  static constexpr int kMaxExposureSamples = 128;
  const GrayImage& render(const std::vector<Eigen::Isometry3d>& cam_T_tag_over_exposure);
  const GrayImage& image() const { return image_; }

  const TagRendererConfig& config() const { return config_; }
  const CameraIntrinsicsT<double>& camera() const { return camera_; }

  // The bitmap as printed: 10 × 10 levels (row 0 = tag top), for docs and tests.
  const std::vector<std::uint8_t>& bitmapLevels() const { return cell_level_; }
  int bitmapCells() const { return cells_; }

  // Pixel rectangle [x0, x1) × [y0, y1) rendered by the last call (empty if none).
  struct Rect {
    int x0 = 0, y0 = 0, x1 = 0, y1 = 0;
    bool empty() const { return x1 <= x0 || y1 <= y0; }
  };
  Rect lastRegion() const { return region_; }

  // Adds round(N(0, σ²)) gray levels to each pixel of `window` (clipped to the image) and clamps
  // to 0..255, drawn from `seed` alone: the same seed, the same noise. For noise only where a
  // detector reads (TagDetector::searchWindow); lastRegion() stays the tag's, and the next
  // render() clears the window too. Throws std::invalid_argument on a negative or non-finite σ.
  void addNoise(const Rect& window, double sigma_levels, std::uint64_t seed);

 private:
  Rect tagRegion(const Eigen::Isometry3d& cam_T_tag) const;
  Rect paintedRegion(const Eigen::Isometry3d& cam_T_tag) const;  // empty when behind or from the back
  void renderPose(const Eigen::Isometry3d& cam_T_tag);  // render() before the configured noise
  void shadeRegion(const Rect& r);
  void clearOutside(const Rect& old_region, const Rect& keep);  // to the background
  void blurRegion(const Rect& r);
  void addConfiguredNoise();

  CameraIntrinsicsT<double> camera_;
  TagRendererConfig config_;
  int cells_ = 0;                          // bitmap width in cells (10 for tag36h11)
  double cell_m_ = 0;                      // printed cell size
  std::vector<std::uint8_t> cell_level_;   // cells_ × cells_, row-major
  GrayImage image_;
  Rect region_;                            // what the last render painted (lastRegion())
  Rect dirty_;                             // pixels that may differ from the background
  Eigen::Matrix3d cell_H_px_;              // (col, row, 1)/Z = cell_H_px_ · (u, v, 1)
  std::vector<std::int16_t> codes_top_, codes_bottom_;  // corner classes, two pixel-corner rows
  std::vector<std::int16_t> block_top_, block_bottom_;  // the same at block corners
  static constexpr int kMaxSamples = 16 * 16;
  std::array<double, kMaxSamples> sample_du_{}, sample_dv_{};  // sub-sample offsets in a pixel
  std::vector<float> blur_tmp_, blur_kernel_;
  std::vector<std::int16_t> noise_table_;  // round(N(0, σ²)) by inverse CDF of 16 random bits
  std::mt19937_64 noise_rng_;
  double window_noise_sigma_ = 0;          // addNoise(window, ...)'s table is for this σ
  std::vector<std::int16_t> window_noise_table_;
  std::vector<std::uint16_t> exposure_sum_;       // Σ pixel over the poses, the union's pixels
  std::vector<std::uint8_t> exposure_mean_;       // Σ pixel → round(Σ / n), for exposure_mean_n_ poses
  int exposure_mean_n_ = 0;
};

}  // namespace ilvs::sim
