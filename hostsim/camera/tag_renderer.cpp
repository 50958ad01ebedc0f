#include "tag_renderer.hpp"

#include <algorithm>
#include <cmath>
#include <memory>
#include <stdexcept>
#include <string>

#include <apriltag/apriltag.h>
#include <apriltag/common/image_u8.h>
#include <apriltag/tag36h11.h>

namespace ilvs::sim {
namespace {

// Corner classes (see shadeRegion): a cell index 0..cells²−1, or one of these.
constexpr std::int16_t kOutside = 128;  // | side bits: 1 col < 0, 2 col >= cells, 4 row < 0, 8 row >= cells
constexpr std::int16_t kBehind = 256;   // the ray meets the tag plane behind the camera (or never)
constexpr int kMarginPx = 2;            // around the projected bitmap, for the antialiased edge

void fillRect(GrayImage& image, const TagRenderer::Rect& r, std::uint8_t level) {
  if (r.empty()) return;
  for (int y = r.y0; y < r.y1; ++y) std::fill(image.row(y) + r.x0, image.row(y) + r.x1, level);
}

TagRenderer::Rect boundingBox(const TagRenderer::Rect& a, const TagRenderer::Rect& b) {
  if (a.empty()) return b;
  if (b.empty()) return a;
  return {std::min(a.x0, b.x0), std::min(a.y0, b.y0), std::max(a.x1, b.x1), std::max(a.y1, b.y1)};
}

// The pixel is an integer, so round(p + n) = p + round(n): only the distribution of the rounded
// noise matters, P(k) = Φ((k + ½)/σ) − Φ((k − ½)/σ). Tabulated to 1/65536 it costs one lookup
// per pixel instead of a Gaussian draw (≈ 50 ms per 1080p frame with std::normal_distribution).
std::vector<std::int16_t> roundedGaussianTable(double sigma) {
  auto phi = [sigma](double x) { return 0.5 * std::erfc(-x / (sigma * std::sqrt(2.0))); };  // Φ(x/σ)
  std::vector<std::int16_t> table(1 << 16);
  std::size_t filled = 0;
  for (int k = -255; k <= 255 && filled < table.size(); ++k) {
    const auto end = std::min(table.size(), static_cast<std::size_t>(std::lround(phi(k + 0.5) * 65536.0)));
    for (; filled < end; ++filled) table[filled] = static_cast<std::int16_t>(k);
  }
  for (; filled < table.size(); ++filled) table[filled] = 255;
  return table;
}

// 16 random bits per pixel of r, row by row (4 pixels per 64-bit draw, the bits left at a row's
// end going on to the next), pick round(N(0, σ²)) from the table; clamped to 0..255.
template <class Generator>
void addTableNoise(GrayImage& image, const TagRenderer::Rect& r, const std::int16_t* table, Generator& next) {
  auto add = [table](std::uint8_t& pixel, std::uint64_t bits) {
    const int value = pixel + table[bits & 0xffff];
    pixel = static_cast<std::uint8_t>(value < 0 ? 0 : value > 255 ? 255 : value);
  };
  std::uint64_t bits = 0;
  int left = 0;
  for (int y = r.y0; y < r.y1; ++y) {
    std::uint8_t* row = image.row(y);
    int x = r.x0;
    for (; left > 0 && x < r.x1; ++x, --left, bits >>= 16) add(row[x], bits);
    for (; x + 4 <= r.x1; x += 4) {
      const std::uint64_t draw = next();
      add(row[x], draw), add(row[x + 1], draw >> 16), add(row[x + 2], draw >> 32), add(row[x + 3], draw >> 48);
    }
    if (x < r.x1) bits = next(), left = 4;
    for (; x < r.x1; ++x, --left, bits >>= 16) add(row[x], bits);
  }
}

// SplitMix64 (Steele, Lea, Flood 2014): a whole stream from one 64-bit seed, no set-up to pay
// per frame (a Mersenne Twister fills 312 words first).
struct SplitMix64 {
  std::uint64_t state;
  std::uint64_t operator()() {
    std::uint64_t z = (state += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
  }
};

}  // namespace

TagRenderer::TagRenderer(const CameraIntrinsicsT<double>& camera, const TagRendererConfig& config)
    : camera_(camera), config_(config), noise_rng_(config.noise_seed) {
  if (!(camera.fx_px > 0) || !(camera.fy_px > 0) || camera.width_px == 0 || camera.height_px == 0)
    throw std::invalid_argument("TagRenderer: focal lengths and image size must be > 0");
  if (!(config.tag_size_m > 0) || !std::isfinite(config.tag_size_m))
    throw std::invalid_argument("TagRenderer: tag_size_m must be > 0");
  if (config.supersample < 1 || config.supersample > 16)
    throw std::invalid_argument("TagRenderer: supersample must be in [1, 16]");
  if (config.block_px < 1 || config.block_px > 256)
    throw std::invalid_argument("TagRenderer: block_px must be in [1, 256]");
  if (!(config.blur_sigma_px >= 0) || config.blur_sigma_px > 20)
    throw std::invalid_argument("TagRenderer: blur_sigma_px must be in [0, 20]");
  if (!(config.noise_sigma_levels >= 0)) throw std::invalid_argument("TagRenderer: noise_sigma_levels must be >= 0");

  // The printed bitmap, straight from libapriltag so that it decodes as the requested id.
  std::unique_ptr<apriltag_family_t, void (*)(apriltag_family_t*)> family(tag36h11_create(), tag36h11_destroy);
  if (!family) throw std::runtime_error("TagRenderer: tag36h11_create failed");
  if (config.tag_id < 0 || static_cast<std::uint32_t>(config.tag_id) >= family->ncodes)
    throw std::invalid_argument("TagRenderer: tag36h11 id " + std::to_string(config.tag_id) + " out of [0, " +
                                std::to_string(family->ncodes) + ")");
  std::unique_ptr<image_u8_t, void (*)(image_u8_t*)> bitmap(apriltag_to_image(family.get(), config.tag_id),
                                                            image_u8_destroy);
  if (!bitmap || bitmap->width != bitmap->height || bitmap->width != family->total_width ||
      family->total_width != family->width_at_border + 2)
    throw std::runtime_error("TagRenderer: unexpected tag36h11 bitmap layout");
  cells_ = bitmap->width;
  cell_m_ = config.tag_size_m / family->width_at_border;  // the black square is width_at_border cells
  cell_level_.resize(static_cast<std::size_t>(cells_) * cells_);
  for (int r = 0; r < cells_; ++r)
    for (int c = 0; c < cells_; ++c)
      cell_level_[r * cells_ + c] = bitmap->buf[r * bitmap->stride + c] ? config.white_level : config.black_level;

  image_.resize(camera.width_px, camera.height_px, config.background_level);
  codes_top_.resize(camera.width_px + 1);
  codes_bottom_.resize(camera.width_px + 1);
  block_top_.resize(camera.width_px / config.block_px + 2);
  block_bottom_.resize(block_top_.size());
  // n rooks on an n² × n² grid: sample (k, l) at (k·n + l + ½, l·n + k + ½)/n² in the pixel.
  const int n = config.supersample;
  const double step2 = 1.0 / (n * n);
  for (int l = 0; l < n; ++l)
    for (int k = 0; k < n; ++k) {
      sample_du_[l * n + k] = (k * n + l + 0.5) * step2;
      sample_dv_[l * n + k] = (l * n + k + 0.5) * step2;
    }
  if (config.blur_sigma_px > 0) {
    const int radius = static_cast<int>(std::ceil(3 * config.blur_sigma_px));
    blur_kernel_.resize(2 * radius + 1);
    double sum = 0;
    for (int i = -radius; i <= radius; ++i)
      sum += blur_kernel_[i + radius] =
          static_cast<float>(std::exp(-0.5 * i * i / (config.blur_sigma_px * config.blur_sigma_px)));
    for (float& k : blur_kernel_) k = static_cast<float>(k / sum);
    blur_tmp_.resize(image_.data.size());
  }
  if (config.noise_sigma_levels > 0) noise_table_ = roundedGaussianTable(config.noise_sigma_levels);
}

const GrayImage& TagRenderer::render(const Eigen::Isometry3d& cam_T_tag) {
  renderPose(cam_T_tag);
  if (config_.noise_sigma_levels > 0) addConfiguredNoise();
  return image_;
}

const GrayImage& TagRenderer::render(const std::vector<Eigen::Isometry3d>& poses) {
  if (poses.empty()) throw std::invalid_argument("TagRenderer::render: an exposure needs at least one pose");
  if (poses.size() > static_cast<std::size_t>(kMaxExposureSamples))
    throw std::invalid_argument("TagRenderer::render: more than " + std::to_string(kMaxExposureSamples) +
                                " poses over an exposure");
  if (poses.size() == 1) return render(poses.front());
  const int n = static_cast<int>(poses.size());
  Rect all;  // the union of the poses' regions: every pixel the mean can differ from the background in
  for (const Eigen::Isometry3d& pose : poses) {
    if (!pose.matrix().allFinite()) throw std::invalid_argument("TagRenderer::render: non-finite pose");
    all = boundingBox(all, paintedRegion(pose));
  }
  const int width = all.x1 - all.x0;
  exposure_sum_.assign(all.empty() ? 0 : static_cast<std::size_t>(width) * (all.y1 - all.y0), 0);
  for (const Eigen::Isometry3d& pose : poses) {
    // Over the whole union: outside its own region each image is the background there.
    renderPose(pose);
    for (int y = all.y0; y < all.y1; ++y) {
      const std::uint8_t* in = image_.row(y) + all.x0;
      std::uint16_t* sum = exposure_sum_.data() + static_cast<std::size_t>(y - all.y0) * width;
      for (int x = 0; x < width; ++x) sum[x] = static_cast<std::uint16_t>(sum[x] + in[x]);
    }
  }
  if (!all.empty()) {
    if (exposure_mean_n_ != n) {  // Σ pixel ∈ [0, 255 n] → round(Σ / n)
      exposure_mean_.resize(255 * n + 1);
      for (int sum = 0; sum <= 255 * n; ++sum) exposure_mean_[sum] = static_cast<std::uint8_t>((sum + n / 2) / n);
      exposure_mean_n_ = n;
    }
    const std::uint8_t* mean = exposure_mean_.data();
    for (int y = all.y0; y < all.y1; ++y) {
      std::uint8_t* out = image_.row(y) + all.x0;
      const std::uint16_t* sum = exposure_sum_.data() + static_cast<std::size_t>(y - all.y0) * width;
      for (int x = 0; x < width; ++x) out[x] = mean[sum[x]];
    }
    dirty_ = region_ = all;  // the last pose's region lies within it: nothing else to clear
  }
  if (config_.noise_sigma_levels > 0) addConfiguredNoise();
  return image_;
}

TagRenderer::Rect TagRenderer::paintedRegion(const Eigen::Isometry3d& cam_T_tag) const {
  // Seen from the front iff the camera is on the tag's +z side: n·t < 0 (n = tag z in the camera frame).
  if (!(cam_T_tag.linear().col(2).dot(cam_T_tag.translation()) < -1e-9)) return {};
  return tagRegion(cam_T_tag);
}

void TagRenderer::renderPose(const Eigen::Isometry3d& cam_T_tag) {
  if (!cam_T_tag.matrix().allFinite()) throw std::invalid_argument("TagRenderer::render: non-finite pose");
  const Rect previous = dirty_;  // what the previous frame painted: cleared below where not repainted
  dirty_ = Rect{};

  const Eigen::Matrix3d cam_R_tag = cam_T_tag.linear();
  const Eigen::Vector3d cam_t_tag = cam_T_tag.translation();
  const Rect region = paintedRegion(cam_T_tag);
  if (!region.empty()) {
    // Pixel of a bitmap point (col, row): Z·(u, v, 1) = K·[r1 r2 t]·M·(col, row, 1), with
    // M: x = (col − h)·cell, y = (h − row)·cell (row 0 is the tag's top edge), h = cells / 2.
    Eigen::Matrix3d k;
    k << camera_.fx_px, 0, camera_.cx_px, 0, camera_.fy_px, camera_.cy_px, 0, 0, 1;
    Eigen::Matrix3d r12t;
    r12t << cam_R_tag.col(0), cam_R_tag.col(1), cam_t_tag;
    const double h = cells_ / 2.0;
    Eigen::Matrix3d m;
    m << cell_m_, 0, -h * cell_m_, 0, -cell_m_, h * cell_m_, 0, 0, 1;
    cell_H_px_ = (k * r12t * m).inverse();  // (col, row, 1)/Z = cell_H_px_·(u, v, 1)

    clearOutside(previous, region);  // shadeRegion() sets every pixel of the region
    shadeRegion(region);
    if (config_.blur_sigma_px > 0) blurRegion(region);
    dirty_ = region;
  }
  if (dirty_.empty()) fillRect(image_, previous, config_.background_level);
  region_ = dirty_;
}

void TagRenderer::addConfiguredNoise() {
  // The whole image, from the renderer's own generator: each frame draws the next noise.
  addTableNoise(image_, Rect{0, 0, image_.width, image_.height}, noise_table_.data(), noise_rng_);
  region_ = dirty_ = Rect{0, 0, image_.width, image_.height};
}

void TagRenderer::addNoise(const Rect& window, double sigma_levels, std::uint64_t seed) {
  if (!(sigma_levels >= 0) || !std::isfinite(sigma_levels))
    throw std::invalid_argument("TagRenderer::addNoise: sigma must be finite and >= 0");
  const Rect r{std::max(0, window.x0), std::max(0, window.y0), std::min(image_.width, window.x1),
               std::min(image_.height, window.y1)};
  if (r.empty() || sigma_levels == 0) return;
  if (window_noise_table_.empty() || window_noise_sigma_ != sigma_levels) {
    window_noise_table_ = roundedGaussianTable(sigma_levels);
    window_noise_sigma_ = sigma_levels;
  }
  SplitMix64 generator{seed};
  addTableNoise(image_, r, window_noise_table_.data(), generator);
  dirty_ = boundingBox(dirty_, r);
}

void TagRenderer::clearOutside(const Rect& old_region, const Rect& keep) {
  // old_region less keep: the bands above and below keep, then left and right of it between them.
  const std::uint8_t level = config_.background_level;
  const int y_top = std::clamp(keep.y0, old_region.y0, old_region.y1);
  const int y_bottom = std::clamp(keep.y1, old_region.y0, old_region.y1);
  fillRect(image_, Rect{old_region.x0, old_region.y0, old_region.x1, y_top}, level);
  fillRect(image_, Rect{old_region.x0, y_bottom, old_region.x1, old_region.y1}, level);
  fillRect(image_, Rect{old_region.x0, y_top, std::clamp(keep.x0, old_region.x0, old_region.x1), y_bottom}, level);
  fillRect(image_, Rect{std::clamp(keep.x1, old_region.x0, old_region.x1), y_top, old_region.x1, y_bottom}, level);
}

TagRenderer::Rect TagRenderer::tagRegion(const Eigen::Isometry3d& cam_T_tag) const {
  // The bitmap's outline in the camera frame, clipped to Z >= z_min (Sutherland–Hodgman), projected.
  const double e = cells_ / 2.0 * cell_m_;
  const Eigen::Vector3d outline_tag[4] = {{-e, -e, 0}, {e, -e, 0}, {e, e, 0}, {-e, e, 0}};
  constexpr double kZMin_m = 1e-6;
  Eigen::Vector3d clipped[8];
  int n = 0;
  for (int i = 0; i < 4; ++i) {
    const Eigen::Vector3d a = cam_T_tag * outline_tag[i];
    const Eigen::Vector3d b = cam_T_tag * outline_tag[(i + 1) % 4];
    if (a.z() >= kZMin_m) clipped[n++] = a;
    if ((a.z() >= kZMin_m) != (b.z() >= kZMin_m)) clipped[n++] = a + (b - a) * ((kZMin_m - a.z()) / (b.z() - a.z()));
  }
  if (n == 0) return {};
  double u_min = INFINITY, u_max = -INFINITY, v_min = INFINITY, v_max = -INFINITY;
  for (int i = 0; i < n; ++i) {
    const double u = camera_.cx_px + camera_.fx_px * clipped[i].x() / clipped[i].z();
    const double v = camera_.cy_px + camera_.fy_px * clipped[i].y() / clipped[i].z();
    u_min = std::min(u_min, u), u_max = std::max(u_max, u);
    v_min = std::min(v_min, v), v_max = std::max(v_max, v);
  }
  const int margin = kMarginPx + static_cast<int>(blur_kernel_.size() / 2);
  // Pixel i covers u in [i, i + 1); clamp in double first (u can be ~1e9 near the horizon).
  auto clampTo = [](double x, int hi) { return static_cast<int>(std::clamp(x, -1.0, static_cast<double>(hi) + 1)); };
  Rect r;
  r.x0 = std::max(0, clampTo(std::floor(u_min), image_.width) - margin);
  r.x1 = std::min(image_.width, clampTo(std::floor(u_max), image_.width) + 1 + margin);
  r.y0 = std::max(0, clampTo(std::floor(v_min), image_.height) - margin);
  r.y1 = std::min(image_.height, clampTo(std::floor(v_max), image_.height) + 1 + margin);
  return r.empty() ? Rect{} : r;
}

void TagRenderer::shadeRegion(const Rect& r) {
  const Eigen::Matrix3d g = cell_H_px_;  // a local copy: stores to the image cannot alias it
  const double cells = cells_;
  const std::uint8_t background = config_.background_level;
  const std::uint8_t* level = cell_level_.data();

  // Class of the ray through (u, v): which cell it hits, on which side of the bitmap it passes, or behind.
  auto classify = [&](double u, double v) -> std::int16_t {
    const double w = g(2, 0) * u + g(2, 1) * v + g(2, 2);  // 1/Z
    if (!(w > 0)) return kBehind;
    const double col = (g(0, 0) * u + g(0, 1) * v + g(0, 2)) / w;
    const double row = (g(1, 0) * u + g(1, 1) * v + g(1, 2)) / w;
    const int side = (col < 0 ? 1 : 0) | (col >= cells ? 2 : 0) | (row < 0 ? 4 : 0) | (row >= cells ? 8 : 0);
    if (side) return static_cast<std::int16_t>(kOutside | side);
    return static_cast<std::int16_t>(static_cast<int>(row) * cells_ + static_cast<int>(col));
  };
  // A quadrilateral whose 4 corners share a class has it throughout: w is affine in (u, v), so
  // w > 0 at the corners holds inside, and then the square maps to the convex hull of its corners'
  // images; a cell, and the half-plane beyond one edge of the bitmap, are convex. The level it gets
  // (a background level for kBehind or any outside class), or −1 when the corners differ.
  // With level_squares, corners in cells of one level, all within a 2 × 2 square of cells, give
  // that level too (the square is convex): many of a tag's cell edges part cells of one level.
  const bool by_level = config_.level_squares;
  auto uniformLevel = [&](int c00, int c10, int c01, int c11) -> int {
    if (c00 == c10 && c00 == c01 && c00 == c11) return c00 < kOutside ? level[c00] : background;
    if ((c00 & c10 & c01 & c11 & kOutside) && (c00 & c10 & c01 & c11 & 15)) return background;
    if (by_level && ((c00 | c10 | c01 | c11) & (kOutside | kBehind)) == 0) {
      const int r00 = c00 / cells_, r10 = c10 / cells_, r01 = c01 / cells_, r11 = c11 / cells_;
      const int k00 = c00 - r00 * cells_, k10 = c10 - r10 * cells_, k01 = c01 - r01 * cells_, k11 = c11 - r11 * cells_;
      const int r_min = std::min(std::min(r00, r10), std::min(r01, r11));
      const int r_max = std::max(std::max(r00, r10), std::max(r01, r11));
      const int k_min = std::min(std::min(k00, k10), std::min(k01, k11));
      const int k_max = std::max(std::max(k00, k10), std::max(k01, k11));
      if (r_max - r_min <= 1 && k_max - k_min <= 1) {
        const int a = level[r_min * cells_ + k_min];
        if (level[r_min * cells_ + k_max] == a && level[r_max * cells_ + k_min] == a && level[r_max * cells_ + k_max] == a)
          return a;
      }
    }
    return -1;
  };

  const int n2 = config_.supersample * config_.supersample;
  // Pixels [xa, xb) × [ya, yb), each from its own 4 corners (mixed ones supersampled).
  auto shadePixels = [&](int xa, int xb, int ya, int yb) {
    auto classifyCornerRow = [&](double v, std::vector<std::int16_t>& codes) {
      for (int x = xa; x <= xb; ++x) codes[x - xa] = classify(x, v);
    };
    classifyCornerRow(ya, codes_top_);
    for (int y = ya; y < yb; ++y) {
      classifyCornerRow(y + 1, codes_bottom_);
      std::uint8_t* out = image_.row(y);
      for (int x = xa; x < xb; ++x) {
        const int i = x - xa;
        const int uniform = uniformLevel(codes_top_[i], codes_top_[i + 1], codes_bottom_[i], codes_bottom_[i + 1]);
        if (uniform >= 0) {
          out[x] = static_cast<std::uint8_t>(uniform);
          continue;
        }
        // Mixed pixel: average n² sub-samples, one per cell of an n × n grid, placed as n rooks on an
        // n² × n² grid (sample_du_, sample_dv_). Every sample has its own column and row, so even an
        // axis-aligned edge is resolved to 1/n² px, not 1/n.
        int sum = 0;
        for (int s = 0; s < n2; ++s) {
          const double u = x + sample_du_[s], v = y + sample_dv_[s];
          const double w = g(2, 0) * u + g(2, 1) * v + g(2, 2);
          int sample = background;
          if (w > 0) {
            const double col = (g(0, 0) * u + g(0, 1) * v + g(0, 2)) / w;
            const double row = (g(1, 0) * u + g(1, 1) * v + g(1, 2)) / w;
            if (col >= 0 && col < cells && row >= 0 && row < cells)
              sample = level[static_cast<int>(row) * cells_ + static_cast<int>(col)];
          }
          sum += sample;
        }
        out[x] = static_cast<std::uint8_t>((sum + n2 / 2) / n2);
      }
      codes_top_.swap(codes_bottom_);
    }
  };

  // Blocks of b × b pixels first: a block whose 4 corners share a class is filled at once (most
  // of a tag seen from near: its cells are tens of pixels wide), a run of blocks of one level in
  // one fill; runs of the other blocks go pixel by pixel. b = 1 is the pixel-by-pixel rendering itself.
  const int b = config_.block_px;
  if (b <= 1) {
    shadePixels(r.x0, r.x1, r.y0, r.y1);
    return;
  }
  const int blocks = (r.x1 - r.x0 + b - 1) / b;
  auto blockX = [&](int j) { return std::min(r.x1, r.x0 + j * b); };
  auto blockLevel = [&](int j) {
    return uniformLevel(block_top_[j], block_top_[j + 1], block_bottom_[j], block_bottom_[j + 1]);
  };
  for (int ya = r.y0; ya < r.y1; ya += b) {
    const int yb = std::min(r.y1, ya + b);
    for (int j = 0; j <= blocks; ++j) {
      block_top_[j] = classify(blockX(j), ya);
      block_bottom_[j] = classify(blockX(j), yb);
    }
    for (int j = 0; j < blocks;) {
      const int uniform = blockLevel(j);
      int end = j + 1;  // the run of blocks of this one level, or of mixed ones, from j
      while (end < blocks && (uniform >= 0 ? blockLevel(end) == uniform : blockLevel(end) < 0)) ++end;
      if (uniform >= 0) {
        fillRect(image_, Rect{blockX(j), ya, blockX(end), yb}, static_cast<std::uint8_t>(uniform));
      } else {
        shadePixels(blockX(j), blockX(end), ya, yb);
      }
      j = end;
    }
  }
}

void TagRenderer::blurRegion(const Rect& r) {
  // Separable Gaussian over r. Outside r the image is the background, and r has a margin of at
  // least the kernel radius around the tag, so blurring r alone equals blurring the whole image.
  const int radius = static_cast<int>(blur_kernel_.size() / 2);
  const int w = r.x1 - r.x0;
  const float background = config_.background_level;
  for (int y = r.y0; y < r.y1; ++y) {
    const std::uint8_t* in = image_.row(y);
    float* tmp = blur_tmp_.data() + static_cast<std::size_t>(y - r.y0) * w;
    for (int x = r.x0; x < r.x1; ++x) {
      float acc = 0;
      for (int i = -radius; i <= radius; ++i)
        acc += blur_kernel_[i + radius] * in[std::clamp(x + i, 0, image_.width - 1)];
      tmp[x - r.x0] = acc;
    }
  }
  for (int y = r.y0; y < r.y1; ++y) {
    std::uint8_t* out = image_.row(y);
    for (int x = r.x0; x < r.x1; ++x) {
      float acc = 0;
      for (int i = -radius; i <= radius; ++i) {
        const int yy = std::clamp(y + i, 0, image_.height - 1);
        acc += blur_kernel_[i + radius] *
               (yy >= r.y0 && yy < r.y1 ? blur_tmp_[static_cast<std::size_t>(yy - r.y0) * w + (x - r.x0)] : background);
      }
      out[x] = static_cast<std::uint8_t>(std::clamp(std::lround(acc), 0L, 255L));
    }
  }
}

}  // namespace ilvs::sim
