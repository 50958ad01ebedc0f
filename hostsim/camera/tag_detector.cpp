#include "tag_detector.hpp"

#include <cmath>
#include <stdexcept>

#include <apriltag/apriltag.h>
#include <apriltag/common/matd.h>
#include <apriltag/common/zarray.h>
#include <apriltag/tag36h11.h>

namespace ilvs::sim {
namespace {

// Smallest image libapriltag is given: below this no 10-cell tag can be decoded anyway.
constexpr int kMinImageSidePx = 16;
constexpr int kMarginTiles = 1;  // detectWithin(): background tiles kept around the content

// Plausible quad in the expected order: convex, and p0 → p1 → p2 → p3 turning the same way as
// bottom-left → bottom-right → top-right → top-left of an upright tag (negative shoelace area
// with image v pointing down).
bool plausibleQuad(const Features8d& p) {
  if (!p.allFinite()) return false;
  double area2 = 0;
  for (int i = 0; i < 4; ++i) {
    const int j = (i + 1) % 4, k = (i + 2) % 4;
    area2 += p(2 * i) * p(2 * j + 1) - p(2 * j) * p(2 * i + 1);
    // Cross product of consecutive edges: the same sign as the area at every vertex (convex).
    const double cross = (p(2 * j) - p(2 * i)) * (p(2 * k + 1) - p(2 * j + 1)) -
                         (p(2 * j + 1) - p(2 * i + 1)) * (p(2 * k) - p(2 * j));
    if (!(cross < 0)) return false;
  }
  return area2 < -2 * 1.0;  // at least 1 px²
}

// The white ring's outer corners, H·(±5/4, ±5/4) in libapriltag's tag coordinates (±1 = the black
// square, 8 cells; the ring adds 1 cell), all inside [m, width − m] × [m, height − m]; H maps to
// the image searched, whose origin is (x0, y0) in the whole one.
bool quietZoneInImage(const matd_t* h, int x0, int y0, int width, int height, double m) {
  if (!h || h->nrows != 3 || h->ncols != 3) return false;
  constexpr double kRing = 10.0 / 8.0;
  for (const double x : {-kRing, kRing})
    for (const double y : {-kRing, kRing}) {
      const double w = MATD_EL(h, 2, 0) * x + MATD_EL(h, 2, 1) * y + MATD_EL(h, 2, 2);
      const double u = x0 + (MATD_EL(h, 0, 0) * x + MATD_EL(h, 0, 1) * y + MATD_EL(h, 0, 2)) / w;
      const double v = y0 + (MATD_EL(h, 1, 0) * x + MATD_EL(h, 1, 1) * y + MATD_EL(h, 1, 2)) / w;
      if (!(u >= m && u <= width - m && v >= m && v <= height - m)) return false;
    }
  return true;
}

}  // namespace

void TagDetector::Deleter::operator()(apriltag_detector* detector) const { apriltag_detector_destroy(detector); }
void TagDetector::Deleter::operator()(apriltag_family* family) const { tag36h11_destroy(family); }

TagDetector::TagDetector(const TagDetectorConfig& config) : config_(config) {
  if (config.nthreads < 1) throw std::invalid_argument("TagDetector: nthreads must be >= 1");
  if (!(config.quad_decimate >= 1.0f)) throw std::invalid_argument("TagDetector: quad_decimate must be >= 1");
  if (!(config.quad_sigma >= 0.0f)) throw std::invalid_argument("TagDetector: quad_sigma must be >= 0");
  if (config.max_hamming < 0 || config.max_hamming > 2)
    throw std::invalid_argument("TagDetector: max_hamming must be in [0, 2]");
  if (!(config.border_margin_px >= 0)) throw std::invalid_argument("TagDetector: border_margin_px must be >= 0");
  family_.reset(tag36h11_create());
  detector_.reset(apriltag_detector_create());
  if (!family_ || !detector_) throw std::runtime_error("TagDetector: libapriltag initialisation failed");
  // Corrects up to max_hamming bits; 2 costs libapriltag a ~30 MB lookup table for tag36h11.
  apriltag_detector_add_family_bits(detector_.get(), family_.get(), config.max_hamming);
  detector_->nthreads = config.nthreads;
  detector_->quad_decimate = config.quad_decimate;
  detector_->quad_sigma = config.quad_sigma;
  detector_->refine_edges = config.refine_edges;
  detector_->decode_sharpening = config.decode_sharpening;
}

TagDetector::~TagDetector() = default;
TagDetector::TagDetector(TagDetector&&) noexcept = default;
// Not defaulted: the old detector must go before its family (its destructor uninitialises the family).
TagDetector& TagDetector::operator=(TagDetector&& other) noexcept {
  if (this != &other) {
    detector_.reset();
    config_ = other.config_;
    family_ = std::move(other.family_);
    detector_ = std::move(other.detector_);
  }
  return *this;
}

bool TagDetector::detect(const GrayImage& image, int tag_id, Features8d& corners_px, TagDetectionInfo* info) {
  return detectWithin(image, image.width, image.height, tag_id, corners_px, info);
}

bool TagDetector::detectWithin(const GrayImage& image, int right_px, int bottom_px, int tag_id, Features8d& corners_px,
                               TagDetectionInfo* info) {
  return detectWithin(image, 0, 0, right_px, bottom_px, tag_id, corners_px, info);
}

TagDetector::Window TagDetector::searchWindow(int image_width, int image_height, int left_px, int top_px, int right_px,
                                              int bottom_px) const {
  // Beyond the content: kMarginTiles threshold tiles of 4 decimated pixels (a pixel's threshold
  // comes from its tile and the 8 around it), and sizes in whole tiles. A
  // fractional decimation (libapriltag's 1.5 samples 3-pixel blocks) gets the whole image.
  const bool whole_factor = config_.quad_decimate == std::floor(config_.quad_decimate) && config_.quad_decimate <= 64;
  const int tile_px = whole_factor ? 4 * static_cast<int>(config_.quad_decimate) : 0;
  auto extent = [&](int content_px, int image_px) {
    if (!whole_factor) return image_px;
    const int padded = (std::max(0, content_px) + kMarginTiles * tile_px + tile_px - 1) / tile_px * tile_px;
    return std::max(kMinImageSidePx, std::min(image_px, padded));
  };
  // The window's origin on the tile grid, kMarginTiles before the content (tiles, decimation and
  // pixels then fall as in the whole image); kMinImageSidePx wide at least.
  auto origin = [&](int content_px, int end_px) {
    if (!whole_factor || content_px <= kMarginTiles * tile_px) return 0;
    const int start = (content_px / tile_px - kMarginTiles) * tile_px;
    return std::max(0, std::min(start, (end_px - kMinImageSidePx) / tile_px * tile_px));
  };
  const int x1 = extent(right_px, image_width), y1 = extent(bottom_px, image_height);
  return Window{origin(left_px, x1), origin(top_px, y1), x1, y1};
}

bool TagDetector::detectWithin(const GrayImage& image, int left_px, int top_px, int right_px, int bottom_px, int tag_id,
                               Features8d& corners_px, TagDetectionInfo* info) {
  if (!detector_) throw std::logic_error("TagDetector::detect on a moved-from detector");
  if (image.width < 0 || image.height < 0 || image.stride < image.width ||
      image.data.size() < static_cast<std::size_t>(image.stride) * image.height)
    throw std::invalid_argument("TagDetector::detect: malformed image (stride or buffer too small)");
  if (image.width < kMinImageSidePx || image.height < kMinImageSidePx || image.data.empty()) return false;
  const Window window = searchWindow(image.width, image.height, left_px, top_px, right_px, bottom_px);
  const int x0 = window.x0, y0 = window.y0, x1 = window.x1, y1 = window.y1;
  // libapriltag only reads the input image; it wants a non-const buffer pointer.
  image_u8_t view{x1 - x0, y1 - y0, image.stride,
                  const_cast<std::uint8_t*>(image.data.data()) + static_cast<std::size_t>(y0) * image.stride + x0};
  zarray_t* detections = apriltag_detector_detect(detector_.get(), &view);
  if (!detections) return false;

  const apriltag_detection_t* match = nullptr;
  int matches = 0;
  for (int i = 0; i < zarray_size(detections); ++i) {
    apriltag_detection_t* det = nullptr;
    zarray_get(detections, i, &det);
    if (det->id == tag_id && det->hamming <= config_.max_hamming) {
      match = det;
      ++matches;
    }
  }
  bool ok = false;
  if (matches == 1) {
    // libapriltag's p[i] = H·(−1, +1), (+1, +1), (+1, −1), (−1, −1) in its tag coordinates (y along
    // bitmap rows, i.e. tag −y): tag (−a, −a), (+a, −a), (+a, +a), (−a, +a), our order as is.
    Features8d p;
    for (int i = 0; i < 4; ++i) {
      p(2 * i) = x0 + match->p[i][0];
      p(2 * i + 1) = y0 + match->p[i][1];
    }
    ok = plausibleQuad(p) && quietZoneInImage(match->H, x0, y0, image.width, image.height, config_.border_margin_px);
    if (ok) {
      corners_px = p;
      if (info) *info = TagDetectionInfo{match->hamming, match->decision_margin};
    }
  }
  apriltag_detections_destroy(detections);
  return ok;
}

namespace {
bool sameConfig(const TagDetectorConfig& a, const TagDetectorConfig& b) {
  return a.nthreads == b.nthreads && a.quad_decimate == b.quad_decimate && a.refine_edges == b.refine_edges &&
         a.quad_sigma == b.quad_sigma && a.decode_sharpening == b.decode_sharpening &&
         a.max_hamming == b.max_hamming && a.border_margin_px == b.border_margin_px;
}
}  // namespace

TagDetectorPool::Lease TagDetectorPool::acquire(const TagDetectorConfig& config) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (auto it = idle_.begin(); it != idle_.end(); ++it) {
      if (sameConfig((*it)->config(), config)) {
        Lease lease((*it).release(), Return{this});
        idle_.erase(it);
        return lease;
      }
    }
  }
  return Lease(new TagDetector(config), Return{this});  // built outside the lock: it takes a while
}

void TagDetectorPool::Return::operator()(TagDetector* detector) const {
  std::unique_ptr<TagDetector> owned(detector);
  std::lock_guard<std::mutex> lock(pool->mutex_);
  pool->idle_.push_back(std::move(owned));
}

std::size_t TagDetectorPool::idle() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return idle_.size();
}

TagDetectorPool& TagDetectorPool::process() {
  static TagDetectorPool pool;
  return pool;
}

}  // namespace ilvs::sim

