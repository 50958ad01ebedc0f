// Scenario files (TOML): what a simulation run is made of. Format: docs/hostsim.md.
//
// Error contract: readScenario() throws ScenarioError naming the file, the line and the key
// ("similar.toml:12: conveyor.speed_mps: must be positive"); unknown keys are errors too, so a
// typo never silently falls back to a default.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "conveyor.hpp"
#include "ilvs/types.hpp"

namespace ilvs::sim {

class ScenarioError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

enum class FeatureSource { kIdeal, kRendered };
enum class ControllerKind { kOracle, kIbvs, kIntegral, kIlvs, kKalman, kIlvsPlus, kVisp };
const char* toString(ControllerKind kind);
// The firmware mode a controller kind runs (the oracle and ViSP's: none, they run in the simulation).
CompensationMode compensationModeOf(ControllerKind kind);
// The oracle (it needs the simulation's truth) and ViSP's law (hostsim/visp) run in the simulation's
// process, never behind the bus.
bool runsInSimulation(ControllerKind kind);

struct CameraSettings {
  double rate_hz = 30;
  double latency_s = 0;           // capture → features delivered to the controller
  FeatureSource source = FeatureSource::kIdeal;
  double pixel_noise_px = 0;      // ideal source: Gaussian σ per coordinate
  double decimate = 2;            // rendered source: libapriltag quad_decimate
  int threads = 1;                // rendered source: libapriltag threads (2 gain nothing on clean images)
  int supersample = 4;            // rendered source: samples per pixel side
  // The rendered source's sensor model (RenderedCamera, hostsim/sim/arm_scene.hpp); the ideal
  // source ignores it. All 0: the perfect instantaneous image.
  double image_noise = 0;         // σ of Gaussian per-pixel noise, in gray levels (0–255 image)
  double exposure_s = 0;          // exposure time; the frame integrates the scene over it, stamped at its middle
  int exposure_samples = 0;       // poses averaged over the exposure; 0: one per pixel of the tag's motion (2–32)
};

struct ControllerSettings {
  ControllerKind kind = ControllerKind::kIlvs;
  double lambda = 2;
  double integral_gain = 1;       // PI only [1/s²]
  double rate_hz = 500;
  // ViSP only: vpAdaptiveGain's (λ₀, λ∞, λ'₀) (hostsim/visp/visp_servo.hpp); unset: its default.
  std::optional<std::array<double, 3>> adaptive_gain;
};

using JointVector = Eigen::Matrix<double, 7, 1>;

struct Scenario {
  std::string name;
  std::string description;
  double duration_s = 10;
  // Not in files: end the run when the tag first leaves the view (a run that only decides success
  // or failure knows its outcome then; the experiments' many-run tables use it).
  bool stop_when_lost = false;
  std::uint64_t seed = 1;
  JointVector q0 = JointVector::Zero();
  std::vector<JointVector> demonstration_starts;  // record-demos: one demonstration per start
  ConveyorProfile conveyor{};
  double tag_yaw_rad = 0;  // the tag lies flat, printed upright with its x axis along world x rotated by this
  CameraSettings camera{};
  ControllerSettings controller{};
};

Scenario readScenario(const std::string& path);
Scenario parseScenario(const std::string& text, const std::string& name);

}  // namespace ilvs::sim
