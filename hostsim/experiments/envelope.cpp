#include "envelope.hpp"

#include <cmath>
#include <cstdio>
#include <limits>
#include <random>

#include "arm_scene.hpp"
#include "arm_sim.hpp"

namespace ilvs::sim {

namespace {
constexpr double kDeg = 3.14159265358979323846 / 180.0;
constexpr double kChangeRamp_s = 0.1;    // a belt's speed step takes a tenth of a second
constexpr double kStepChangeAt_s = 3.5;  // after the start's transient, early enough to judge the recovery
constexpr double kStopAt_s = 3.0, kStopRamp_s = 0.3, kRestartAt_s = 4.5, kRestartRamp_s = 0.5;
constexpr double kSlowRamp_s = 4.0;

// The run ends at 10 s or when the box has travelled the arm's reach, whichever comes first.
double durationFor(const ConveyorProfile& belt, const EnvelopeOptions& options) {
  double t = 0;
  while (t < options.max_duration_s && belt.distanceAt(t + 0.01) <= options.max_travel_m) t += 0.01;
  return std::floor(t * 100 + 0.5) / 100;
}
}  // namespace

const char* toString(SpeedProfile profile) {
  switch (profile) {
    case SpeedProfile::kConstant: return "constant";
    case SpeedProfile::kStep: return "step";
    case SpeedProfile::kStopAndRestart: return "stop and restart";
    case SpeedProfile::kSlowRamp: return "slow ramp";
  }
  return "?";
}

std::string EnvelopeCase::label() const {
  char text[160];
  const char* source = scenario.camera.source == FeatureSource::kRendered ? "rendered" : "ideal";
  switch (profile) {
    case SpeedProfile::kStep:
      std::snprintf(text, sizeof text, "step %.3f→%.3f m/s at %.1f s, yaw %+.0f°, %s", speed_mps, changed_speed_mps,
                    change_time_s, yaw_deg, source);
      break;
    case SpeedProfile::kStopAndRestart:
      std::snprintf(text, sizeof text, "%.3f m/s, stop at %.1f s, restart at %.1f s, yaw %+.0f°, %s", speed_mps, kStopAt_s,
                    change_time_s, yaw_deg, source);
      break;
    case SpeedProfile::kSlowRamp:
      std::snprintf(text, sizeof text, "ramp to %.3f m/s over %.0f s, yaw %+.0f°, %s", speed_mps, kSlowRamp_s, yaw_deg, source);
      break;
    case SpeedProfile::kConstant:
      std::snprintf(text, sizeof text, "%.3f m/s, yaw %+.0f°, %s", speed_mps, yaw_deg, source);
      break;
  }
  char sensor[96];
  if (scenario.camera.source == FeatureSource::kRendered) {
    std::snprintf(sensor, sizeof sensor, " (%.1f levels, %.0f ms exposure), %.0f Hz, %.0f ms", image_noise,
                  exposure_s * 1e3, rate_hz, latency_s * 1e3);
  } else {
    std::snprintf(sensor, sizeof sensor, " %.2f px, %.0f Hz, %.0f ms", noise_px, rate_hz, latency_s * 1e3);
  }
  return std::string(text) + sensor;
}

namespace {
// Fills the case's scenario from its parameters; false if the arm cannot reach its start.
bool completeCase(EnvelopeCase& c, const Scenario& base, double depth_m, ArmSim& arm, const EnvelopeOptions& options) {
  c.scenario = base;
  c.scenario.seed = options.seed * 1000 + static_cast<std::uint64_t>(c.id);  // the case's own noise
  c.scenario.name = "envelope_" + std::to_string(c.id);
  ConveyorProfile& belt = c.scenario.conveyor;
  belt.speed_changes.clear();
  belt.displacements.clear();
  belt.ramp_s = 1.0;
  belt.speed_mps = c.speed_mps;
  switch (c.profile) {
    case SpeedProfile::kConstant: c.change_time_s = -1; break;
    case SpeedProfile::kStep:
      c.change_time_s = kStepChangeAt_s;
      belt.speed_changes.push_back({kStepChangeAt_s, c.changed_speed_mps, kChangeRamp_s});
      break;
    case SpeedProfile::kStopAndRestart:
      c.change_time_s = kRestartAt_s;
      belt.speed_changes.push_back({kStopAt_s, 0.0, kStopRamp_s});
      belt.speed_changes.push_back({kRestartAt_s, c.speed_mps, kRestartRamp_s});
      break;
    case SpeedProfile::kSlowRamp:
      c.change_time_s = -1;
      belt.ramp_s = kSlowRamp_s;
      break;
  }
  c.scenario.duration_s = durationFor(belt, options);
  CameraSettings& camera = c.scenario.camera;
  const bool rendered = camera.source == FeatureSource::kRendered;
  camera.pixel_noise_px = rendered ? 0.0 : c.noise_px;
  camera.image_noise = rendered ? c.image_noise : 0.0;
  camera.exposure_s = rendered ? c.exposure_s : 0.0;
  camera.rate_hz = c.rate_hz;
  camera.latency_s = c.latency_s;
  // The start: the camera above the tag's centre at t = 0, offset and turned.
  const Eigen::Vector3d p = belt.start_m + Eigen::Vector3d(c.lateral_x_m, c.lateral_y_m, depth_m + c.above_m);
  const Eigen::Isometry3d target = cameraLookingDown(p, (90.0 + c.yaw_deg) * kDeg, c.tilt_x_deg * kDeg, c.tilt_y_deg * kDeg);
  const Eigen::VectorXd q = solveCameraPose(arm, target, base.q0);
  arm.setJointPositions(q);
  const Eigen::Isometry3d reached = arm.cameraPose();
  const double angle = Eigen::AngleAxisd(reached.linear().transpose() * target.linear()).angle();
  if (!((reached.translation() - p).norm() < 1e-6 && angle < 1e-6)) return false;
  c.scenario.q0 = q;
  return true;
}
}  // namespace

std::vector<EnvelopeCase> drawEnvelope(const Scenario& base, double depth_m, const std::string& urdf_path,
                                       const EnvelopeOptions& options) {
  ArmSim arm(urdf_path);
  std::mt19937_64 rng(options.seed);
  auto uniform = [&rng](double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); };
  std::mt19937_64 sensor_rng(options.seed ^ 0x5E4502ull);  // its own stream (envelope.hpp)
  auto sensor_uniform = [&sensor_rng](double lo, double hi) {
    return std::uniform_real_distribution<double>(lo, hi)(sensor_rng);
  };
  std::vector<EnvelopeCase> cases;
  for (int id = 0; id < options.count; ++id) {
    EnvelopeCase c;
    c.id = id;
    const double which = uniform(0, 1);
    if (which < 0.4) {
      c.profile = SpeedProfile::kConstant;
      c.speed_mps = uniform(0.02, 0.2);
    } else if (which < 0.6) {
      c.profile = SpeedProfile::kStep;
      c.speed_mps = uniform(0.07, 0.12);
      c.changed_speed_mps = c.speed_mps + (uniform(0, 1) < 0.5 ? -0.05 : 0.05);
    } else if (which < 0.8) {
      c.profile = SpeedProfile::kStopAndRestart;
      c.speed_mps = uniform(0.05, 0.15);
    } else {
      c.profile = SpeedProfile::kSlowRamp;
      c.speed_mps = uniform(0.05, 0.2);
    }
    const bool rendered = !options.ideal_only && uniform(0, 1) < options.rendered_fraction;
    // Drawn for every case, used or not, so that each case's sensor does not depend on the others'.
    const double noise_px = std::exp(sensor_uniform(std::log(0.1), std::log(2.0)));
    const double image_noise = sensor_uniform(0.5, 6.0);
    const double exposure_s = sensor_uniform(0.002, 0.012);
    const double rate_hz = sensor_uniform(15, 60);
    const double latency_s = sensor_uniform(0, 0.1);
    if (options.sensor) {
      c.noise_px = noise_px;
      c.image_noise = image_noise;
      c.exposure_s = exposure_s;
      c.rate_hz = rate_hz;
      c.latency_s = latency_s;
    } else {
      c.noise_px = options.pixel_noise_px;
    }
    bool solved = false;
    for (int attempt = 0; attempt < 50 && !solved; ++attempt) {
      c.lateral_x_m = uniform(-0.03, 0.03);
      c.lateral_y_m = uniform(-0.03, 0.03);
      c.above_m = uniform(0.0, 0.05);
      c.yaw_deg = uniform(-30, 30);
      c.tilt_x_deg = uniform(-8, 8);
      c.tilt_y_deg = uniform(-8, 8);
      Scenario with_source = base;
      with_source.camera.source = rendered ? FeatureSource::kRendered : FeatureSource::kIdeal;
      solved = completeCase(c, with_source, depth_m, arm, options);
    }
    if (!solved) throw ScenarioError("envelope case " + std::to_string(id) + ": no joint configuration reaches its start");
    cases.push_back(c);
  }
  return cases;
}

EnvelopeCase envelopeCase(const Scenario& base, double depth_m, const std::string& urdf_path, EnvelopeCase c,
                          const EnvelopeOptions& options) {
  ArmSim arm(urdf_path);
  if (!completeCase(c, base, depth_m, arm, options)) {
    throw ScenarioError("envelope case " + std::to_string(c.id) + ": no joint configuration reaches its start");
  }
  return c;
}

double recoveredAfterChangeS(const EnvelopeCase& c, const RunResult& result, double px) {
  if (c.change_time_s < 0) return std::numeric_limits<double>::quiet_NaN();
  double since = -1;  // the start of the stretch below `px` that lasts to the end
  for (const RunSample& s : result.samples) {
    if (s.t_s < c.change_time_s) continue;
    const bool good = s.visible && s.error_rms_px < px;
    if (!good) since = -1;
    else if (since < 0) since = s.t_s;
  }
  return since < 0 ? -1 : since - c.change_time_s;
}

}  // namespace ilvs::sim
