// AprilTag detection (libapriltag 3.3, tag36h11) of one tag id in a GrayImage.
#pragma once

#include <memory>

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

}  // namespace ilvs::sim
