#include "arm_scene.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <deque>
#include <optional>
#include <fstream>
#include <stdexcept>

#include "arm_sim.hpp"
#include "camera_ik.hpp"
#include "tag_detector.hpp"
#include "tag_projection.hpp"
#include "tag_renderer.hpp"
#include "visp_controller.hpp"

namespace ilvs::sim {

namespace {
constexpr double kTick_s = 1e-3;  // joint control and dynamics period

CameraIntrinsicsT<double> intrinsicsOf(const GeometryTables& g) {
  return {g.camera.fx_px, g.camera.fy_px, g.camera.cx_px, g.camera.cy_px, g.camera.width_px, g.camera.height_px};
}

// A frame's own noise stream: the seed and the frame index through SplitMix64's finaliser, so
// neighbouring seeds and frames draw unrelated noise.
std::uint64_t frameNoiseSeed(std::uint64_t seed, std::uint64_t frame_index) {
  auto mix = [](std::uint64_t z) {
    z += 0x9e3779b97f4a7c15ULL;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
  };
  return mix(mix(seed) + frame_index);
}
}  // namespace

SimulationOptions SimulationOptions::previousPath() {
  SimulationOptions previous;
  previous.arm.integrator = ArmIntegrator::kTrapezoid;
  previous.arm.jacobian = ArmJacobian::kSimbody;
  previous.ik.solver = CameraIkOptions::Solver::kSvd;
  previous.detect_in_window = false;
  previous.render_level_squares = false;
  return previous;
}

struct RenderedCamera::Impl {
  TagRenderer renderer;
  TagDetectorPool::Lease detector;
  bool in_window;
  double image_noise;
  double exposure_s;
  int exposure_samples;
  std::uint64_t noise_seed;
  std::uint64_t single_captures = 0;  // the single-pose capture's frame index

  static TagRendererConfig renderConfig(const CameraSettings& c, const GeometryTables& g, const SimulationOptions& o) {
    TagRendererConfig render;
    render.tag_size_m = g.tag_size_m;
    render.supersample = c.supersample;
    render.level_squares = o.render_level_squares;
    return render;
  }
  static TagDetectorConfig detectConfig(const CameraSettings& c) {
    TagDetectorConfig detect;
    detect.quad_decimate = static_cast<float>(c.decimate);
    detect.nthreads = c.threads;
    return detect;
  }
  Impl(const CameraSettings& c, const GeometryTables& g, const SimulationOptions& o, std::uint64_t seed)
      : renderer(intrinsicsOf(g), renderConfig(c, g, o)), detector(TagDetectorPool::process().acquire(detectConfig(c))),
        in_window(o.detect_in_window), image_noise(c.image_noise), exposure_s(c.exposure_s),
        exposure_samples(c.exposure_samples), noise_seed(seed) {
    if (!(image_noise >= 0) || !std::isfinite(image_noise))
      throw std::invalid_argument("RenderedCamera: image_noise must be finite and >= 0");
    if (!(exposure_s >= 0) || !std::isfinite(exposure_s))
      throw std::invalid_argument("RenderedCamera: exposure_s must be finite and >= 0");
    if (exposure_samples < 0 || exposure_samples > TagRenderer::kMaxExposureSamples)
      throw std::invalid_argument("RenderedCamera: exposure_samples out of range");
  }

  bool detect(std::uint64_t frame_index, Features8d& corners_px) {
    const GrayImage& image = renderer.image();
    const TagRenderer::Rect r = renderer.lastRegion();
    const int id = renderer.config().tag_id;
    if (image_noise > 0) {
      // Pixel noise only where libapriltag will look: the detection window around the rendered
      // region. The rest of the image is never read, so this is a whole noisy image as far as
      // the detector can tell, at the cost of the window alone.
      const TagDetector::Window w = detector->searchWindow(image.width, image.height, in_window ? r.x0 : 0,
                                                           in_window ? r.y0 : 0, r.x1, r.y1);
      renderer.addNoise({w.x0, w.y0, w.x1, w.y1}, image_noise, frameNoiseSeed(noise_seed, frame_index));
    }
    // Beyond the window the image is the background: detected within it, the whole image's corners.
    return in_window ? detector->detectWithin(image, r.x0, r.y0, r.x1, r.y1, id, corners_px)
                     : detector->detectWithin(image, r.x1, r.y1, id, corners_px);
  }
};

RenderedCamera::RenderedCamera(const CameraSettings& camera, const GeometryTables& geometry,
                               const SimulationOptions& options, std::uint64_t noise_seed)
    : impl_(std::make_unique<Impl>(camera, geometry, options, noise_seed)) {}
RenderedCamera::~RenderedCamera() = default;

bool RenderedCamera::capture(const Eigen::Isometry3d& cam_T_tag, Features8d& corners_px) {
  impl_->renderer.render(cam_T_tag);
  return impl_->detect(impl_->single_captures++, corners_px);
}

bool RenderedCamera::capture(const std::vector<Eigen::Isometry3d>& cam_T_tag_over_exposure, std::uint64_t frame_index,
                             Features8d& corners_px) {
  impl_->renderer.render(cam_T_tag_over_exposure);
  return impl_->detect(frame_index, corners_px);
}

int RenderedCamera::automaticExposureSamples(double motion_px) {
  // Poses 1 px apart or closer (the midpoint rule's spacing: motion / n): each is an antialiased
  // edge 1 px wide, so their mean is a smooth ramp across the blur, centred where the integral's is.
  if (!(motion_px >= 0)) return 2;
  return static_cast<int>(std::clamp(std::ceil(motion_px / kExposureSampleSpacing_px), 2.0, 32.0));
}

std::vector<Eigen::Isometry3d> RenderedCamera::exposurePoses(
    const std::function<Eigen::Isometry3d(double t_s)>& cam_T_tag_at, double t_s) const {
  const double e = impl_->exposure_s;
  if (!(e > 0)) return {cam_T_tag_at(t_s)};
  int n = impl_->exposure_samples;
  if (n == 0) {
    // The corners' image path over the exposure, start → middle → end; NaN where the tag is not
    // in front of the camera (then nothing is drawn to blur: the fewest poses).
    const CameraIntrinsicsT<double>& camera = impl_->renderer.camera();
    const double size_m = impl_->renderer.config().tag_size_m;
    Features8d at[3];
    for (int i = 0; i < 3; ++i) {
      at[i].setConstant(NAN);
      projectTagCorners(camera, cam_T_tag_at(t_s - e + i * e / 2), size_m, at[i]);
    }
    double motion_px = 0;
    for (int c = 0; c < 4; ++c)
      motion_px = std::max(motion_px, (at[1].segment<2>(2 * c) - at[0].segment<2>(2 * c)).norm() +
                                          (at[2].segment<2>(2 * c) - at[1].segment<2>(2 * c)).norm());
    n = automaticExposureSamples(at[0].allFinite() && at[1].allFinite() && at[2].allFinite() ? motion_px : NAN);
  }
  std::vector<Eigen::Isometry3d> poses;
  poses.reserve(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) poses.push_back(cam_T_tag_at(t_s - e + (i + 0.5) * e / n));
  return poses;
}

struct ArmScene::Impl {
  Scenario scenario;
  ModelView model;
  SimulationOptions options;
  ArmSim arm;
  CameraIntrinsicsT<double> camera;
  double tag_size_m;
  Features8d desired_px;
  std::unique_ptr<RenderedCamera> rendered;  // the rendered source's

  Impl(const Scenario& s, const ModelView& m, const std::string& urdf_path, const SimulationOptions& o)
      : scenario(s), model(m), options(o), arm(urdf_path, o.arm), camera(intrinsicsOf(*m.geometry)), tag_size_m(m.geometry->tag_size_m) {
    desired_px = Eigen::Map<const FeatureVector>(m.geometry->desired_px).cast<double>();
    if (s.camera.source == FeatureSource::kRendered)
      rendered = std::make_unique<RenderedCamera>(s.camera, *m.geometry, o, s.seed);
  }

  // The tag lies flat on the box top (normal up), its x axis along world x rotated by tag_yaw.
  Eigen::Isometry3d worldTag(double t_s) const {
    Eigen::Isometry3d world_T_tag = Eigen::Isometry3d::Identity();
    world_T_tag.linear() = Eigen::AngleAxisd(scenario.tag_yaw_rad, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    world_T_tag.translation() = scenario.conveyor.tagCentreAt(t_s);
    return world_T_tag;
  }
};

ArmScene::ArmScene(const Scenario& scenario, const ModelView& model, const std::string& urdf_path,
                   const SimulationOptions& options)
    : impl_(std::make_unique<Impl>(scenario, model, urdf_path, options)) {}
ArmScene::~ArmScene() = default;

RunResult ArmScene::run(const JointVector& q0) {
  Impl& s = *impl_;
  const Scenario& sc = s.scenario;
  s.arm.setJointPositions(q0);
  FeatureNoise noise(sc.camera.pixel_noise_px, sc.seed);

  // What the oracle knows and a real controller does not: ∂s/∂t caused by the belt alone.
  Eigen::Isometry3d cam_T_world = s.arm.cameraPose().inverse();
  double now_s = 0;
  auto target_feature_rate = [&]() -> Features8d {
    const double h = 1e-4;
    const Eigen::Vector3d shift = sc.conveyor.tagVelocityAt(now_s) * h;
    Eigen::Isometry3d ahead = s.worldTag(now_s), behind = s.worldTag(now_s);
    ahead.translation() += shift;
    behind.translation() -= shift;
    Features8d s_ahead, s_behind;
    projectTagCorners(s.camera, cam_T_world * ahead, s.tag_size_m, s_ahead);
    projectTagCorners(s.camera, cam_T_world * behind, s.tag_size_m, s_behind);
    return (s_ahead - s_behind) / (2 * h);
  };
  Controller controller;
  Policy policy;
  ExternalController* external = runsInSimulation(sc.controller.kind) ? nullptr : external_;
  if (external != nullptr) {
    external->beginRun(sc);
  } else if (sc.controller.kind == ControllerKind::kOracle) {
    policy = oraclePolicy(target_feature_rate, s.model, sc.controller.lambda, sc.controller.rate_hz);
  } else if (sc.controller.kind == ControllerKind::kVisp) {
    AdaptiveGain gain = defaultVispAdaptiveGain();
    if (const auto& g = sc.controller.adaptive_gain) gain = {(*g)[0], (*g)[1], (*g)[2]};
    policy = vispPolicy(makeVispServo(vispServoConfig(*s.model.geometry, gain)), sc.controller.rate_hz);
  } else {
    ControllerConfig config;
    config.rate_hz = static_cast<Scalar>(sc.controller.rate_hz);
    config.lambda = static_cast<Scalar>(sc.controller.lambda);
    config.integral_gain = static_cast<Scalar>(sc.controller.integral_gain);
    config.mode = compensationModeOf(sc.controller.kind);
    config.start_enabled = true;
    config.camera_time_on_controller_clock = true;  // the step's time is the simulation's, as the camera's
    const ModelCheck check = controller.init(s.model, config);
    if (check != ModelCheck::kOk) throw ScenarioError(std::string("the controller rejected the model: ") + toString(check));
    policy = controllerPolicy(controller);
  }

  RunResult result;
  const auto ticks = static_cast<long>(std::llround(sc.duration_s / kTick_s));
  const long control_every = std::max(1L, static_cast<long>(std::llround(1.0 / (sc.controller.rate_hz * kTick_s))));
  std::deque<std::pair<double, FeatureSet>> in_flight;  // (delivery time, features)
  std::uint8_t sequence = 0;
  double next_frame_s = 0;
  Twist6d twist = Twist6d::Zero();
  const JointLimits& limits = s.arm.jointLimits();
  result.samples.reserve(static_cast<std::size_t>(ticks / control_every + 1));

  // The rendered source's exposure: a frame due at tick time t integrates [t − exposure_s, t] and
  // is stamped at its middle. The camera's pose at a past time comes from the last ticks' poses
  // (tick j in slot j % size, interpolated between ticks); before the run the arm stood at q0.
  const double exposure_s = sc.camera.source == FeatureSource::kRendered ? sc.camera.exposure_s : 0;
  constexpr long kCameraHistory = 64;  // ticks: more than the longest exposure, 50 ms
  static_assert(kCameraHistory * kTick_s > 0.05 + 2 * kTick_s, "the history must cover the longest exposure");
  std::array<Eigen::Isometry3d, kCameraHistory> camera_history;
  auto cameraPoseAt = [&](double t_s, long k_now) -> Eigen::Isometry3d {
    const double f = std::clamp(t_s / kTick_s, static_cast<double>(std::max(0L, k_now - kCameraHistory + 1)),
                                static_cast<double>(k_now));
    const long j = static_cast<long>(std::floor(f));
    const double a = f - static_cast<double>(j);
    const Eigen::Isometry3d& before = camera_history[static_cast<std::size_t>(j % kCameraHistory)];
    if (j >= k_now || a == 0) return before;
    const Eigen::Isometry3d& after = camera_history[static_cast<std::size_t>((j + 1) % kCameraHistory)];
    Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
    pose.linear() = Eigen::Quaterniond(before.linear()).slerp(a, Eigen::Quaterniond(after.linear())).toRotationMatrix();
    pose.translation() = (1 - a) * before.translation() + a * after.translation();
    return pose;
  };
  std::uint64_t frame_index = 0;  // frames due so far: with the scenario's seed, a frame's pixel noise

  for (long k = 0; k < ticks; ++k) {
    now_s = k * kTick_s;
    const Eigen::Isometry3d world_T_cam = s.arm.cameraPose();
    if (exposure_s > 0) camera_history[static_cast<std::size_t>(k % kCameraHistory)] = world_T_cam;
    cam_T_world = world_T_cam.inverse();
    const Eigen::Isometry3d cam_T_tag = cam_T_world * s.worldTag(now_s);
    Features8d truth;
    const bool visible = projectTagCorners(s.camera, cam_T_tag, s.tag_size_m, truth);
    if (!visible && result.first_lost_s < 0) result.first_lost_s = now_s;
    if (sc.stop_when_lost && result.first_lost_s >= 0) break;

    if (now_s + 1e-9 >= next_frame_s) {  // a camera frame
      next_frame_s += 1.0 / sc.camera.rate_hz;
      Features8d measured = truth;
      bool found = visible;
      if (sc.camera.source == FeatureSource::kIdeal) {
        if (found) noise.apply(measured);
      } else if (exposure_s == 0) {
        found = s.rendered->capture({cam_T_tag}, frame_index, measured);
      } else {
        auto cam_T_tag_at = [&](double t_s) { return cameraPoseAt(t_s, k).inverse() * s.worldTag(t_s); };
        found = s.rendered->capture(s.rendered->exposurePoses(cam_T_tag_at, now_s), frame_index, measured);
      }
      ++frame_index;
      if (found) {
        FeatureSet set{};
        set.sequence = sequence++;
        // At the exposure's middle (t itself without one), in ms modulo 4096 (also before t = 0).
        const long long stamp_ms = std::llround((now_s - exposure_s / 2) * 1000.0);
        set.camera_time_ms = static_cast<std::uint16_t>((stamp_ms % 4096 + 4096) % 4096);
        for (int i = 0; i < kFeatureDim; ++i) set.corners_px[i] = static_cast<float>(measured(i));
        in_flight.emplace_back(now_s + sc.camera.latency_s, set);
      } else {
        ++result.frames_missed;  // no detection, no features: nothing is sent
      }
    }

    const auto now_us = static_cast<std::uint64_t>(std::llround(now_s * 1e6));
    if (external != nullptr && k % control_every != 0) {
      twist = external->tick(now_us, false, nullptr, nullptr);  // a bus peer may answer at any tick
    }
    if (k % control_every == 0) {
      std::optional<FeatureSet> delivered;
      while (!in_flight.empty() && in_flight.front().first <= now_s + 1e-9) {
        delivered = in_flight.front().second;  // the newest delivered set wins
        in_flight.pop_front();
      }
      RunSample sample;
      sample.t_s = now_s;
      const FeatureSet* features = delivered ? &*delivered : nullptr;
      twist = external != nullptr ? external->tick(now_us, true, features, &sample.state)
                                  : policy(now_us, features, &sample.state);
      result.frames_sent += delivered ? 1 : 0;
      sample.visible = visible;
      sample.frame = delivered.has_value();
      if (delivered) {
        for (int i = 0; i < kFeatureDim; ++i) sample.measured_px(i) = delivered->corners_px[i];
        sample.camera_time_ms = delivered->camera_time_ms;
      }
      sample.s_px = truth;
      sample.twist = twist;
      sample.world_T_cam = world_T_cam;
      sample.tag_m = s.worldTag(now_s).translation();
      sample.q = s.arm.q();
      sample.error_rms_px = std::sqrt((truth - s.desired_px).squaredNorm() / kFeatureDim);
      sample.target_rate_px_s = target_feature_rate();
      result.samples.push_back(sample);
    }

    // The robot side: camera twist → joint velocities with the current Jacobian.
    s.arm.commandJointVelocities(
        cameraTwistToJointVelocities(s.arm.cameraJacobian(), twist, s.arm.q(), limits, s.options.ik));
    s.arm.advance(kTick_s);
  }
  return result;
}

Eigen::Isometry3d cameraLookingDown(const Eigen::Vector3d& position_m, double yaw, double tilt_x, double tilt_y) {
  Eigen::Matrix3d down;
  down << 1, 0, 0, 0, -1, 0, 0, 0, -1;
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.translation() = position_m;
  pose.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix() * down *
                  Eigen::AngleAxisd(tilt_x, Eigen::Vector3d::UnitX()).toRotationMatrix() *
                  Eigen::AngleAxisd(tilt_y, Eigen::Vector3d::UnitY()).toRotationMatrix();
  return pose;
}

Eigen::VectorXd solveCameraPose(ArmSim& arm, const Eigen::Isometry3d& target, Eigen::VectorXd q) {
  for (int it = 0; it < 400; ++it) {
    arm.setJointPositions(q);
    const Eigen::Isometry3d cam = arm.cameraPose();
    Twist6d error;
    error.head<3>() = cam.linear().transpose() * (target.translation() - cam.translation());
    const Eigen::AngleAxisd rotation(cam.linear().transpose() * target.linear());
    error.tail<3>() = rotation.angle() * rotation.axis();
    if (error.norm() < 1e-10) break;
    q += cameraTwistToJointVelocities(arm.cameraJacobian(), 0.5 * error, q, arm.jointLimits());
    q = q.cwiseMax(arm.jointLimits().lower_rad).cwiseMin(arm.jointLimits().upper_rad);
  }
  return q;
}

double steadyStateErrorPx(const RunResult& result, double from_s) {
  double sum = 0;
  int count = 0;
  for (const RunSample& s : result.samples) {
    if (s.t_s < from_s) continue;
    if (!s.visible) return -1;
    sum += s.error_rms_px;
    ++count;
  }
  return count > 0 ? sum / count : -1;
}

void writeRunLog(const std::string& path, const RunResult& result, const GeometryTables& g, const Scenario& sc) {
  std::ofstream out(path);
  out.precision(9);
  out << "# ilvs-sim run: " << sc.name << " (" << toString(sc.controller.kind) << ", lambda " << sc.controller.lambda
      << ")\n# desired_px:";
  for (double v : g.desired_px) out << " " << v;
  out << "\n# image_px: " << g.camera.width_px << " " << g.camera.height_px << "\n";
  out << "time_s,state,visible,frame";
  for (int c = 0; c < 4; ++c) out << ",u" << c << "_px,v" << c << "_px";
  for (int i = 0; i < 8; ++i) out << ",e" << i << "_px";
  out << ",vx_mps,vy_mps,vz_mps,wx_radps,wy_radps,wz_radps,cam_x_m,cam_y_m,cam_z_m,cam_qw,cam_qx,cam_qy,cam_qz,"
         "tag_x_m,tag_y_m,tag_z_m";
  for (int j = 1; j <= 7; ++j) out << ",q" << j << "_rad";
  out << ",error_rms_px\n";
  for (const RunSample& s : result.samples) {
    out << s.t_s << "," << int(s.state) << "," << int(s.visible) << "," << int(s.frame);
    for (int i = 0; i < 8; ++i) out << "," << s.s_px(i);
    for (int i = 0; i < 8; ++i) out << "," << s.s_px(i) - g.desired_px[i];
    for (int i = 0; i < 6; ++i) out << "," << s.twist(i);
    const Eigen::Quaterniond q(s.world_T_cam.rotation());
    out << "," << s.world_T_cam.translation().x() << "," << s.world_T_cam.translation().y() << ","
        << s.world_T_cam.translation().z() << "," << q.w() << "," << q.x() << "," << q.y() << "," << q.z();
    out << "," << s.tag_m.x() << "," << s.tag_m.y() << "," << s.tag_m.z();
    for (int j = 0; j < 7; ++j) out << "," << s.q(j);
    out << "," << s.error_rms_px << "\n";
  }
  if (!out) throw ScenarioError(path + ": cannot write");
}

model_export::Demonstrations recordDemonstrations(const Scenario& scenario, const ModelView& model,
                                                  const std::string& urdf_path) {
  if (scenario.demonstration_starts.empty()) {
    throw ScenarioError(scenario.name + ": no [[demonstrations]] starts to record");
  }
  Scenario oracle = scenario;
  oracle.controller.kind = ControllerKind::kOracle;
  ArmScene scene(oracle, model, urdf_path);
  const GeometryTables& g = *model.geometry;
  model_export::Demonstrations demos;
  auto& m = demos.metadata;
  m.lambda = oracle.controller.lambda;
  m.depth_m = g.depth_m;
  m.camera = intrinsicsOf(g);
  m.desired_px = Eigen::Map<const FeatureVector>(g.desired_px).cast<double>();
  m.tag_size_m = g.tag_size_m;
  m.source = "ilvs-sim record-demos " + scenario.name + ": Simbody Panda, oracle of eq. 3";
  for (std::size_t d = 0; d < scenario.demonstration_starts.size(); ++d) {
    const RunResult run = scene.run(scenario.demonstration_starts[d]);
    for (const RunSample& s : run.samples) {
      if (!s.frame) continue;  // one sample per delivered camera frame
      model_export::DemoSample sample;
      sample.t_s = s.t_s;
      sample.demo = static_cast<int>(d);
      sample.e_px = s.measured_px - m.desired_px;  // the error the oracle acted on
      sample.v = s.twist;
      demos.samples.push_back(sample);
    }
  }
  return demos;
}

}  // namespace ilvs::sim
