// Simulated camera: ideal corner projection, the rendered tag image and its libapriltag detection.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "tag_detector.hpp"
#include "tag_projection.hpp"
#include "tag_renderer.hpp"

namespace ilvs::sim {
namespace {

const CameraIntrinsicsT<double> kCamera{1396.808716, 1396.808716, 960.0, 540.0, 1920, 1080};
constexpr double kTagSize_m = 0.03;
constexpr double kDesiredDepth_m = 0.09116;

// cam_T_tag of an upright tag seen from its front: cam x = tag x, cam y = −tag y, then rotated
// about the camera axes through the tag centre (in-plane about z, tilts about x and y).
Eigen::Isometry3d tagPose(const Eigen::Vector3d& cam_p_tag_m, double inplane_rad = 0, double tilt_x_rad = 0,
                          double tilt_y_rad = 0) {
  Eigen::Isometry3d cam_T_tag = Eigen::Isometry3d::Identity();
  cam_T_tag.linear() = (Eigen::AngleAxisd(inplane_rad, Eigen::Vector3d::UnitZ()) *
                        Eigen::AngleAxisd(tilt_y_rad, Eigen::Vector3d::UnitY()) *
                        Eigen::AngleAxisd(tilt_x_rad, Eigen::Vector3d::UnitX()) *
                        Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()))
                           .toRotationMatrix();
  cam_T_tag.translation() = cam_p_tag_m;
  return cam_T_tag;
}

double deg(double d) { return d * M_PI / 180; }

Eigen::Vector2d corner(const Features8d& s, int i) { return s.segment<2>(2 * i); }

// ---------------------------------------------------------------------------------------------
// Ideal projection

TEST(CameraProjection, CentredTagGivesExpectedSquareInCornerOrder) {
  Features8d s;
  ASSERT_TRUE(projectTagCorners(kCamera, tagPose({0, 0, kDesiredDepth_m}), kTagSize_m, s));
  const double half_px = kCamera.fx_px * (kTagSize_m / 2) / kDesiredDepth_m;  // fx·a/Z = 229.839 px
  EXPECT_NEAR(half_px, 229.8391, 1e-3);
  // p0 bottom-left, p1 bottom-right, p2 top-right, p3 top-left (v grows downwards).
  const double expected[8] = {960 - half_px, 540 + half_px, 960 + half_px, 540 + half_px,
                              960 + half_px, 540 - half_px, 960 - half_px, 540 - half_px};
  for (int i = 0; i < 8; ++i) EXPECT_NEAR(s(i), expected[i], 1e-9) << "coordinate " << i;
}

TEST(CameraProjection, OffsetAndDepthFollowPinhole) {
  Features8d s;
  const Eigen::Vector3d p(0.01, -0.005, 0.2);
  ASSERT_TRUE(projectTagCorners(kCamera, tagPose(p), kTagSize_m, s));
  // p0 = tag (−a, −a) = cam (x − a, y + a, Z).
  EXPECT_NEAR(s(0), 960 + kCamera.fx_px * (p.x() - 0.015) / p.z(), 1e-9);
  EXPECT_NEAR(s(1), 540 + kCamera.fy_px * (p.y() + 0.015) / p.z(), 1e-9);
}

TEST(CameraProjection, BehindCameraOrOutOfImageIsFalse) {
  Features8d s;
  EXPECT_FALSE(projectTagCorners(kCamera, tagPose({0, 0, -0.1}), kTagSize_m, s));   // behind
  EXPECT_FALSE(projectTagCorners(kCamera, tagPose({0, 0, 0.01}, 0, deg(80)), kTagSize_m, s));  // straddles Z = 0
  EXPECT_FALSE(projectTagCorners(kCamera, tagPose({0.2, 0, 0.1}), kTagSize_m, s));  // right of the image
  EXPECT_FALSE(projectTagCorners(kCamera, tagPose({0, -0.05, 0.1}), kTagSize_m, s)); // above the image
  // Partly out: p1/p2 beyond u = 1920, still reported (all in front), but false.
  ASSERT_FALSE(projectTagCorners(kCamera, tagPose({0.0615, 0, 0.1}), kTagSize_m, s));
  EXPECT_GT(s(2), 1920);
  EXPECT_LT(s(0), 1920);
  EXPECT_THROW(projectTagCorners(kCamera, tagPose({0, 0, 0.1}), 0.0, s), std::invalid_argument);
}

TEST(CameraProjection, FeatureNoiseIsSeededAndHasTheRequestedSigma) {
  FeatureNoise a(0.5, 42), b(0.5, 42), c(0.5, 43);
  Features8d sa = Features8d::Zero(), sb = Features8d::Zero(), sc = Features8d::Zero();
  a.apply(sa), b.apply(sb), c.apply(sc);
  EXPECT_EQ(sa, sb);
  EXPECT_NE(sa, sc);
  double sum = 0, sum2 = 0;
  const int n = 20000;
  for (int i = 0; i < n; ++i) {
    Features8d s = Features8d::Zero();
    a.apply(s);
    sum += s.sum(), sum2 += s.squaredNorm();
  }
  const double mean = sum / (8.0 * n), sigma = std::sqrt(sum2 / (8.0 * n) - mean * mean);
  EXPECT_NEAR(mean, 0, 0.01);
  EXPECT_NEAR(sigma, 0.5, 0.01);
  Features8d s = Features8d::Constant(3);
  FeatureNoise off(0.0);
  off.apply(s);
  EXPECT_EQ(s, Features8d::Constant(3));
  EXPECT_THROW(FeatureNoise(-1.0), std::invalid_argument);
}

// ---------------------------------------------------------------------------------------------
// Renderer

TEST(CameraRenderer, BitmapIsWhiteRingBlackRingAndData) {
  TagRenderer renderer(kCamera);
  ASSERT_EQ(renderer.bitmapCells(), 10);
  const auto& cells = renderer.bitmapLevels();
  for (int i = 0; i < 10; ++i) {
    EXPECT_EQ(cells[i], 255);          // top white ring
    EXPECT_EQ(cells[90 + i], 255);     // bottom
    EXPECT_EQ(cells[i * 10], 255);     // left
    EXPECT_EQ(cells[i * 10 + 9], 255); // right
  }
  for (int i = 1; i < 9; ++i) {
    EXPECT_EQ(cells[10 + i], 0);
    EXPECT_EQ(cells[80 + i], 0);
    EXPECT_EQ(cells[i * 10 + 1], 0);
    EXPECT_EQ(cells[i * 10 + 8], 0);
  }
}

TEST(CameraRenderer, ImageHasTheCameraSizeAndShowsTheTagWhereProjected) {
  TagRenderer renderer(kCamera);
  const Eigen::Isometry3d pose = tagPose({0, 0, kDesiredDepth_m});
  const GrayImage& image = renderer.render(pose);
  ASSERT_EQ(image.width, 1920);
  ASSERT_EQ(image.height, 1080);
  EXPECT_EQ(image.at(5, 5), 128);       // background
  EXPECT_EQ(image.at(1900, 1070), 128);
  Features8d s;
  ASSERT_TRUE(projectTagCorners(kCamera, pose, kTagSize_m, s));
  // Just inside the black square's corners: black ring. Just outside (in the white ring): white.
  const Eigen::Vector2d centre(960, 540);
  for (int i = 0; i < 4; ++i) {
    const Eigen::Vector2d inward = corner(s, i) + (centre - corner(s, i)).normalized() * 5;
    const Eigen::Vector2d outward = corner(s, i) - (centre - corner(s, i)).normalized() * 5;
    EXPECT_EQ(image.at(static_cast<int>(inward.x()), static_cast<int>(inward.y())), 0) << "corner " << i;
    EXPECT_EQ(image.at(static_cast<int>(outward.x()), static_cast<int>(outward.y())), 255) << "corner " << i;
  }
  // An edge pixel straddling the black/white boundary is antialiased: the edge u = 960 + 229.839
  // crosses pixel 1189 = [1189, 1190), 16.1 % of it white → 0.161·255 = 41 (to 1/16 with 4 × 4).
  EXPECT_NEAR(image.at(1189, 540), 0.161 * 255, 8);
  EXPECT_NEAR(image.at(960, 540 + 229), 0.161 * 255, 8);  // bottom edge, v = 769.839
  // Left and top edges at 730.161: pixel 730 = [730, 731) is 16.1 % white, 83.9 % black.
  EXPECT_NEAR(image.at(730, 540), 0.161 * 255, 8);
  EXPECT_NEAR(image.at(960, 310), 0.161 * 255, 8);
}

TEST(CameraRenderer, IsDeterministicAndRepaintsOnlyWhatChanged) {
  TagRenderer a(kCamera), b(kCamera);
  const Eigen::Isometry3d p1 = tagPose({0.005, -0.002, 0.12}, deg(30), deg(15), deg(-10));
  const Eigen::Isometry3d p2 = tagPose({-0.02, 0.01, 0.1}, deg(-60), deg(-20), deg(5));
  const std::vector<std::uint8_t> first = a.render(p1).data;
  EXPECT_EQ(b.render(p1).data, first);  // same pose, other renderer
  a.render(p2);
  EXPECT_EQ(a.render(p1).data, first);  // no trace of p2 left behind
  TagRenderer fresh(kCamera);
  EXPECT_EQ(fresh.render(p2).data, b.render(p2).data);
}

TEST(CameraRenderer, BlocksGiveThePixelByPixelImage) {
  // Random poses from near (cells ~60 px) to far, tilted, partly out of view or half behind the
  // camera: every block size, with and without the rule for squares of one level, renders the
  // same bytes as pixel by pixel by cell (block_px = 1, no level rule).
  TagRendererConfig by_pixel;
  by_pixel.block_px = 1;
  by_pixel.level_squares = false;
  TagRenderer reference(kCamera, by_pixel);
  std::vector<TagRenderer> blocked;
  for (int b : {1, 2, 7, 8, 32})
    for (bool by_level : {false, true}) {
      if (b == 1 && !by_level) continue;
      TagRendererConfig c;
      c.block_px = b;
      c.level_squares = by_level;
      blocked.emplace_back(kCamera, c);
    }
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> lateral(-0.04, 0.04), depth(0.06, 0.4), angle(-70, 70), yaw(-180, 180);
  int with_tag = 0;
  for (int i = 0; i < 60; ++i) {
    const Eigen::Isometry3d pose =
        tagPose({lateral(rng), lateral(rng), i == 0 ? 0.0 : depth(rng)}, deg(yaw(rng)), deg(angle(rng)), deg(angle(rng)));
    const GrayImage& expected = reference.render(pose);
    with_tag += !reference.lastRegion().empty();
    for (TagRenderer& r : blocked)
      ASSERT_EQ(r.render(pose).data, expected.data)
          << "pose " << i << ", block " << r.config().block_px << ", level squares " << r.config().level_squares;
  }
  EXPECT_GT(with_tag, 40);  // most poses show the tag, so the comparison covers it
}

TEST(CameraRenderer, TagBehindOrSeenFromTheBackIsPlainBackground) {
  TagRenderer renderer(kCamera);
  const GrayImage background(1920, 1080, 128);
  EXPECT_EQ(renderer.render(tagPose({0, 0, -0.1})).data, background.data);
  Eigen::Isometry3d back = tagPose({0, 0, 0.1});
  back.linear() = back.linear() * Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitY()).toRotationMatrix();
  EXPECT_EQ(renderer.render(back).data, background.data);
  // Tag plane through the camera centre, half of it behind: renders, no crash, no tag.
  EXPECT_NO_THROW(renderer.render(tagPose({0, 0, 0.0}, 0, deg(90))));
  Eigen::Isometry3d bad = tagPose({0, 0, 0.1});
  bad.translation().x() = NAN;
  EXPECT_THROW(renderer.render(bad), std::invalid_argument);
}

TEST(CameraRenderer, RejectsBadConfiguration) {
  TagRendererConfig c;
  c.tag_id = 587;  // tag36h11 has 587 codes
  EXPECT_THROW(TagRenderer(kCamera, c), std::invalid_argument);
  c = {};
  c.supersample = 0;
  EXPECT_THROW(TagRenderer(kCamera, c), std::invalid_argument);
  c = {};
  c.block_px = 0;
  EXPECT_THROW(TagRenderer(kCamera, c), std::invalid_argument);
  c = {};
  c.tag_size_m = -1;
  EXPECT_THROW(TagRenderer(kCamera, c), std::invalid_argument);
}

TEST(CameraRenderer, PgmRoundTrip) {
  TagRenderer renderer(kCamera);
  const GrayImage& image = renderer.render(tagPose({0, 0, 0.2}, deg(10)));
  const std::string path = testing::TempDir() + "ilvs_camera_test.pgm";
  writePgm(image, path);
  const GrayImage back = readPgm(path);
  EXPECT_EQ(back.width, 1920);
  EXPECT_EQ(back.height, 1080);
  EXPECT_EQ(back.data, image.data);
  std::remove(path.c_str());
  EXPECT_THROW(writePgm(image, "/nonexistent-dir/x.pgm"), std::runtime_error);
}

// ---------------------------------------------------------------------------------------------
// Detection against the ideal projection

struct NamedPose {
  const char* name;
  Eigen::Isometry3d cam_T_tag;
};

std::vector<NamedPose> accuracyPoses() {
  return {
      {"down Z*=0.09116", tagPose({0, 0, kDesiredDepth_m})},
      {"down Z=0.15", tagPose({0, 0, 0.15})},
      {"down Z=0.25", tagPose({0, 0, 0.25})},
      {"down Z=0.40", tagPose({0, 0, 0.40})},
      {"in-plane 17deg", tagPose({0, 0, kDesiredDepth_m}, deg(17))},
      {"in-plane 90deg", tagPose({0, 0, 0.12}, deg(90))},
      {"in-plane 180deg", tagPose({0, 0, 0.12}, deg(180))},
      {"in-plane -135deg", tagPose({0, 0, 0.12}, deg(-135))},
      {"tilt x 25deg", tagPose({0, 0, 0.12}, 0, deg(25))},
      {"tilt y -25deg", tagPose({0, 0, 0.12}, 0, 0, deg(-25))},
      {"tilt xy 18/18deg rot 40", tagPose({0, 0, 0.15}, deg(40), deg(18), deg(18))},
      {"off-centre right", tagPose({0.035, 0, kDesiredDepth_m})},
      {"off-centre top-left", tagPose({-0.03, -0.01, 0.1}, deg(-20))},
      {"off-centre tilted far", tagPose({0.06, 0.03, 0.3}, deg(70), deg(-15), deg(20))},
  };
}

struct AccuracyResult {
  double mean_px = 0;
  double max_px = 0;
  int detected = 0;
};

// Mean and max corner error over the poses, printing each pose's max. Checks the corner order:
// detected corner i must be nearest to projected corner i (tag side >= 100 px, so this is strict).
AccuracyResult measureAccuracy(float decimate, int nthreads = 1, double blur_sigma_px = 0) {
  TagRendererConfig render_config;
  render_config.blur_sigma_px = blur_sigma_px;
  TagRenderer renderer(kCamera, render_config);
  TagDetectorConfig config;
  config.quad_decimate = decimate;
  config.nthreads = nthreads;
  TagDetector detector(config);
  AccuracyResult result;
  double sum = 0;
  std::printf("decimate %.0f, %d thread(s), blur %.1f px: per-pose corner error [px]\n", decimate, nthreads,
              blur_sigma_px);
  for (const NamedPose& pose : accuracyPoses()) {
    Features8d ideal, detected;
    EXPECT_TRUE(projectTagCorners(kCamera, pose.cam_T_tag, kTagSize_m, ideal)) << pose.name;
    const bool found = detector.detect(renderer.render(pose.cam_T_tag), 0, detected);
    EXPECT_TRUE(found) << pose.name;
    if (!found) continue;
    ++result.detected;
    double pose_max = 0, pose_sum = 0;
    for (int i = 0; i < 4; ++i) {
      const double e = (corner(detected, i) - corner(ideal, i)).norm();
      pose_max = std::max(pose_max, e);
      pose_sum += e;
      int nearest = 0;
      for (int j = 1; j < 4; ++j)
        if ((corner(detected, i) - corner(ideal, j)).norm() < (corner(detected, i) - corner(ideal, nearest)).norm())
          nearest = j;
      EXPECT_EQ(nearest, i) << pose.name << ": detected corner " << i << " is projected corner " << nearest;
    }
    std::printf("  %-26s mean %.3f  max %.3f\n", pose.name, pose_sum / 4, pose_max);
    sum += pose_sum;
    result.max_px = std::max(result.max_px, pose_max);
  }
  result.mean_px = result.detected ? sum / (4 * result.detected) : INFINITY;
  std::printf("  all poses: mean %.3f px, max %.3f px, detected %d/%zu\n", result.mean_px, result.max_px,
              result.detected, accuracyPoses().size());
  return result;
}

TEST(CameraDetector, CornersMatchProjectionAtDecimate1) {
  const AccuracyResult r = measureAccuracy(1);
  EXPECT_LT(r.mean_px, 0.3);
  EXPECT_LT(r.max_px, 0.6);
}

TEST(CameraDetector, CornersMatchProjectionAtDecimate2) {  // the recommended default
  const AccuracyResult r = measureAccuracy(2);
  EXPECT_LT(r.mean_px, 0.3);
  EXPECT_LT(r.max_px, 0.6);
}

TEST(CameraDetector, CornersMatchProjectionAtDecimate4) {
  const AccuracyResult r = measureAccuracy(4);
  EXPECT_LT(r.mean_px, 0.3);
  EXPECT_LT(r.max_px, 0.6);
}

// Optical blur spreads each edge over a few pixels, which libapriltag's edge fit resolves better.
TEST(CameraDetector, CornersMatchProjectionWithOpticalBlur) {
  for (float decimate : {1.0f, 2.0f, 4.0f}) {
    const AccuracyResult r = measureAccuracy(decimate, 1, 0.8);
    EXPECT_LT(r.mean_px, 0.3);
    EXPECT_LT(r.max_px, 0.6);
  }
}

TEST(CameraDetector, TwoThreadsGiveTheSameCorners) {
  TagRenderer renderer(kCamera);
  TagDetectorConfig one, two;
  two.nthreads = 2;
  TagDetector d1(one), d2(two);
  for (const NamedPose& pose : accuracyPoses()) {
    const GrayImage& image = renderer.render(pose.cam_T_tag);
    Features8d c1, c2;
    ASSERT_TRUE(d1.detect(image, 0, c1)) << pose.name;
    ASSERT_TRUE(d2.detect(image, 0, c2)) << pose.name;
    EXPECT_EQ(c1, c2) << pose.name;
  }
}

// Corner order follows the tag, not the image: rotated by 180° in-plane, p0 (tag (−a, −a)) is top-right.
TEST(CameraDetector, APooledDetectorIsReusedAndGivesTheCornersOfANewOne) {
  TagDetectorPool pool;
  TagRenderer renderer(kCamera);
  TagDetectorConfig decimate4;
  decimate4.quad_decimate = 4;
  {
    TagDetectorPool::Lease a = pool.acquire({}), b = pool.acquire({}), c = pool.acquire(decimate4);
    EXPECT_NE(a.get(), b.get());  // leased exclusively
    // Used on other poses first: nothing of them may stay behind.
    for (const NamedPose& pose : accuracyPoses()) {
      Features8d ignored;
      a->detect(renderer.render(pose.cam_T_tag), 0, ignored);
    }
  }
  EXPECT_EQ(pool.idle(), 3u);
  TagDetectorPool::Lease again = pool.acquire({});
  EXPECT_EQ(pool.idle(), 2u);  // one of the idle ones, not a new one
  EXPECT_EQ(again->config().quad_decimate, 2.0f);  // the configuration asked for, not decimate 4
  TagDetector fresh;
  for (const NamedPose& pose : accuracyPoses()) {
    const GrayImage& image = renderer.render(pose.cam_T_tag);
    Features8d reused, reference;
    ASSERT_TRUE(again->detect(image, 0, reused)) << pose.name;
    ASSERT_TRUE(fresh.detect(image, 0, reference)) << pose.name;
    EXPECT_EQ(reused, reference) << pose.name;
  }
}

TEST(CameraDetector, WithinTheRenderedRegionGivesTheFullImagesCornersToTheBit) {
  // Random poses near and far, tilted, yawed, near the image edges: the detection on the image cut
  // to the rendered region (the origin kept) equals the one on the whole image, bit for bit.
  TagRenderer renderer(kCamera);
  std::mt19937_64 rng(9);
  std::uniform_real_distribution<double> lateral(-0.03, 0.03), depth(0.07, 0.25), tilt(-25, 25), yaw(-180, 180);
  for (float decimate : {1.0f, 1.5f, 2.0f, 4.0f}) {  // 1.5: libapriltag's 3-pixel blocks, the whole image
    TagDetectorConfig config;
    config.quad_decimate = decimate;
    TagDetector whole(config), within(config);
    int found = 0, smaller = 0;
    for (int i = 0; i < (decimate < 2.0f ? 15 : 60); ++i) {
      const GrayImage& image = renderer.render(
          tagPose({lateral(rng), lateral(rng), depth(rng)}, deg(yaw(rng)), deg(tilt(rng)), deg(tilt(rng))));
      const TagRenderer::Rect region = renderer.lastRegion();
      Features8d a = Features8d::Constant(-1), b = Features8d::Constant(-2);
      TagDetectionInfo info_a, info_b;
      const bool found_a = whole.detect(image, 0, a, &info_a);
      const bool found_b = within.detectWithin(image, region.x1, region.y1, 0, b, &info_b);
      ASSERT_EQ(found_a, found_b) << "decimate " << decimate << ", pose " << i;
      if (!found_a) continue;
      ++found;
      smaller += region.x1 < kCamera.width_px - 100 || region.y1 < kCamera.height_px - 100;
      for (int k = 0; k < kFeatureDim; ++k) ASSERT_EQ(a(k), b(k)) << "decimate " << decimate << ", pose " << i;
      EXPECT_EQ(info_a.hamming, info_b.hamming);
      EXPECT_EQ(info_a.decision_margin, info_b.decision_margin);
    }
    EXPECT_GT(found, decimate < 2.0f ? 8 : 35) << "decimate " << decimate;  // the comparison covers detections
    EXPECT_GT(smaller, found / 3) << "decimate " << decimate;                 // on images that were cut
  }
}

TEST(CameraDetector, InAWindowAroundTheRenderedRegionGivesTheWholeImagesCorners) {
  // The same poses, searched in a window of the rendered region on every side (its origin moved):
  // libapriltag sees the same tiles and pixels, so it finds the same tags; its corners, moved back
  // to the whole image, are as far from the projection as the whole image's. They are not the
  // same to the bit: libapriltag fits quads in single precision (a float's step at 1000 px is
  // 6e-5 px) and orders a cluster's edge points by a hash of their coordinates.
  TagRenderer renderer(kCamera);
  std::mt19937_64 rng(9);
  std::uniform_real_distribution<double> lateral(-0.03, 0.03), depth(0.07, 0.25), tilt(-25, 25), yaw(-180, 180);
  for (float decimate : {1.0f, 1.5f, 2.0f, 4.0f}) {
    TagDetectorConfig config;
    config.quad_decimate = decimate;
    TagDetector whole(config), within(config);
    int found = 0, moved = 0;
    double worst = 0, whole_error = 0, window_error = 0;
    for (int i = 0; i < (decimate < 2.0f ? 15 : 60); ++i) {
      const Eigen::Isometry3d pose =
          tagPose({lateral(rng), lateral(rng), depth(rng)}, deg(yaw(rng)), deg(tilt(rng)), deg(tilt(rng)));
      const GrayImage& image = renderer.render(pose);
      const TagRenderer::Rect region = renderer.lastRegion();
      Features8d a = Features8d::Constant(-1), b = Features8d::Constant(-2), truth;
      TagDetectionInfo info_a, info_b;
      const bool found_a = whole.detect(image, 0, a, &info_a);
      const bool found_b = within.detectWithin(image, region.x0, region.y0, region.x1, region.y1, 0, b, &info_b);
      ASSERT_EQ(found_a, found_b) << "decimate " << decimate << ", pose " << i;
      if (!found_a) continue;
      ++found;
      moved += region.x0 > 100 && region.y0 > 100;
      worst = std::max(worst, (a - b).cwiseAbs().maxCoeff());
      ASSERT_LT((a - b).cwiseAbs().maxCoeff(), 0.1) << "decimate " << decimate << ", pose " << i;
      EXPECT_EQ(info_a.hamming, info_b.hamming);
      ASSERT_TRUE(projectTagCorners(kCamera, pose, kTagSize_m, truth));
      whole_error += (a - truth).cwiseAbs().mean();
      window_error += (b - truth).cwiseAbs().mean();
    }
    std::printf("decimate %.1f: %d detections in a window, corners at most %.1e px from the whole image's; "
                "from the projection %.4f px in the window, %.4f px in the whole image\n",
                decimate, found, worst, window_error / found, whole_error / found);
    EXPECT_GT(found, decimate < 2.0f ? 8 : 35) << "decimate " << decimate;
    EXPECT_LT(window_error / found, whole_error / found + 0.002) << "decimate " << decimate;
    if (decimate == std::floor(decimate)) {
      EXPECT_GT(moved, found / 3) << "decimate " << decimate;  // windows that moved
    }
  }
}

TEST(CameraDetector, CornerOrderFollowsTheTagWhenRotated) {
  TagRenderer renderer(kCamera);
  TagDetector detector;
  Features8d upright, rotated;
  ASSERT_TRUE(detector.detect(renderer.render(tagPose({0, 0, 0.12})), 0, upright));
  EXPECT_LT(upright(0), 960);  // p0 bottom-left
  EXPECT_GT(upright(1), 540);
  EXPECT_GT(upright(6 - 2), 960);  // p2 top-right
  EXPECT_LT(upright(5), 540);
  ASSERT_TRUE(detector.detect(renderer.render(tagPose({0, 0, 0.12}, deg(180))), 0, rotated));
  for (int i = 0; i < 4; ++i)  // each corner moves to the opposite side of the centre
    EXPECT_LT((corner(rotated, i) - (Eigen::Vector2d(1920, 1080) - corner(upright, i))).norm(), 0.5) << i;
}

TEST(CameraDetector, OtherIdsAreRenderedAndTellApart) {
  TagRendererConfig config;
  config.tag_id = 5;
  TagRenderer renderer(kCamera, config);
  TagDetector detector;
  const GrayImage& image = renderer.render(tagPose({0, 0, 0.15}, deg(10)));
  Features8d corners = Features8d::Constant(-1);
  EXPECT_FALSE(detector.detect(image, 0, corners));
  EXPECT_EQ(corners, Features8d::Constant(-1));  // untouched on failure
  TagDetectionInfo info;
  ASSERT_TRUE(detector.detect(image, 5, corners, &info));
  EXPECT_EQ(info.hamming, 0);
  EXPECT_GT(info.decision_margin, 50);
}

TEST(CameraDetector, TheSameIdTwiceIsAmbiguous) {
  TagRenderer renderer(kCamera);
  GrayImage both = renderer.render(tagPose({-0.025, 0, 0.15}));
  const GrayImage& right = renderer.render(tagPose({0.025, 0, 0.15}));
  for (std::size_t i = 0; i < both.data.size(); ++i)
    if (right.data[i] != 128) both.data[i] = right.data[i];
  TagDetector detector;
  Features8d corners;
  EXPECT_TRUE(detector.detect(right, 0, corners));
  EXPECT_FALSE(detector.detect(both, 0, corners));
}

TEST(CameraDetector, OutOfViewTooSmallOrEmptyGivesNoFeatures) {
  TagRenderer renderer(kCamera);
  for (float decimate : {1.0f, 2.0f, 4.0f}) {
    TagDetectorConfig config;
    config.quad_decimate = decimate;
    TagDetector detector(config);
    Features8d corners;
    EXPECT_FALSE(detector.detect(renderer.render(tagPose({0.5, 0, 0.2})), 0, corners));  // out of view
    EXPECT_FALSE(detector.detect(renderer.render(tagPose({0, 0, -0.2})), 0, corners));  // behind
    EXPECT_FALSE(detector.detect(renderer.render(tagPose({0, 0, 10.0})), 0, corners));  // 4 px wide
    EXPECT_FALSE(detector.detect(GrayImage{}, 0, corners));                            // empty
    EXPECT_FALSE(detector.detect(GrayImage(1920, 1080, 0), 0, corners));               // black
    EXPECT_FALSE(detector.detect(GrayImage(8, 8, 200), 0, corners));                   // tiny
    GrayImage malformed(100, 100);
    malformed.data.resize(50);
    EXPECT_THROW(detector.detect(malformed, 0, corners), std::invalid_argument);
  }
}

// Sliding the tag across each image edge (and shrinking it, at 5 m it is 8 px wide): every
// detection is either refused or right.
TEST(CameraDetector, TagPartlyOutOfTheImageOrTinyGivesFalseOrCorrectCorners) {
  TagRenderer renderer(kCamera);
  for (float decimate : {1.0f, 2.0f, 4.0f}) {
    TagDetectorConfig config;
    config.quad_decimate = decimate;
    TagDetector detector(config);
    int detected = 0, refused = 0;
    double worst_px = 0;
    auto check = [&](const Eigen::Isometry3d& pose, const std::string& what) {
      Features8d ideal, found;
      projectTagCorners(kCamera, pose, kTagSize_m, ideal);
      if (!detector.detect(renderer.render(pose), 0, found)) {
        ++refused;
        return;
      }
      ++detected;
      const double e = (found - ideal).reshaped(2, 4).colwise().norm().maxCoeff();
      worst_px = std::max(worst_px, e);
      // Right: within 0.6 px, or 10 % of the side for a tag of a few pixels (≈ 0.6 px at 8 px wide).
      const double side_px = (corner(ideal, 1) - corner(ideal, 0)).norm();
      EXPECT_LT(e, std::max(0.6, 0.1 * side_px)) << what << ", decimate " << decimate;
    };
    // At 0.12 m the black square is 349 px wide and the white ring 437 px: the centre moves from
    // 250 px inside an edge to 40 px beyond it.
    const double depth_m = 0.12, to_m = depth_m / kCamera.fx_px;
    for (const double inplane : {0.0, deg(30)}) {
      for (double d = -250; d <= 40; d += 10) {
        check(tagPose({(960 + d) * to_m, 0, depth_m}, inplane), "right edge, d = " + std::to_string(d));
        check(tagPose({-(960 + d) * to_m, 0, depth_m}, inplane), "left edge, d = " + std::to_string(d));
        check(tagPose({0, (540 + d) * to_m, depth_m}, inplane), "bottom edge, d = " + std::to_string(d));
        check(tagPose({0, -(540 + d) * to_m, depth_m}, inplane), "top edge, d = " + std::to_string(d));
      }
    }
    for (double z = 1.0; z <= 6.0; z += 0.25) check(tagPose({0.01, 0.005, z}, deg(10)), "z = " + std::to_string(z));
    std::printf("decimate %.0f: %d detections (worst corner error %.3f px), %d refused\n", decimate, detected,
                worst_px, refused);
    EXPECT_GT(detected, 0);
    EXPECT_GT(refused, 0);
  }
}

TEST(CameraRenderer, PixelNoiseHasTheRequestedSigmaAndIsSeeded) {
  TagRendererConfig config;
  config.noise_sigma_levels = 3;
  config.noise_seed = 11;
  TagRenderer a(kCamera, config), b(kCamera, config);
  const GrayImage& image = a.render(tagPose({0, 0, -1}));  // background only
  double sum = 0, sum2 = 0;
  for (const std::uint8_t p : image.data) sum += p, sum2 += double(p) * p;
  const double n = static_cast<double>(image.data.size());
  const double mean = sum / n, sigma = std::sqrt(sum2 / n - mean * mean);
  EXPECT_NEAR(mean, 128, 0.02);
  EXPECT_NEAR(sigma, std::sqrt(9 + 1.0 / 12), 0.02);  // rounded to whole levels: σ² + 1/12
  EXPECT_EQ(b.render(tagPose({0, 0, -1})).data, image.data);  // same seed, same frames
  EXPECT_NE(b.render(tagPose({0, 0, -1})).data, image.data);  // the next frame draws new noise
}

TEST(CameraDetector, BlurAndNoiseOptionsStillDetectAccurately) {
  TagRendererConfig config;
  config.blur_sigma_px = 0.8;
  config.noise_sigma_levels = 3;
  config.noise_seed = 7;
  TagRenderer noisy(kCamera, config), again(kCamera, config);
  const Eigen::Isometry3d pose = tagPose({0.01, 0.005, 0.15}, deg(20), deg(10));
  const GrayImage& image = noisy.render(pose);
  EXPECT_EQ(again.render(pose).data, image.data);  // seeded noise: deterministic
  Features8d ideal;
  ASSERT_TRUE(projectTagCorners(kCamera, pose, kTagSize_m, ideal));
  for (float decimate : {1.0f, 2.0f, 4.0f}) {
    TagDetectorConfig dc;
    dc.quad_decimate = decimate;
    TagDetector detector(dc);
    Features8d found;
    ASSERT_TRUE(detector.detect(image, 0, found)) << "decimate " << decimate;
    const double mean_px = (found - ideal).reshaped(2, 4).colwise().norm().mean();
    std::printf("blur 0.8 px + noise 3 levels, decimate %.0f: mean corner error %.3f px\n", decimate, mean_px);
    EXPECT_LT(mean_px, 0.3) << "decimate " << decimate;
  }
}

// ---------------------------------------------------------------------------------------------
// Sensor model: an image integrated over an exposure, pixel noise in a window

// A tag sliding along the image's u axis at `speed_mps` (camera frame), turned 10° in-plane: the
// pose at time t_s (0 at the exposure's middle).
Eigen::Isometry3d slidingTag(double t_s, double speed_mps = 0.5, double depth_m = kDesiredDepth_m) {
  return tagPose({0.002 + speed_mps * t_s, -0.001, depth_m}, deg(10));
}

// The midpoints of n equal slices of [−exposure/2, exposure/2].
std::vector<Eigen::Isometry3d> slidingExposure(double exposure_s, int n, double speed_mps = 0.5) {
  std::vector<Eigen::Isometry3d> poses;
  for (int i = 0; i < n; ++i) poses.push_back(slidingTag(-exposure_s / 2 + (i + 0.5) * exposure_s / n, speed_mps));
  return poses;
}

TEST(CameraRenderer, AnExposureOfOnePoseOrOfOneRepeatedPoseIsTheInstantaneousImageToTheBit) {
  for (const NamedPose& pose : accuracyPoses()) {
    TagRenderer today(kCamera), exposed(kCamera), repeated(kCamera);
    const std::vector<std::uint8_t> expected = today.render(pose.cam_T_tag).data;
    EXPECT_EQ(exposed.render(std::vector<Eigen::Isometry3d>{pose.cam_T_tag}).data, expected) << pose.name;
    // The mean of 7 identical images is the image: round((7 p + 3) / 7) = p.
    EXPECT_EQ(repeated.render(std::vector<Eigen::Isometry3d>(7, pose.cam_T_tag)).data, expected) << pose.name;
    EXPECT_EQ(exposed.lastRegion().x0, today.lastRegion().x0) << pose.name;
    EXPECT_EQ(exposed.lastRegion().y1, today.lastRegion().y1) << pose.name;
  }
}

TEST(CameraRenderer, AnExposureIsTheRoundedMeanOfItsPosesImages) {
  // Each pixel is round(Σ pᵢ / n) of the poses' own images, rendered apart, over the whole image.
  const std::vector<Eigen::Isometry3d> poses = slidingExposure(0.02, 5);
  std::vector<std::vector<std::uint8_t>> images;
  for (const Eigen::Isometry3d& pose : poses) images.push_back(TagRenderer(kCamera).render(pose).data);
  TagRenderer renderer(kCamera);
  const GrayImage& mean = renderer.render(poses);
  std::size_t differ = 0, blurred = 0;
  for (std::size_t i = 0; i < mean.data.size(); ++i) {
    int sum = 0;
    for (const auto& image : images) sum += image[i];
    differ += mean.data[i] != (sum + 2) / 5;
    blurred += images.front()[i] != images.back()[i];
  }
  EXPECT_EQ(differ, 0u);
  EXPECT_GT(blurred, 10000u) << "the poses' images differ: the exposure blurs";
  // The region is the union of the poses' regions.
  TagRenderer first(kCamera), last(kCamera);
  first.render(poses.front());
  last.render(poses.back());
  EXPECT_EQ(renderer.lastRegion().x0, first.lastRegion().x0);
  EXPECT_EQ(renderer.lastRegion().x1, last.lastRegion().x1);
}

TEST(CameraRenderer, AnExposureOrWindowNoiseLeavesNothingBehindForTheNextFrame) {
  // The incremental clearing after an exposure (its union of regions) and after noise in a
  // window larger than the tag's region: the next frame, single pose or exposure, is a fresh
  // renderer's to the bit.
  const Eigen::Isometry3d elsewhere = tagPose({-0.02, 0.01, 0.12}, deg(-40), deg(10));
  const std::vector<Eigen::Isometry3d> exposure = slidingExposure(0.03, 9);
  const std::vector<Eigen::Isometry3d> other = slidingExposure(0.01, 4, -0.8);
  TagRenderer renderer(kCamera);
  renderer.render(exposure);
  EXPECT_EQ(renderer.render(elsewhere).data, TagRenderer(kCamera).render(elsewhere).data) << "after an exposure";
  renderer.render(exposure);
  EXPECT_EQ(renderer.render(other).data, TagRenderer(kCamera).render(other).data) << "an exposure after an exposure";
  const TagRenderer::Rect r = renderer.lastRegion();
  renderer.addNoise({r.x0 - 40, r.y0 - 40, r.x1 + 40, r.y1 + 40}, 5, 1);
  EXPECT_EQ(renderer.render(elsewhere).data, TagRenderer(kCamera).render(elsewhere).data) << "after window noise";
  renderer.addNoise({0, 0, 1920, 1080}, 3, 2);
  EXPECT_EQ(renderer.render(exposure).data, TagRenderer(kCamera).render(exposure).data) << "after noise everywhere";
  // The tag out of view after noise: the plain background.
  renderer.addNoise({100, 100, 900, 700}, 3, 3);
  EXPECT_EQ(renderer.render(tagPose({0, 0, -0.1})).data, GrayImage(1920, 1080, 128).data);
  EXPECT_THROW(renderer.render(std::vector<Eigen::Isometry3d>{}), std::invalid_argument);
  EXPECT_THROW(renderer.render(std::vector<Eigen::Isometry3d>(TagRenderer::kMaxExposureSamples + 1, elsewhere)),
               std::invalid_argument);
  EXPECT_THROW(renderer.addNoise(r, -1, 0), std::invalid_argument);
}

TEST(CameraRenderer, WindowNoiseStaysInItsWindowHasTheRequestedSigmaAndIsSeeded) {
  TagRenderer a(kCamera), b(kCamera);
  const Eigen::Isometry3d away = tagPose({0, 0, -1});  // background only
  const TagRenderer::Rect window{300, 200, 1100, 900};
  a.render(away);
  a.addNoise(window, 3, 11);
  const GrayImage& image = a.image();
  double sum = 0, sum2 = 0, n = 0;
  int outside_changed = 0;
  for (int y = 0; y < image.height; ++y)
    for (int x = 0; x < image.width; ++x) {
      const int p = image.at(x, y);
      if (x >= window.x0 && x < window.x1 && y >= window.y0 && y < window.y1) {
        sum += p, sum2 += double(p) * p, ++n;
      } else {
        outside_changed += p != 128;
      }
    }
  EXPECT_EQ(outside_changed, 0);
  const double mean = sum / n, sigma = std::sqrt(sum2 / n - mean * mean);
  EXPECT_NEAR(mean, 128, 0.03);
  EXPECT_NEAR(sigma, std::sqrt(9 + 1.0 / 12), 0.03);  // rounded to whole levels: σ² + 1/12
  b.render(away);
  b.addNoise(window, 3, 11);
  EXPECT_EQ(b.image().data, image.data);  // the same seed, the same noise
  b.render(away);
  b.addNoise(window, 3, 12);
  EXPECT_NE(b.image().data, image.data);
  EXPECT_EQ(a.lastRegion().empty(), true) << "the tag's region, not the noise's";
}

TEST(CameraDetector, AnExposureGivesTheCornersAtItsMiddle) {
  // The tag crosses the image at Z* with the camera still (0.1 m/s: the belt's speed, 12 px over
  // an 8 ms exposure; 0.15 m/s: 18 px). The integrated image's corners are those of the
  // exposure's middle, not of its start or end (half the motion from either), within a fraction
  // of a pixel, with one pose per pixel of motion (RenderedCamera's automatic count) and with 32.
  // (Printed, not held to anything: 2 poses 6 px apart, two images libapriltag may choose from.)
  TagDetector detector;
  const double exposure_s = 0.008;
  for (const double speed_mps : {0.1, 0.15}) {
    Features8d middle, start, end;
    ASSERT_TRUE(projectTagCorners(kCamera, slidingTag(0, speed_mps), kTagSize_m, middle));
    ASSERT_TRUE(projectTagCorners(kCamera, slidingTag(-exposure_s / 2, speed_mps), kTagSize_m, start));
    ASSERT_TRUE(projectTagCorners(kCamera, slidingTag(exposure_s / 2, speed_mps), kTagSize_m, end));
    const double motion_px = (end - start).reshaped(2, 4).colwise().norm().maxCoeff();
    for (const int n : {2, static_cast<int>(std::ceil(motion_px)), 32}) {
      TagRenderer renderer(kCamera);
      Features8d found;
      const bool detected = detector.detect(renderer.render(slidingExposure(exposure_s, n, speed_mps)), 0, found);
      auto farthest = [&](const Features8d& s) { return (found - s).reshaped(2, 4).colwise().norm().maxCoeff(); };
      if (detected)
        std::printf("exposure 8 ms, %.2f m/s (%.1f px of motion), %d poses: corners at most %.3f px from the middle's "
                    "projection, %.2f px from the start's, %.2f px from the end's\n",
                    speed_mps, motion_px, n, farthest(middle), farthest(start), farthest(end));
      if (n == 2) continue;
      ASSERT_TRUE(detected) << speed_mps << " m/s, " << n << " poses";
      EXPECT_LT(farthest(middle), 0.5) << speed_mps << " m/s, " << n << " poses";
      EXPECT_GT(farthest(start), motion_px / 2 - 0.5) << speed_mps << " m/s, " << n << " poses";
      EXPECT_GT(farthest(end), motion_px / 2 - 0.5) << speed_mps << " m/s, " << n << " poses";
    }
  }
}

TEST(CameraDetector, RejectsBadConfigurationAndCanBeMoved) {
  TagDetectorConfig c;
  c.quad_decimate = 0.5f;
  EXPECT_THROW(TagDetector{c}, std::invalid_argument);
  c = {};
  c.nthreads = 0;
  EXPECT_THROW(TagDetector{c}, std::invalid_argument);
  TagDetector a;
  TagDetector b(std::move(a));
  TagDetector d;
  d = std::move(b);
  TagRenderer renderer(kCamera);
  Features8d corners;
  EXPECT_TRUE(d.detect(renderer.render(tagPose({0, 0, 0.2})), 0, corners));
}

}  // namespace
}  // namespace ilvs::sim
