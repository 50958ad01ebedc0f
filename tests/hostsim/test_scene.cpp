// The Simbody work cell closed around controllers: scenario files, the conveyor, the oracle's
// tracking, plain IBVS's lag, rendered features, latency and the recorded demonstrations.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "arm_model.hpp"
#include "arm_scene.hpp"
#include "tag_detector.hpp"
#include "tag_projection.hpp"
#include "tag_renderer.hpp"
#include "visp_controller.hpp"
#include "model/default_model.hpp"
#include "scenario.hpp"

namespace ilvs::sim {
namespace {

using ::testing::HasSubstr;

Scenario scenarioFile(const std::string& name) { return readScenario(std::string(ILVS_SCENARIO_DIR) + "/" + name); }

TEST(Conveyor, RampsThenRunsAtConstantSpeedAndJumpsOnDisplacements) {
  ConveyorProfile belt;
  belt.speed_mps = 0.1;
  belt.ramp_s = 1.0;
  belt.direction = Eigen::Vector3d::UnitY();
  belt.start_m = Eigen::Vector3d(0.45, -0.45, 0.4);
  belt.displacements.push_back({5.0, Eigen::Vector3d(0.015, 0.01, 0)});
  EXPECT_DOUBLE_EQ(belt.speedAt(0), 0);
  EXPECT_DOUBLE_EQ(belt.speedAt(0.5), 0.05);
  EXPECT_DOUBLE_EQ(belt.speedAt(3), 0.1);
  EXPECT_NEAR(belt.distanceAt(1.0), 0.05, 1e-12);  // ½·v·T during the ramp
  EXPECT_NEAR(belt.distanceAt(3.0), 0.25, 1e-12);
  // The distance is the integral of the speed.
  double integral = 0;
  for (int i = 0; i < 4000; ++i) integral += belt.speedAt((i + 0.5) * 1e-3) * 1e-3;
  EXPECT_NEAR(integral, belt.distanceAt(4.0), 1e-9);
  EXPECT_NEAR(belt.tagCentreAt(4.999).x(), 0.45, 1e-12);
  EXPECT_NEAR(belt.tagCentreAt(5.0).x(), 0.465, 1e-12);
  EXPECT_NEAR((belt.tagCentreAt(5.0) - belt.tagCentreAt(4.999)).y(), 0.01 + 0.1 * 0.001, 1e-9);
}

TEST(Conveyor, SpeedChangesRampFromTheSpeedTheBeltHad) {
  ConveyorProfile belt;
  belt.speed_mps = 0.1;
  belt.ramp_s = 1.0;
  belt.speed_changes = {{3.0, 0.15, 0.5}, {5.0, 0.0, 0.0}, {6.0, 0.05, 2.0}, {6.5, 0.2, 0.0}};
  EXPECT_DOUBLE_EQ(belt.speedAt(2.9), 0.1);
  EXPECT_NEAR(belt.speedAt(3.25), 0.125, 1e-12);  // halfway up the step's ramp
  EXPECT_DOUBLE_EQ(belt.speedAt(4.0), 0.15);
  EXPECT_DOUBLE_EQ(belt.speedAt(5.5), 0.0);       // stopped at once
  EXPECT_NEAR(belt.speedAt(6.4), 0.01, 1e-12);     // the slow restart, cut short at 6.5 s
  EXPECT_DOUBLE_EQ(belt.speedAt(7.0), 0.2);
  EXPECT_NEAR(belt.distanceAt(5.5) - belt.distanceAt(5.0), 0.0, 1e-12);
  double integral = 0;
  for (int i = 0; i < 8000; ++i) integral += belt.speedAt((i + 0.5) * 1e-3) * 1e-3;
  EXPECT_NEAR(integral, belt.distanceAt(8.0), 1e-9) << "the distance is the integral of the speed";
  const Scenario sc = parseScenario(
      "name = \"x\"\n[arm]\nq0 = [0, -0.7, 0, -2.3, 0, 1.5, 0.7]\n[conveyor]\nstart_m = [0.4, 0, 0.4]\n"
      "[[conveyor.speed_changes]]\ntime_s = 3\nspeed_mps = 0.15\nramp_s = 0.5\n"
      "[[conveyor.speed_changes]]\ntime_s = 5\nspeed_mps = 0\n",
      "t.toml");
  ASSERT_EQ(sc.conveyor.speed_changes.size(), 2u);
  EXPECT_DOUBLE_EQ(sc.conveyor.speed_changes[0].ramp_s, 0.5);
  EXPECT_DOUBLE_EQ(sc.conveyor.speed_changes[1].ramp_s, 0.0);
  EXPECT_THROW(parseScenario("name = \"x\"\n[arm]\nq0 = [0, -0.7, 0, -2.3, 0, 1.5, 0.7]\n[conveyor]\nstart_m = [0.4, 0, 0.4]\n"
                             "[[conveyor.speed_changes]]\ntime_s = 3\n",
                             "t.toml"),
               ScenarioError);
}

TEST(Scenario, ShippedFilesParse) {
  for (const char* name : {"demonstrations.toml", "same_as_demo.toml", "similar_start.toml", "unseen_position.toml",
                           "unseen_position_orientation.toml", "sudden_displacement.toml",
                           "sudden_displacement_lambda10.toml", "plain_vs_lambda2.toml", "plain_vs_lambda5.toml",
                           "oracle.toml", "ilvs_plus_speed_step.toml", "visp_similar_start.toml"}) {
    const Scenario s = scenarioFile(name);
    EXPECT_GT(s.duration_s, 0) << name;
    EXPECT_NEAR(s.conveyor.direction.norm(), 1, 1e-12) << name;
  }
  EXPECT_EQ(scenarioFile("demonstrations.toml").demonstration_starts.size(), 3u);
  const Scenario jump = scenarioFile("sudden_displacement_lambda10.toml");
  ASSERT_EQ(jump.conveyor.displacements.size(), 1u);
  EXPECT_DOUBLE_EQ(jump.controller.lambda, 10);
  EXPECT_EQ(jump.camera.source, FeatureSource::kRendered);
  const Scenario plus = scenarioFile("ilvs_plus_speed_step.toml");
  EXPECT_EQ(plus.controller.kind, ControllerKind::kIlvsPlus);
  ASSERT_EQ(plus.conveyor.speed_changes.size(), 1u);
  EXPECT_DOUBLE_EQ(plus.conveyor.speed_changes[0].speed_mps, 0.12);
  const Scenario visp = scenarioFile("visp_similar_start.toml");
  EXPECT_EQ(visp.controller.kind, ControllerKind::kVisp);
  ASSERT_TRUE(visp.controller.adaptive_gain.has_value());
  const AdaptiveGain shipped = defaultVispAdaptiveGain();
  EXPECT_EQ(*visp.controller.adaptive_gain,
            (std::array<double, 3>{shipped.at_zero, shipped.at_infinity, shipped.slope_at_zero}))
      << "the example file shows the default";
  EXPECT_FALSE(scenarioFile("similar_start.toml").controller.adaptive_gain.has_value());
}

TEST(Scenario, MistakesAreReportedWithLineAndKey) {
  const std::string good = "name = \"x\"\n[arm]\nq0 = [0, -0.7, 0, -2.3, 0, 1.5, 0.7]\n[conveyor]\nstart_m = [0.4, 0, 0.4]\n";
  struct Case {
    std::string text;
    std::string says;
  };
  const std::vector<Case> cases = {
      {good + "duraton_s = 3\n", "t.toml:6: conveyor.duraton_s: unknown key"},
      {"duration_s = -1\n" + good, "t.toml:1: duration_s: must be positive"},
      {"duration_s = \"long\"\n" + good, "t.toml:1: duration_s: expected a finite number"},
      {"name = \"x\"\n[conveyor]\nstart_m = [0.4, 0, 0.4]\n", "t.toml: arm.q0: missing"},
      {"[arm]\nq0 = [0, 1]\n[conveyor]\nstart_m = [0, 0, 0]\n", "t.toml:2: arm.q0: expected an array of 7 numbers"},
      {good + "[camera]\nsource = \"webcam\"\n", "camera.source: 'webcam' is neither"},
      {good + "[camera]\nthreads = 0\n", "t.toml:7: camera.threads: must be in 1..64"},
      {good + "[controller]\nkind = \"pid\"\n", "controller.kind: 'pid' is not one of"},
      {good + "[controller]\nkind = \"ibvs\"\nadaptive_gain = [4, 0.4, 30]\n", "only the ViSP controller"},
      {good + "[controller]\nkind = \"visp\"\nadaptive_gain = [4, 0.4]\n", "expected an array of 3 numbers"},
      {good + "[controller]\nkind = \"visp\"\nadaptive_gain = [0.4, 4, 30]\n", "0 < the second <= the first"},
      {good + "[controller]\nkind = \"visp\"\nadaptive_gain = [4, 0.4, -1]\n", "the slope >= 0"},
      {good + "speed_mps = -0.1\n", "t.toml:6: conveyor.speed_mps: must not be negative"},
      {good + "direction = [0, 0, 0]\n", "conveyor.direction: must not be zero"},
      {good + "[[conveyor.displacements]]\ntime_s = 1\n", "conveyor.displacements.offset_m: missing"},
      {"name = \n", "t.toml:1:"},
  };
  for (const Case& c : cases) {
    try {
      parseScenario(c.text, "t.toml");
      ADD_FAILURE() << "accepted, expected: " << c.says;
    } catch (const ScenarioError& e) {
      EXPECT_THAT(e.what(), HasSubstr(c.says)) << e.what();
    }
  }
  EXPECT_THROW(readScenario("/nonexistent.toml"), ScenarioError);
}

TEST(Scenario, TheSensorModelsKeysAreReadAndCheckedForRange) {
  const std::string good = "name = \"x\"\n[arm]\nq0 = [0, -0.7, 0, -2.3, 0, 1.5, 0.7]\n[conveyor]\nstart_m = [0.4, 0, 0.4]\n";
  const Scenario plain = parseScenario(good, "t.toml");
  EXPECT_EQ(plain.camera.image_noise, 0);
  EXPECT_EQ(plain.camera.exposure_s, 0);
  EXPECT_EQ(plain.camera.exposure_samples, 0);
  const Scenario s = parseScenario(
      good + "[camera]\nsource = \"rendered\"\nimage_noise = 2.5\nexposure_s = 0.008\nexposure_samples = 12\n", "t.toml");
  EXPECT_DOUBLE_EQ(s.camera.image_noise, 2.5);
  EXPECT_DOUBLE_EQ(s.camera.exposure_s, 0.008);
  EXPECT_EQ(s.camera.exposure_samples, 12);
  EXPECT_DOUBLE_EQ(parseScenario(good + "[camera]\nexposure_s = 0.05\nexposure_samples = 32\n", "t.toml").camera.exposure_s,
                   0.05);
  struct Case {
    std::string camera;
    std::string says;
  };
  const std::vector<Case> cases = {
      {"image_noise = -1\n", "t.toml:7: camera.image_noise: must not be negative"},
      {"image_noise = inf\n", "t.toml:7: camera.image_noise: expected a finite number"},
      {"image_noise = nan\n", "t.toml:7: camera.image_noise: expected a finite number"},
      {"exposure_s = -0.001\n", "t.toml:7: camera.exposure_s: must be in [0, 0.05] s"},
      {"exposure_s = 0.0501\n", "t.toml:7: camera.exposure_s: must be in [0, 0.05] s"},
      {"exposure_s = inf\n", "t.toml:7: camera.exposure_s: expected a finite number"},
      {"exposure_samples = 33\n", "t.toml:7: camera.exposure_samples: must be in 0..32"},
      {"exposure_samples = -1\n", "t.toml:7: camera.exposure_samples: must be in 0..32"},
      {"exposure_samples = 2.5\n", "t.toml:7: camera.exposure_samples: expected a whole number"},
      {"exposure = 0.01\n", "t.toml:7: camera.exposure: unknown key"},
  };
  for (const Case& c : cases) {
    try {
      parseScenario(good + "[camera]\n" + c.camera, "t.toml");
      ADD_FAILURE() << "accepted " << c.camera << ", expected: " << c.says;
    } catch (const ScenarioError& e) {
      EXPECT_THAT(e.what(), HasSubstr(c.says)) << e.what();
    }
  }
}

// The rendered source's sensor model (RenderedCamera): pixel noise and the exposure.

// An upright tag seen from the front at cam_p_tag_m (cam x = tag x, cam y = −tag y), turned in-plane.
Eigen::Isometry3d tagAt(const Eigen::Vector3d& cam_p_tag_m, double inplane_rad = 0) {
  Eigen::Isometry3d cam_T_tag = Eigen::Isometry3d::Identity();
  cam_T_tag.linear() = (Eigen::AngleAxisd(inplane_rad, Eigen::Vector3d::UnitZ()) *
                        Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX())).toRotationMatrix();
  cam_T_tag.translation() = cam_p_tag_m;
  return cam_T_tag;
}

CameraSettings renderedCamera(double image_noise = 0, double exposure_s = 0, int exposure_samples = 0) {
  CameraSettings camera;
  camera.source = FeatureSource::kRendered;
  camera.image_noise = image_noise;
  camera.exposure_s = exposure_s;
  camera.exposure_samples = exposure_samples;
  return camera;
}

TEST(RenderedCamera, WithoutNoiseOrExposureItIsTodaysRendererAndDetector) {
  // The exposure overload with one pose and no noise: the renderer's image of that pose and
  // libapriltag's corners on it, to the bit, at any frame index.
  const GeometryTables& g = *defaultModel().geometry;
  RenderedCamera camera(renderedCamera(), g, SimulationOptions{}, 7);
  TagRenderer renderer({g.camera.fx_px, g.camera.fy_px, g.camera.cx_px, g.camera.cy_px, g.camera.width_px,
                        g.camera.height_px});
  TagDetector detector;
  int detected = 0;
  for (int i = 0; i < 6; ++i) {
    const Eigen::Isometry3d pose = tagAt({0.004 * i - 0.01, 0.002 * i - 0.005, g.depth_m + 0.01 * i}, 0.2 * i);
    const GrayImage& image = renderer.render(pose);
    const TagRenderer::Rect r = renderer.lastRegion();
    Features8d today = Features8d::Constant(-1), exposed = Features8d::Constant(-2), single = Features8d::Constant(-3);
    const bool found = detector.detectWithin(image, r.x0, r.y0, r.x1, r.y1, 0, today);
    EXPECT_EQ(camera.capture(std::vector<Eigen::Isometry3d>{pose}, 1000 + i, exposed), found) << i;
    EXPECT_EQ(camera.capture(pose, single), found) << i;
    for (int k = 0; k < kFeatureDim; ++k) {
      EXPECT_EQ(exposed(k), today(k)) << i;
      EXPECT_EQ(single(k), today(k)) << i;
    }
    detected += found;
  }
  EXPECT_EQ(detected, 6);
}

TEST(RenderedCamera, PixelNoiseScattersTheCornersAroundTheNoiseFreeDetection) {
  // One static pose at Z*, 30 frames at each noise level: the corners' standard deviation over
  // the frames (per coordinate, averaged) is 0 without noise and grows with it; their mean stays
  // at the noise-free detection. The same seed and frame give the same corners. (Against the
  // tag's full contrast, 0 to 255, libapriltag's corners move little: about 0.01 px at any noise,
  // from its discrete steps, then growing with σ.)
  const GeometryTables& g = *defaultModel().geometry;
  const Eigen::Isometry3d pose = tagAt({0.003, -0.002, g.depth_m}, 0.3);
  Features8d clean;
  ASSERT_TRUE(RenderedCamera(renderedCamera(), g, SimulationOptions{}).capture(pose, clean));
  double previous_sigma = -1;
  for (const double noise : {0.0, 2.0, 8.0, 32.0}) {
    RenderedCamera camera(renderedCamera(noise), g, SimulationOptions{}, 3);
    std::vector<Features8d> detected;
    const int frames = 30;
    for (int f = 0; f < frames; ++f) {
      Features8d corners;
      ASSERT_TRUE(camera.capture(std::vector<Eigen::Isometry3d>{pose}, f, corners))
          << "noise " << noise << ", frame " << f;
      if (noise == 0) {
        EXPECT_EQ(corners, clean) << "frame " << f;
      }
      detected.push_back(corners);
    }
    Features8d mean = Features8d::Zero(), variance = Features8d::Zero();
    for (const Features8d& c : detected) mean += c / frames;
    for (const Features8d& c : detected) variance += (c - mean).cwiseAbs2() / frames;
    const double sigma = variance.cwiseSqrt().mean();
    const double offset = (mean - clean).cwiseAbs().maxCoeff();
    std::printf("image noise %2.0f gray levels: corner standard deviation %.4f px over %d frames, mean %.4f px from "
                "the noise-free corners at most\n",
                noise, sigma, frames, offset);
    if (noise == 0) {
      EXPECT_LT(sigma, 1e-9);
    } else {
      EXPECT_GT(sigma, previous_sigma) << "noise " << noise;
      EXPECT_LT(offset, 0.1) << "noise " << noise;
      EXPECT_LT(sigma, 0.2) << "noise " << noise;
    }
    previous_sigma = sigma;
  }
  // Seeded: the same frame of the same seed again, another seed's differs.
  RenderedCamera a(renderedCamera(2), g, SimulationOptions{}, 3), b(renderedCamera(2), g, SimulationOptions{}, 4);
  Features8d a5, a5_again, b5;
  ASSERT_TRUE(a.capture(std::vector<Eigen::Isometry3d>{pose}, 5, a5));
  ASSERT_TRUE(a.capture(std::vector<Eigen::Isometry3d>{pose}, 6, b5));
  ASSERT_TRUE(a.capture(std::vector<Eigen::Isometry3d>{pose}, 5, a5_again));
  EXPECT_EQ(a5, a5_again);
  EXPECT_NE(a5, b5) << "another frame, other noise";
  ASSERT_TRUE(b.capture(std::vector<Eigen::Isometry3d>{pose}, 5, b5));
  EXPECT_NE(a5, b5) << "another seed, other noise";
}

TEST(RenderedCamera, ExposurePosesAreTheMidpointsOfTheExposureOnePerPixelOfMotion) {
  const GeometryTables& g = *defaultModel().geometry;
  std::vector<double> asked;
  double speed_mps = 0;
  auto sliding = [&](double t_s) {
    asked.push_back(t_s);
    return tagAt({speed_mps * t_s, 0, g.depth_m});
  };
  auto posesOf = [&](const CameraSettings& settings) {
    asked.clear();
    return RenderedCamera(settings, g, SimulationOptions{}).exposurePoses(sliding, 2.0);
  };
  // exposure_samples = 4 over [1.992, 2]: at 1.993, 1.995, 1.997, 1.999, in time order.
  std::vector<Eigen::Isometry3d> poses = posesOf(renderedCamera(0, 0.008, 4));
  ASSERT_EQ(poses.size(), 4u);
  ASSERT_EQ(asked.size(), 4u);
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(asked[i], 1.993 + 0.002 * i, 1e-12);
  // No exposure: the pose at t alone.
  poses = posesOf(renderedCamera(0, 0, 0));
  ASSERT_EQ(poses.size(), 1u);
  EXPECT_EQ(asked, std::vector<double>{2.0});
  // Automatic: one pose per pixel the corners move, at least 2, at most 32.
  const double px_per_mps = g.camera.fx_px * 0.008 / g.depth_m;  // image motion over 8 ms per m/s
  for (const auto& [motion_px, expected] : std::vector<std::pair<double, std::size_t>>{{0, 2}, {10.5, 11}, {100, 32}}) {
    speed_mps = motion_px / px_per_mps;
    poses = posesOf(renderedCamera(0, 0.008, 0));
    EXPECT_EQ(poses.size(), expected) << motion_px << " px";
    const double n = static_cast<double>(poses.size());
    EXPECT_NEAR(poses.front().translation().x(), speed_mps * (2.0 - 0.008 + 0.004 / n), 1e-12);
    EXPECT_NEAR(poses.back().translation().x(), speed_mps * (2.0 - 0.004 / n), 1e-12);
  }
  EXPECT_EQ(RenderedCamera::automaticExposureSamples(0.3), 2);
  EXPECT_EQ(RenderedCamera::automaticExposureSamples(7.2), 8);
  EXPECT_EQ(RenderedCamera::automaticExposureSamples(1e9), 32);
}

// Records what a controller behind the bus receives: the camera time of each delivered set.
class StampRecorder : public ExternalController {
 public:
  void beginRun(const Scenario&) override {}
  Twist6d tick(std::uint64_t now_us, bool, const FeatureSet* features, ControllerState* state) override {
    if (state != nullptr) *state = ControllerState::kServoing;
    if (features != nullptr) delivered.emplace_back(now_us, features->camera_time_ms);
    return Twist6d::Zero();  // the camera stays where it is
  }
  std::vector<std::pair<std::uint64_t, std::uint16_t>> delivered;
};

TEST(Scene, AFrameIntegratesItsExposureAndIsStampedAtItsMiddle) {
  // The camera holds still, the box passes under it at 0.1 m/s (12 px in 8 ms). A frame due at t
  // integrates [t − 8 ms, t]: it is stamped t − 4 ms (modulo 4096 ms, so the first frame, due at
  // 0, says 4092), delivered at t + latency, and its corners are the box's at t − 4 ms.
  Scenario s = scenarioFile("oracle.toml");
  s.controller.kind = ControllerKind::kIlvs;  // behind the "bus": the recorder
  s.camera.source = FeatureSource::kRendered;
  s.camera.rate_hz = 50;  // a frame every 20 ms, on a control tick (every 2 ms)
  s.conveyor.ramp_s = 0;
  s.duration_s = 0.2;
  struct Case {
    double exposure_s, latency_s;
    int exposure_samples;
  };
  for (const Case& c : {Case{0, 0, 0}, Case{0, 0.01, 0}, Case{0.008, 0, 0}, Case{0.008, 0.01, 0}, Case{0.008, 0, 32}}) {
    const double exposure_s = c.exposure_s, latency_s = c.latency_s;
    s.camera.exposure_s = exposure_s;
    s.camera.latency_s = latency_s;
    s.camera.exposure_samples = c.exposure_samples;
    StampRecorder recorder;
    ArmScene scene(s, defaultModel(), defaultPandaUrdfPath());
    scene.setExternalController(&recorder);
    const RunResult r = scene.run(s.q0);
    ASSERT_EQ(r.frames_missed, 0) << exposure_s << " s exposure";
    ASSERT_EQ(recorder.delivered.size(), 10u);  // due at 0, 20, ..., 180 ms
    const auto age_ms = static_cast<std::uint64_t>(std::llround(1000 * (latency_s + exposure_s / 2)));
    for (const auto& [now_us, camera_time_ms] : recorder.delivered)
      EXPECT_EQ((now_us / 1000 + 4096 - camera_time_ms) % 4096, age_ms)
          << "delivered at " << now_us << " us, exposure " << exposure_s << " s, latency " << latency_s << " s";
    if (latency_s == 0) {
      EXPECT_EQ(recorder.delivered.front().second, exposure_s > 0 ? 4092 : 0);
    }
    // One sample per 2 ms control step: the truth 4 and 8 ms before a delivery is 2 and 4 samples
    // back. The blurred edges are found to within a pixel, by libapriltag's 2-pixel decimated
    // segmentation (the tag's edges lie along the image axes here; the error follows the
    // edges' sub-pixel phase, the same with 32 poses), and without bias.
    double to_middle = 0, to_start = INFINITY, to_end = INFINITY, mean_u_to_middle = 0;
    int frames = 0;
    for (std::size_t i = 4; i < r.samples.size(); ++i) {
      if (!r.samples[i].frame || latency_s > 0) continue;
      const Features8d from_middle = r.samples[i].measured_px - r.samples[i - 2].s_px;
      to_middle = std::max(to_middle, from_middle.cwiseAbs().maxCoeff());
      to_start = std::min(to_start, (r.samples[i].measured_px - r.samples[i - 4].s_px).cwiseAbs().maxCoeff());
      to_end = std::min(to_end, (r.samples[i].measured_px - r.samples[i].s_px).cwiseAbs().maxCoeff());
      for (int k = 0; k < 4; ++k) mean_u_to_middle += from_middle(2 * k) / 4;
      ++frames;
    }
    if (frames > 0) mean_u_to_middle /= frames;
    if (latency_s == 0 && exposure_s > 0) {
      std::printf("exposure 8 ms (%s poses), box at 0.1 m/s: corners at most %.3f px from the truth at the "
                  "exposure's middle (along the motion %.3f px on average), at least %.2f px from the truth at its "
                  "start and %.2f px from the truth at its end (%d frames)\n",
                  c.exposure_samples == 0 ? "automatic" : std::to_string(c.exposure_samples).c_str(), to_middle,
                  mean_u_to_middle, to_start, to_end, frames);
      EXPECT_EQ(frames, 9);
      EXPECT_LT(to_middle, 1.5);
      EXPECT_LT(std::fabs(mean_u_to_middle), 0.3);
      EXPECT_GT(to_start, 4.0);
      EXPECT_GT(to_end, 4.0);
    } else if (latency_s == 0) {
      EXPECT_LT(to_end, 0.5) << "without an exposure, the corners at t";
    }
  }
}

RunResult runScenario(Scenario s) {
  ArmScene scene(s, defaultModel(), defaultPandaUrdfPath());
  return scene.run(s.q0);
}

// The fast path's integrator (the acceleration at the tick's start held over it, one dynamics
// evaluation per tick) against Simbody's error-controlled Runge–Kutta–Merson at 1e-10, and the
// trapezoid beside it, over 10 s of similar_start's closed loop: the same noise, the same
// controller, every control step's q and camera pose.
TEST(Scene, TheClosedLoopStaysWithinAMilliradianOfRungeKuttaMerson) {
  Scenario s = scenarioFile("similar_start.toml");
  s.camera.source = FeatureSource::kIdeal;
  s.duration_s = 10;
  auto runWith = [&](ArmIntegrator integrator) {
    SimulationOptions options;
    options.arm.integrator = integrator;
    ArmScene scene(s, defaultModel(), defaultPandaUrdfPath(), options);
    return scene.run(s.q0);
  };
  const RunResult reference = runWith(ArmIntegrator::kSimbodyRungeKuttaMerson);
  ASSERT_LT(reference.first_lost_s, 0) << "the reference lost the tag";
  for (const ArmIntegrator integrator : {ArmIntegrator::kConstantAcceleration, ArmIntegrator::kTrapezoid}) {
    const RunResult run = runWith(integrator);
    ASSERT_EQ(run.samples.size(), reference.samples.size());
    double worst_q = 0, worst_q_s = 0, worst_camera_m = 0, moved = 0;
    for (std::size_t i = 0; i < run.samples.size(); ++i) {
      const double d = (run.samples[i].q - reference.samples[i].q).cwiseAbs().maxCoeff();
      if (d > worst_q) worst_q = d, worst_q_s = run.samples[i].t_s;
      worst_camera_m = std::max(worst_camera_m, (run.samples[i].world_T_cam.translation() -
                                                 reference.samples[i].world_T_cam.translation()).norm());
      moved = std::max(moved, (reference.samples[i].q - s.q0).cwiseAbs().maxCoeff());
    }
    const double final_q = (run.samples.back().q - reference.samples.back().q).cwiseAbs().maxCoeff();
    std::printf("%s against Runge-Kutta-Merson at 1e-10, 10 s (the joints moved up to %.2f rad): q at the end %.2e rad, "
                "at worst %.2e rad (t = %.2f s); camera at worst %.2e m; steady-state error %.3f px (reference %.3f px)\n",
                integrator == ArmIntegrator::kTrapezoid ? "trapezoid" : "constant acceleration", moved, final_q, worst_q,
                worst_q_s, worst_camera_m, steadyStateErrorPx(run, 8.0), steadyStateErrorPx(reference, 8.0));
    EXPECT_LT(worst_q, 1e-3);
    EXPECT_LT(final_q, 1e-3);
    EXPECT_LT(worst_camera_m, 1e-3);
    EXPECT_GT(moved, 0.1);  // the arm followed the box: the comparison covers real motion
  }
}

TEST(Scene, OracleTracksTheMovingBoxBelowOnePixel) {
  Scenario s = scenarioFile("oracle.toml");
  s.duration_s = 8;
  const RunResult r = runScenario(s);
  const double error = steadyStateErrorPx(r, 6.0);
  std::printf("oracle, ideal features, 0.1 m/s: steady-state error %.3f px\n", error);
  EXPECT_GE(error, 0) << "tag lost at " << r.first_lost_s;
  EXPECT_LT(error, 1.0);
  EXPECT_EQ(r.frames_missed, 0);
}

TEST(Scene, VispControllerLagsTheBoxByVOverItsGain) {
  // ViSP's law in the work cell, ideal noise-free features: it keeps the tag (λ∞ = 2 through the
  // start) and lags the box by the x that solves x λ(x) = V, x = ‖L̂⁺ e‖∞ (the lag along the belt:
  // the rotation part of ε is nil on a steady translation), as a proportional law must.
  Scenario s = scenarioFile("visp_similar_start.toml");
  s.camera.source = FeatureSource::kIdeal;
  s.duration_s = 6;
  const RunResult r = runScenario(s);
  const double error = steadyStateErrorPx(r, 4.0);
  const AdaptiveGain g = defaultVispAdaptiveGain();
  double lo = 0, hi = 0.1;  // x λ(x) grows with x over this range
  for (int i = 0; i < 60; ++i) ((lo + hi) / 2 * g.at((lo + hi) / 2) < s.conveyor.speed_mps ? lo : hi) = (lo + hi) / 2;
  const GeometryTables& tables = *defaultModel().geometry;
  const double lag_px = tables.camera.fx_px * lo / tables.depth_m / std::sqrt(2.0);  // RMS over u and v
  std::printf("ViSP, ideal features, 0.1 m/s: steady-state error %.1f px (lag x with x lambda(x) = V: %.2f mm, %.1f px)\n",
              error, 1e3 * lo, lag_px);
  ASSERT_GE(error, 0) << "tag lost at " << r.first_lost_s;
  EXPECT_NEAR(error, lag_px, 0.1 * lag_px);
  ASSERT_FALSE(r.samples.empty());
  EXPECT_EQ(r.samples.back().state, ControllerState::kServoing);
}

TEST(Scene, PlainIbvsKeepsASteadyStateErrorOnTheMovingBox) {
  // λ = 2 lags the box by V/λ; at the paper's 0.1 m/s that is 5 cm, more than the half-width of
  // the view at Z*, so the tag is lost. At 0.05 m/s the lag (2.5 cm) stays in view.
  Scenario fast = scenarioFile("plain_vs_lambda2.toml");
  fast.camera.source = FeatureSource::kIdeal;
  fast.duration_s = 6;
  const RunResult lost = runScenario(fast);
  EXPECT_GE(lost.first_lost_s, 0) << "at 0.1 m/s the lag exceeds the view";

  Scenario slow = fast;
  slow.conveyor.speed_mps = 0.05;
  slow.duration_s = 8;
  const RunResult r = runScenario(slow);
  const double error = steadyStateErrorPx(r, 6.0);
  const GeometryTables& g = *defaultModel().geometry;
  const double lag_px = g.camera.fx_px * (0.05 / 2.0) / g.depth_m / std::sqrt(2.0);  // RMS over u and v
  std::printf("plain IBVS, lambda 2, 0.05 m/s: steady-state error %.1f px (V/lambda lag: %.1f px)\n", error, lag_px);
  ASSERT_GE(error, 0);
  EXPECT_GT(error, 50);
  EXPECT_NEAR(error, lag_px, 0.2 * lag_px);
}

TEST(Scene, RenderedImagesThroughAprilTagAreTrackedByTheOracle) {
  Scenario s = scenarioFile("oracle.toml");
  s.camera.source = FeatureSource::kRendered;
  s.duration_s = 5;
  const RunResult r = runScenario(s);
  const double error = steadyStateErrorPx(r, 4.0);
  std::printf("oracle, rendered + AprilTag: steady-state error %.3f px, %d frames without detection\n", error,
              r.frames_missed);
  EXPECT_GE(error, 0);
  EXPECT_LT(error, 1.5);
  EXPECT_EQ(r.frames_missed, 0);
  // The controller acts on detected, not true, features: they differ, a little.
  double differ = 0;
  int frames = 0;
  for (const RunSample& sample : r.samples) {
    if (!sample.frame) continue;
    differ += (sample.measured_px - sample.s_px).cwiseAbs().maxCoeff();
    ++frames;
  }
  ASSERT_GT(frames, 100);
  EXPECT_GT(differ / frames, 1e-4);
  EXPECT_LT(differ / frames, 2.0);
}

TEST(Scene, LatencyDelaysTheFeaturesAndNothingArrivesWhenTheTagIsOutOfView) {
  Scenario s = scenarioFile("oracle.toml");
  s.duration_s = 0.5;
  s.camera.latency_s = 0.1;
  const RunResult r = runScenario(s);
  for (const RunSample& sample : r.samples) {
    if (sample.frame) {
      EXPECT_GE(sample.t_s, 0.1 - 1e-9);
      break;
    }
  }
  Scenario away = s;
  away.conveyor.start_m.x() += 0.5;  // the tag far outside the view
  const RunResult none = runScenario(away);
  EXPECT_EQ(none.frames_sent, 0);
  EXPECT_GT(none.frames_missed, 0);
  for (const RunSample& sample : none.samples) EXPECT_TRUE(sample.twist.isZero(0)) << "no features, no motion";
}

TEST(Scene, RecordsThreeDemonstrationsInModelExportsFormat) {
  Scenario s = scenarioFile("demonstrations.toml");
  s.duration_s = 2;
  const auto demos = recordDemonstrations(s, defaultModel(), defaultPandaUrdfPath());
  EXPECT_EQ(demos.demoIds(), (std::vector<int>{0, 1, 2}));
  EXPECT_GT(demos.samples.size(), 3u * 55u);  // 30 Hz for 2 s each
  const auto again = model_export::parseDemonstrations(model_export::formatDemonstrations(demos), "demos.csv");
  EXPECT_EQ(again.samples.size(), demos.samples.size());
  EXPECT_DOUBLE_EQ(again.metadata.lambda, 2.0);
}

}  // namespace
}  // namespace ilvs::sim
