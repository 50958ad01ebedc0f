// AprilTag detection (libapriltag 3.3, tag36h11) of one tag id in a GrayImage.
#pragma once

#include <memory>
#include <mutex>
#include <vector>

#include <Eigen/Core>

#include "gray_image.hpp"
#include "tag_projection.hpp"

struct apriltag_detector;
struct apriltag_family;

namespace ilvs::sim {

struct TagDetectorConfig {
  int nthreads = 1;
  float quad_decimate = 2.0f;  // quads found on a 1/decimate image, then refined at full resolution
  bool refine_edges = true;
  float quad_sigma = 0.0f;  // Gaussian blur before segmentation [px]
  double decode_sharpening = 0.25;
  int max_hamming = 2;  // accept up to this many corrected bits (libapriltag corrects at most 2)
  // Reject a detection unless the white ring around it (1 cell, i.e. 1/8 of the black square
  // beyond each edge, through the detection's homography) lies inside the image by this margin.
  // A tag cut by the image edge can otherwise decode with an edge snapped to the wrong place
  // (seen here: 15–22 px corner errors); a printed tag's quiet zone must be in view.
  double border_margin_px = 1.0;
};

struct TagDetectionInfo {
  int hamming = 0;
  float decision_margin = 0;
};

class TagDetector {
 public:
  // Throws std::invalid_argument on a bad configuration, std::runtime_error if libapriltag fails.
  explicit TagDetector(const TagDetectorConfig& config = {});
  ~TagDetector();
  TagDetector(const TagDetector&) = delete;
  TagDetector& operator=(const TagDetector&) = delete;
  TagDetector(TagDetector&&) noexcept;
  TagDetector& operator=(TagDetector&&) noexcept;

  // Corners of tag `tag_id` in the order of projectTagCorners() (p0 = tag (−a, −a), ...).
  // False, with corners_px untouched, when the tag is not found, found more than once, or the
  // detection is implausible (non-finite, white ring not inside the image, not a convex quad of
  // the expected winding). An empty image gives false. Throws std::invalid_argument on a malformed image.
  bool detect(const GrayImage& image, int tag_id, Features8d& corners_px, TagDetectionInfo* info = nullptr);

  // The same, for an image known to be one uniform level wherever x >= right_px or y >= bottom_px
  // (a rendered image with neither noise nor anything else in view: TagRenderer::lastRegion()).
  // libapriltag is then given only [0, right_px + margin) × [0, bottom_px + margin) of it, with the
  // same origin: every step it takes is local (decimation, 4-pixel threshold tiles and their
  // neighbours, components, edge fits in image coordinates), so the corners are the same to the
  // bit, in about the time the smaller image takes. The margin keeps one whole background tile
  // beyond the content. With a fractional quad_decimate the whole image is searched.
  bool detectWithin(const GrayImage& image, int right_px, int bottom_px, int tag_id, Features8d& corners_px,
                    TagDetectionInfo* info = nullptr);
  // The same for an image uniform also wherever x < left_px or y < top_px (all of
  // TagRenderer::lastRegion()): the window starts one tile before the content, on the tile grid of
  // the whole image, so libapriltag sees the same tiles and pixels; the corners (moved back to the
  // whole image) differ from the whole image's only by rounding (libapriltag's quads are single
  // precision: some 1e-4 px), at a fraction of its cost.
  bool detectWithin(const GrayImage& image, int left_px, int top_px, int right_px, int bottom_px, int tag_id,
                    Features8d& corners_px, TagDetectionInfo* info = nullptr);

  // The part of an image_width × image_height image that detectWithin(image, left_px, top_px,
  // right_px, bottom_px, ...) gives libapriltag, [x0, x1) × [y0, y1): the only pixels it reads (a
  // sensor model need add its pixel noise there alone). detectWithin(image, right_px, bottom_px)
  // is left_px = top_px = 0; the whole image with a fractional quad_decimate.
  struct Window {
    int x0 = 0, y0 = 0, x1 = 0, y1 = 0;
  };
  Window searchWindow(int image_width, int image_height, int left_px, int top_px, int right_px, int bottom_px) const;

  const TagDetectorConfig& config() const { return config_; }

 private:
  struct Deleter {
    void operator()(apriltag_detector* detector) const;
    void operator()(apriltag_family* family) const;
  };
  TagDetectorConfig config_;
  std::unique_ptr<apriltag_family, Deleter> family_;
  std::unique_ptr<apriltag_detector, Deleter> detector_;  // declared last: destroyed before the family
};

// Detectors to reuse: building one fills libapriltag's 2-bit correction table (~30 MB, ~70 ms),
// which costs as much as 10 simulated seconds of detection. A detector keeps no state from one
// detect() to the next, so a reused one gives the same corners as a new one. A lease owns its
// detector exclusively (thread-safe) and gives it back when destroyed.
class TagDetectorPool {
 public:
  struct Return {
    TagDetectorPool* pool;
    void operator()(TagDetector* detector) const;
  };
  using Lease = std::unique_ptr<TagDetector, Return>;

  // A free detector of this configuration, or a new one. Throws as TagDetector's constructor.
  Lease acquire(const TagDetectorConfig& config);
  std::size_t idle() const;  // detectors waiting to be reused
  static TagDetectorPool& process();  // one per process

 private:
  mutable std::mutex mutex_;
  std::vector<std::unique_ptr<TagDetector>> idle_;
};

}  // namespace ilvs::sim
