#include "arm_scene.hpp"

#include <cmath>
#include <cstdio>
#include <deque>
#include <optional>
#include <fstream>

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
  Impl(const CameraSettings& c, const GeometryTables& g, const SimulationOptions& o)
      : renderer(intrinsicsOf(g), renderConfig(c, g, o)), detector(TagDetectorPool::process().acquire(detectConfig(c))),
        in_window(o.detect_in_window) {}
};

RenderedCamera::RenderedCamera(const CameraSettings& camera, const GeometryTables& geometry,
                               const SimulationOptions& options)
    : impl_(std::make_unique<Impl>(camera, geometry, options)) {}
RenderedCamera::~RenderedCamera() = default;

bool RenderedCamera::capture(const Eigen::Isometry3d& cam_T_tag, Features8d& corners_px) {
  // Beyond the rendered region the image is the background: detected within it, the same corners.
  const GrayImage& image = impl_->renderer.render(cam_T_tag);
  const TagRenderer::Rect r = impl_->renderer.lastRegion();
  const int id = impl_->renderer.config().tag_id;
  return impl_->in_window ? impl_->detector->detectWithin(image, r.x0, r.y0, r.x1, r.y1, id, corners_px)
                          : impl_->detector->detectWithin(image, r.x1, r.y1, id, corners_px);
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
    if (s.camera.source == FeatureSource::kRendered) rendered = std::make_unique<RenderedCamera>(s.camera, *m.geometry, o);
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

  for (long k = 0; k < ticks; ++k) {
    now_s = k * kTick_s;
    const Eigen::Isometry3d world_T_cam = s.arm.cameraPose();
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
      } else {
        found = s.rendered->capture(cam_T_tag, measured);
      }
      if (found) {
        FeatureSet set{};
        set.sequence = sequence++;
        set.camera_time_ms = static_cast<std::uint16_t>(std::llround(now_s * 1000.0)) % 4096u;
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
