// bench-camera: cost of the rendered camera path at 1080p (tag 0.03 m at 0.09116 m, 0.2 m for
// rendering), with and without per-pixel noise; detection on the whole image and within the
// rendered region.
#include <benchmark/benchmark.h>

#include <Eigen/Geometry>

#include "tag_detector.hpp"
#include "tag_projection.hpp"
#include "tag_renderer.hpp"

namespace {

using ilvs::sim::Features8d;
using ilvs::sim::TagDetector;
using ilvs::sim::TagDetectorConfig;
using ilvs::sim::TagRenderer;

const ilvs::CameraIntrinsicsT<double> kCamera{1396.808716, 1396.808716, 960.0, 540.0, 1920, 1080};

// Looking straight down at an upright tag (cam x = tag x, cam y = −tag y), slightly tilted and off-centre.
Eigen::Isometry3d pose(double depth_m) {
  Eigen::Isometry3d cam_T_tag = Eigen::Isometry3d::Identity();
  cam_T_tag.linear() = (Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitZ()) *
                        Eigen::AngleAxisd(0.15, Eigen::Vector3d::UnitX()) *
                        Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()))
                           .toRotationMatrix();
  cam_T_tag.translation() = Eigen::Vector3d(0.004, -0.003, depth_m);
  return cam_T_tag;
}

// Noise off/on: a uniform synthetic background is cheap to segment; sensor-like noise (σ = 2 gray
// levels) makes the thresholding and clustering work as on a real image.
ilvs::sim::TagRendererConfig rendererConfig(bool noise) {
  ilvs::sim::TagRendererConfig config;
  if (noise) config.noise_sigma_levels = 2;
  return config;
}

void BM_Render(benchmark::State& state) {
  TagRenderer renderer(kCamera, rendererConfig(state.range(1) != 0));
  const double depth_m = state.range(0) / 1e5;
  int i = 0;
  for (auto _ : state) {
    // Alternate two poses so that every frame repaints (the renderer only touches the tag region).
    Eigen::Isometry3d p = pose(depth_m);
    p.translation().x() += (i++ & 1) * 1e-4;
    benchmark::DoNotOptimize(renderer.render(p).data.data());
  }
}
BENCHMARK(BM_Render)
    ->ArgNames({"depth_1e-5m", "noise"})
    ->ArgsProduct({{9116, 20000}, {0, 1}})
    ->Unit(benchmark::kMillisecond);

void BM_Detect(benchmark::State& state) {
  TagRenderer renderer(kCamera, rendererConfig(state.range(2) != 0));
  const auto& image = renderer.render(pose(0.09116));
  TagDetectorConfig config;
  config.quad_decimate = static_cast<float>(state.range(0));
  config.nthreads = static_cast<int>(state.range(1));
  TagDetector detector(config);
  Features8d corners;
  for (auto _ : state) {
    if (!detector.detect(image, 0, corners)) state.SkipWithError("tag not detected");
    benchmark::DoNotOptimize(corners.data());
  }
}
BENCHMARK(BM_Detect)
    ->ArgNames({"decimate", "threads", "noise"})
    ->ArgsProduct({{1, 2, 4}, {1, 2}, {0, 1}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

void BM_RenderDetect(benchmark::State& state) {
  TagRenderer renderer(kCamera, rendererConfig(state.range(2) != 0));
  TagDetectorConfig config;
  config.quad_decimate = static_cast<float>(state.range(0));
  config.nthreads = static_cast<int>(state.range(1));
  TagDetector detector(config);
  Features8d corners;
  int i = 0;
  for (auto _ : state) {
    Eigen::Isometry3d p = pose(0.09116);
    p.translation().x() += (i++ & 1) * 1e-4;
    if (!detector.detect(renderer.render(p), 0, corners)) state.SkipWithError("tag not detected");
    benchmark::DoNotOptimize(corners.data());
  }
}
BENCHMARK(BM_RenderDetect)
    ->ArgNames({"decimate", "threads", "noise"})
    ->ArgsProduct({{1, 2, 4}, {1, 2}, {0, 1}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// The simulation's path (ArmScene): no noise, detection within the rendered region. The tag where
// the controllers hold it (centred) and nearer the image's top-left corner, where the cut saves most.
void BM_DetectWithinRegion(benchmark::State& state) {
  TagRenderer renderer(kCamera);
  Eigen::Isometry3d p = pose(0.09116);
  p.translation().x() -= state.range(0) * 1e-3;
  p.translation().y() -= state.range(0) * 0.25e-3;
  const auto& image = renderer.render(p);
  const TagRenderer::Rect region = renderer.lastRegion();
  TagDetector detector;
  Features8d corners;
  for (auto _ : state) {
    const bool found = state.range(1) != 0 ? detector.detectWithin(image, region.x1, region.y1, 0, corners)
                                           : detector.detect(image, 0, corners);
    if (!found) state.SkipWithError("tag not detected");
    benchmark::DoNotOptimize(corners.data());
  }
}
BENCHMARK(BM_DetectWithinRegion)
    ->ArgNames({"offset_mm", "within"})
    ->ArgsProduct({{0, 20}, {0, 1}})
    ->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
