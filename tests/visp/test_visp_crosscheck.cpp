// ViSP (Inria's Visual Servoing Platform) as an independent witness of the vision and control side,
// as scikit-learn is of the EM and canmatrix of the DBC: our interaction matrix, its pseudo-inverse,
// the firmware's plain IBVS command and closed loop, and the tag detection against ViSP's own.
// docs/visp.md gives the figures these tests print.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <random>

#include <visp3/core/vpCameraParameters.h>
#include <visp3/core/vpHomogeneousMatrix.h>
#include <visp3/core/vpImage.h>
#include <visp3/core/vpMatrix.h>
#include <visp3/detection/vpDetectorAprilTag.h>
#include <visp3/visual_features/vpFeaturePoint.h>

#include "ilvs/control_law.hpp"
#include "ilvs/controller.hpp"
#include "ilvs/interaction.hpp"
#include "kinematic_loop.hpp"
#include "model/default_model.hpp"
#include "tag_detector.hpp"
#include "tag_projection.hpp"
#include "tag_renderer.hpp"
#include "visp_controller.hpp"

namespace ilvs {
namespace {

using sim::Features8d;
using sim::Twist6d;
using Matrix86d = Eigen::Matrix<double, 8, 6>;
using Matrix68d = Eigen::Matrix<double, 6, 8>;

const GeometryTables& geometry() { return *defaultModel().geometry; }

CameraIntrinsicsT<double> pandaCamera() {
  const auto& c = geometry().camera;
  return {c.fx_px, c.fy_px, c.cx_px, c.cy_px, c.width_px, c.height_px};
}

// The project's camera has square pixels (fx = fy = 1396.81 px, a 69° horizontal field of view on
// 1920 × 1080): pixel and normalized coordinates differ by one scale, so the firmware's law (least
// squares in pixels, the paper's) and ViSP's (in normalized coordinates) are the same law. A camera
// with fx ≠ fy weighs the two image axes differently in the two: this one, fy from the vertical
// field of view 42° instead (1406.75 px), shows by how much.
CameraIntrinsicsT<double> anisotropicCamera() {
  CameraIntrinsicsT<double> c = pandaCamera();
  c.fy_px = 540.0 / std::tan(21.0 * M_PI / 180.0);
  return c;
}

Features8d desiredPx(const CameraIntrinsicsT<double>& camera) {
  return centredTagFeaturesPx<double>(geometry().tag_size_m, geometry().depth_m, camera);
}

// Random corner sets about s*: within ±`spread_px` per coordinate.
std::vector<Features8d> featureSets(const CameraIntrinsicsT<double>& camera, double spread_px, int count, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> d(-spread_px, spread_px);
  std::vector<Features8d> sets;
  for (int n = 0; n < count; ++n) {
    Features8d s = desiredPx(camera);
    for (int i = 0; i < 8; ++i) s(i) += d(rng);
    sets.push_back(s);
  }
  return sets;
}

// ViSP's L of the 4 points (vpFeaturePoint::interaction(), normalized coordinates) times the
// intrinsics: the pixel interaction matrix.
Matrix86d vispInteractionPx(const Features8d& s_px, double depth_m, const CameraIntrinsicsT<double>& camera) {
  Matrix86d l;
  for (int i = 0; i < 4; ++i) {
    vpFeaturePoint p;
    p.buildFrom((s_px(2 * i) - camera.cx_px) / camera.fx_px, (s_px(2 * i + 1) - camera.cy_px) / camera.fy_px, depth_m);
    const vpMatrix li = p.interaction();
    for (int c = 0; c < 6; ++c) {
      l(2 * i, c) = camera.fx_px * li[0][static_cast<unsigned>(c)];
      l(2 * i + 1, c) = camera.fy_px * li[1][static_cast<unsigned>(c)];
    }
  }
  return l;
}

Matrix68d vispPseudoInverse(const Matrix86d& l) {
  vpMatrix m(8, 6);
  for (int r = 0; r < 8; ++r)
    for (int c = 0; c < 6; ++c) m[static_cast<unsigned>(r)][static_cast<unsigned>(c)] = l(r, c);
  const vpMatrix p = m.pseudoInverse();
  Matrix68d out;
  for (int r = 0; r < 6; ++r)
    for (int c = 0; c < 8; ++c) out(r, c) = p[static_cast<unsigned>(r)][static_cast<unsigned>(c)];
  return out;
}

// Largest |a − b| relative to b's largest entry.
template <typename A, typename B> double relativeGap(const A& a, const B& b) {
  return (a - b).cwiseAbs().maxCoeff() / b.cwiseAbs().maxCoeff();
}

TEST(VispCrossCheck, InteractionMatrixAndPseudoInverseAreViSPs) {
  const CameraIntrinsicsT<double> camera = pandaCamera();
  const CameraIntrinsicsT<float> camera_f{float(camera.fx_px), float(camera.fy_px), float(camera.cx_px),
                                          float(camera.cy_px), camera.width_px, camera.height_px};
  const double z = geometry().depth_m;
  double worst_l = 0, worst_pinv = 0, worst_l_float = 0, worst_pinv_float = 0;
  for (const double spread : {3.0, 300.0}) {  // near s*, and far from it
    for (const Features8d& s : featureSets(camera, spread, 100, 3)) {
      const Matrix86d visp_l = vispInteractionPx(s, z, camera);
      const Matrix68d visp_pinv = vispPseudoInverse(visp_l);
      const Matrix86d ours = interactionMatrixPx<double>(s, z, camera);
      InteractionPinvT<double> ours_pinv;
      ASSERT_TRUE(pseudoInverse<double>(ours, ours_pinv));
      worst_l = std::max(worst_l, relativeGap(ours, visp_l));
      worst_pinv = std::max(worst_pinv, relativeGap(ours_pinv, visp_pinv));
      // The firmware's scalar, float: L at a set (ILVS+'s camera model computes it in the loop), and
      // L̂⁺ as the firmware holds it, computed in double offline and stored as float (a float
      // pseudo-inverse through LᵀL would lose 5 % of the largest entry far from s*: none is computed).
      const InteractionMatrixT<float> ours_f = interactionMatrixPx<float>(s.cast<float>(), float(z), camera_f);
      worst_l_float = std::max(worst_l_float, relativeGap(ours_f.cast<double>(), visp_l));
      worst_pinv_float = std::max(worst_pinv_float, relativeGap(ours_pinv.cast<float>().cast<double>(), visp_pinv));
    }
  }
  std::printf("L: %.2e (double), %.2e (float); L+: %.2e (double), %.2e (float)\n", worst_l, worst_l_float, worst_pinv,
              worst_pinv_float);
  EXPECT_LT(worst_l, 1e-13);
  EXPECT_LT(worst_pinv, 1e-10);
  EXPECT_LT(worst_l_float, 1e-6);  // float's ε is 6e-8: a few roundings
  EXPECT_LT(worst_pinv_float, 1e-6);
}

// The firmware's plain IBVS (eq. 1, the law of every compensation mode with ρ̂ = 0) for one set.
Twist6d firmwareCommand(const GeometryTables& tables, const Features8d& s_px, double lambda) {
  ModelView geometry_only;
  geometry_only.geometry = &tables;
  LawConfig ibvs;
  ibvs.mode = CompensationMode::kNone;
  ibvs.lambda = Scalar(lambda);
  LawState state;
  return computeLaw(s_px.cast<Scalar>(), geometry_only, ibvs, state, Scalar(1.0 / 500), false).velocity.cast<double>();
}

// The firmware's tables (float) for `camera`, s* = `desired` (default: the tag centred at Z*).
GeometryTables tablesFor(const CameraIntrinsicsT<double>& camera, double lambda, const Features8d* desired = nullptr) {
  GeometryTablesT<double> d{};
  EXPECT_TRUE(makeGeometryTables<double>(camera, desired != nullptr ? *desired : desiredPx(camera), geometry().depth_m,
                                         lambda, geometry().tag_size_m, d));
  GeometryTables t{};
  t.camera = {Scalar(camera.fx_px), Scalar(camera.fy_px), Scalar(camera.cx_px), Scalar(camera.cy_px), camera.width_px,
              camera.height_px};
  for (int i = 0; i < 8; ++i) t.desired_px[i] = Scalar(d.desired_px[i]);
  t.depth_m = Scalar(d.depth_m);
  t.tag_size_m = Scalar(d.tag_size_m);
  t.lambda = Scalar(lambda);
  for (int r = 0; r < 6; ++r)
    for (int c = 0; c < 8; ++c) t.lplus[r][c] = Scalar(d.lplus[r][c]);
  return t;
}

// The firmware's command against a double-precision one, in units of float rounding: per axis,
// |Δvᵢ| / (λ Σⱼ |L̂⁺ᵢⱼ| (|sⱼ| + |s*ⱼ|) · 2⁻²⁴). The corners are rounded to float before e = s − s*
// (hundreds of pixels each, whatever e is), then 8 products summed: a few units. The worst over the axes.
double floatRoundings(const GeometryTables& tables, const Features8d& s_px, double lambda, const Twist6d& firmware,
                      const Twist6d& reference) {
  double worst = 0;
  for (int i = 0; i < 6; ++i) {
    double scale = 0;
    for (int j = 0; j < 8; ++j) scale += std::abs(double(tables.lplus[i][j])) * (std::abs(s_px(j)) + std::abs(double(tables.desired_px[j])));
    scale *= lambda * std::ldexp(1.0, -24);
    if (scale > 0) worst = std::max(worst, std::abs(firmware(i) - reference(i)) / scale);
  }
  return worst;
}

std::unique_ptr<sim::VispServo> vispServoFor(const GeometryTables& tables, double lambda) {
  return sim::makeVispServo(sim::vispServoConfig(tables, {lambda, lambda, 0}));
}

TEST(VispCrossCheck, PlainIbvsCommandIsVpServos) {
  const CameraIntrinsicsT<double> camera = pandaCamera();
  ASSERT_EQ(camera.fx_px, camera.fy_px) << "square pixels: the same law in both metrics";
  const GeometryTables tables = tablesFor(camera, 2);
  const auto servo = vispServoFor(tables, 2);
  double worst = 0;
  for (const double spread : {3.0, 300.0}) {
    for (const Features8d& s : featureSets(camera, spread, 100, 5)) {
      const Twist6d visp = servo->command(s);
      worst = std::max(worst, floatRoundings(tables, s, 2, firmwareCommand(tables, s, 2), visp));
      ASSERT_DOUBLE_EQ(servo->lastGain(), 2.0);
    }
  }
  std::printf("firmware (float) against vpServo, largest gap %.1f float roundings\n", worst);
  EXPECT_LT(worst, 16);
}

TEST(VispCrossCheck, FeaturesInPixelsAndViSPsNormalizedCoordinatesWeighTheAxesDifferently) {
  // fx = 1396.81, fy = 1406.75 px. vpServo minimizes the error in normalized coordinates, the
  // firmware (the paper's law) in pixels: ViSP's command is ours computed with a camera of unit
  // focal lengths (the same code, normalized coordinates in), to float precision; against the
  // pixel law it differs by the 0.7 % anisotropy's share.
  const CameraIntrinsicsT<double> camera = anisotropicCamera();
  const GeometryTables pixel_tables = tablesFor(camera, 2);
  const CameraIntrinsicsT<double> unit{1, 1, 0, 0, camera.width_px, camera.height_px};
  const auto normalized = [&](const Features8d& s_px) {
    Features8d s_n;
    for (int i = 0; i < 4; ++i) {
      s_n(2 * i) = (s_px(2 * i) - camera.cx_px) / camera.fx_px;
      s_n(2 * i + 1) = (s_px(2 * i + 1) - camera.cy_px) / camera.fy_px;
    }
    return s_n;
  };
  const Features8d desired_n = normalized(desiredPx(camera));  // the unit camera's s*: the Panda's, normalized
  const GeometryTables normalized_tables = tablesFor(unit, 2, &desired_n);
  const auto servo = vispServoFor(pixel_tables, 2);
  double worst_normalized = 0, worst_pixel = 0;
  for (const double spread : {3.0, 300.0}) {
    for (const Features8d& s : featureSets(camera, spread, 100, 7)) {
      const Features8d s_n = normalized(s);
      const Twist6d visp = servo->command(s);
      worst_normalized = std::max(worst_normalized,
                                  floatRoundings(normalized_tables, s_n, 2, firmwareCommand(normalized_tables, s_n, 2), visp));
      worst_pixel = std::max(worst_pixel, relativeGap(firmwareCommand(pixel_tables, s, 2), visp));
    }
  }
  std::printf("fx != fy: vpServo against the firmware in normalized coordinates %.1f float roundings; "
              "in pixels %.2e of the command\n", worst_normalized, worst_pixel);
  EXPECT_LT(worst_normalized, 16);
  EXPECT_GT(worst_pixel, 1e-3) << "fx ≠ fy: the two metrics must differ, or this test compares nothing";
  EXPECT_LT(worst_pixel, 0.02);
}

// Closed loop on the kinematic camera: the same start, the same belt, the firmware's controller
// (plain IBVS) against ViSP's law behind the same output stage. Largest corner gap, twist gap and
// image error over the run.
struct LoopGap {
  std::size_t steps = 0;
  double corner_px = 0, twist = 0, largest_error_px = 0;
  bool kept_in_view = true;
  ControllerState last_state = ControllerState::kBoot;
};

LoopGap closedLoopGap(const CameraIntrinsicsT<double>& camera, double lambda) {
  const GeometryTables tables = tablesFor(camera, lambda);
  ModelView model = defaultModel();
  model.geometry = &tables;
  model.gmr = GmrView{};
  model.crc32 = modelCrc(model);
  sim::KinematicCameraConfig plant_config;
  plant_config.camera = camera;
  plant_config.tag_size_m = geometry().tag_size_m;
  plant_config.conveyor.speed_mps = 0.1;
  plant_config.conveyor.ramp_s = 1.0;
  const auto run = [&](const sim::Policy& policy) {
    sim::KinematicCameraSim plant(plant_config);
    plant.reset(sim::Vec3(0.01, -0.008, geometry().depth_m + 0.02),
                sim::KinematicCameraSim::lookingDown() * Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitZ()).toRotationMatrix());
    sim::LoopConfig loop;
    loop.duration_s = 6;
    return sim::runLoop(plant, tables, loop, policy);
  };
  Controller controller;
  ControllerConfig config;
  config.rate_hz = 500;
  config.mode = CompensationMode::kNone;
  config.lambda = Scalar(lambda);
  config.start_enabled = true;
  LoopGap gap;
  EXPECT_EQ(controller.init(model, config), ModelCheck::kOk);
  // Its boot step (kBoot → kWaitingForFeatures) before the loop: ViSP's law acts on the first set,
  // and so must the firmware, or the runs differ by a frame from the start.
  EXPECT_EQ(controller.step(0, ControllerInputs{}).status.state, ControllerState::kWaitingForFeatures);
  const auto firmware = run(sim::controllerPolicy(controller));
  const auto visp = run(sim::vispPolicy(vispServoFor(tables, lambda), 500));
  EXPECT_EQ(firmware.size(), visp.size());
  gap.steps = std::min(firmware.size(), visp.size());
  for (std::size_t k = 0; k < gap.steps; ++k) {
    gap.kept_in_view = gap.kept_in_view && firmware[k].visible && visp[k].visible;
    gap.corner_px = std::max(gap.corner_px, (firmware[k].s_px - visp[k].s_px).cwiseAbs().maxCoeff());
    gap.twist = std::max(gap.twist, (firmware[k].twist - visp[k].twist).cwiseAbs().maxCoeff());
    gap.largest_error_px = std::max(gap.largest_error_px, firmware[k].error_rms_px);
  }
  if (!firmware.empty()) gap.last_state = firmware.back().state;
  return gap;
}

TEST(VispCrossCheck, ClosedLoopTrajectoryIsVpServos) {
  const LoopGap gap = closedLoopGap(pandaCamera(), 5);
  std::printf("closed loop, %zu steps: largest corner gap %.2e px (error up to %.0f px), twist gap %.2e\n", gap.steps,
              gap.corner_px, gap.largest_error_px, gap.twist);
  EXPECT_TRUE(gap.kept_in_view);
  EXPECT_GT(gap.largest_error_px, 50) << "the start must be far from s*";
  EXPECT_LT(gap.corner_px, 1e-2);
  EXPECT_LT(gap.twist, 1e-4);  // of twists up to 0.4 m/s, rad/s
  EXPECT_EQ(gap.last_state, ControllerState::kServoing);
}

TEST(VispCrossCheck, ClosedLoopWithFxNotFyIsVpServosToo) {
  // fx ≠ fy: the two laws differ for random corner sets (above); in a loop the error comes from the
  // camera's rigid motion, close to L̂'s range, where both least squares give the same twist: the
  // trajectories still agree to float precision.
  const LoopGap gap = closedLoopGap(anisotropicCamera(), 5);
  std::printf("closed loop, fx != fy, %zu steps: largest corner gap %.2e px (error up to %.0f px), twist gap %.2e\n",
              gap.steps, gap.corner_px, gap.largest_error_px, gap.twist);
  EXPECT_TRUE(gap.kept_in_view);
  EXPECT_LT(gap.corner_px, 1e-2);
  EXPECT_LT(gap.twist, 1e-4);
}

TEST(VispCrossCheck, NonFiniteCornersBringTheViSPControllerToRest) {
  const sim::Policy policy = sim::vispPolicy(vispServoFor(geometry(), 2), 500);
  FeatureSet set{};
  const Features8d off = desiredPx(pandaCamera()) + Features8d::Constant(40);
  for (int i = 0; i < 8; ++i) set.corners_px[i] = float(off(i));
  ControllerState state = ControllerState::kBoot;
  Twist6d twist = policy(0, &set, &state);
  for (int k = 1; k < 100; ++k) twist = policy(std::uint64_t(k) * 2000, nullptr, &state);
  EXPECT_EQ(state, ControllerState::kServoing);
  EXPECT_GT(twist.norm(), 1e-3);
  set.corners_px[3] = std::numeric_limits<float>::quiet_NaN();
  twist = policy(200000, &set, &state);
  EXPECT_EQ(state, ControllerState::kSafeStop);
  for (int k = 101; k < 400; ++k) twist = policy(std::uint64_t(k) * 2000, nullptr, &state);
  EXPECT_TRUE(twist.allFinite());
  EXPECT_EQ(twist.norm(), 0.0) << "at rest through the output stage";
  for (int i = 0; i < 8; ++i) set.corners_px[i] = float(off(i));
  policy(800000, &set, &state);
  EXPECT_EQ(state, ControllerState::kServoing) << "a good set resumes";
}

// Our rendered tags through ViSP's detector (vpDetectorAprilTag, tag36h11) and through ours
// (libapriltag): the same corners, and ViSP's pose gives the depth we rendered.
TEST(VispCrossCheck, RenderedTagsDetectedByViSPAtOurCornersAndDepth) {
  const CameraIntrinsicsT<double> camera = pandaCamera();
  sim::TagRendererConfig render;
  render.tag_size_m = geometry().tag_size_m;
  sim::TagRenderer renderer(camera, render);
  sim::TagDetector ours;  // the scenarios' settings: decimate 2, refined edges
  vpDetectorAprilTag visp(vpDetectorAprilTag::TAG_36h11);
  visp.setAprilTagQuadDecimate(ours.config().quad_decimate);
  visp.setAprilTagNbThreads(1);
  vpCameraParameters visp_camera;
  visp_camera.initPersProjWithoutDistortion(camera.fx_px, camera.fy_px, camera.cx_px, camera.cy_px);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> lateral(-0.01, 0.01), height(0.0, 0.05), angle(-0.5, 0.5), tilt(-0.14, 0.14);
  double worst_corner = 0, worst_ours_truth = 0, worst_depth = 0;
  int poses = 0;
  for (int n = 0; n < 40; ++n) {
    Eigen::Isometry3d cam_T_tag = Eigen::Isometry3d::Identity();
    // The tag faces the camera (its z axis against the optical axis, as on the belt), turned and tilted.
    cam_T_tag.linear() = (Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()) * Eigen::AngleAxisd(angle(rng), Eigen::Vector3d::UnitZ()) *
                          Eigen::AngleAxisd(tilt(rng), Eigen::Vector3d::UnitX()) *
                          Eigen::AngleAxisd(tilt(rng), Eigen::Vector3d::UnitY()))
                             .toRotationMatrix();
    cam_T_tag.translation() = Eigen::Vector3d(lateral(rng), lateral(rng), geometry().depth_m + height(rng));
    Features8d truth;
    if (!sim::projectTagCorners(camera, cam_T_tag, render.tag_size_m, truth)) continue;
    const sim::GrayImage& image = renderer.render(cam_T_tag);
    Features8d ours_px;
    ASSERT_TRUE(ours.detect(image, render.tag_id, ours_px)) << "pose " << n;
    vpImage<unsigned char> frame(static_cast<unsigned>(image.height), static_cast<unsigned>(image.width));
    for (int y = 0; y < image.height; ++y) std::copy(image.row(y), image.row(y) + image.width, frame[y]);
    std::vector<vpHomogeneousMatrix> poses_of_tags;
    ASSERT_TRUE(visp.detect(frame, render.tag_size_m, visp_camera, poses_of_tags)) << "pose " << n;
    ASSERT_EQ(visp.getNbObjects(), 1u);
    ASSERT_EQ(visp.getTagsId().front(), render.tag_id);
    const std::vector<vpImagePoint> corners = visp.getPolygon(0);
    ASSERT_EQ(corners.size(), 4u);
    for (int i = 0; i < 4; ++i) {  // vpImagePoint is (row, column); the corners in libapriltag's order
      worst_corner = std::max({worst_corner, std::abs(corners[static_cast<std::size_t>(i)].get_u() - ours_px(2 * i)),
                               std::abs(corners[static_cast<std::size_t>(i)].get_v() - ours_px(2 * i + 1))});
    }
    worst_ours_truth = std::max(worst_ours_truth, (ours_px - truth).cwiseAbs().maxCoeff());
    worst_depth = std::max(worst_depth, std::abs(poses_of_tags.front()[2][3] - cam_T_tag.translation().z()));
    ++poses;
  }
  std::printf("%d poses: ViSP's corners against ours %.2e px (ours against the projection %.3f px); "
              "ViSP's depth against the rendered %.3f mm\n", poses, worst_corner, worst_ours_truth, 1e3 * worst_depth);
  EXPECT_GE(poses, 30);
  EXPECT_LT(worst_corner, 0.05);
  EXPECT_LT(worst_depth, 0.5e-3);
}

}  // namespace
}  // namespace ilvs
