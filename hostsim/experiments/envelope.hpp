// The operating envelope a generalizing controller must cover, as seeded random cases: the belt's
// speed and profile, the camera's start and the features' source. Used to record ILVS+'s
// demonstrations (one seed) and to evaluate every controller on it (another seed).
//
// Envelope:
// - belt speed constant in 0.02–0.2 m/s, or a profile: a step of ±0.05 m/s, a stop and a restart,
//   a slow ramp; every run ends before the box has travelled 1 m (the arm's reach) or at 10 s;
// - camera start: lateral ±3 cm, 0–5 cm above Z*, yaw ±30° about the optical axis from the
//   demonstrated orientation, tilt ±8° about each of the camera's x and y axes;
// - features: the ideal projection with corner noise, or rendered images with AprilTag detection
//   (a fraction of the cases) through a sensor model (per-pixel noise, exposure blur);
// - the sensor, drawn per case (`EnvelopeOptions::sensor`): corner noise 0.1–2 px (log-uniform),
//   rendered images' pixel noise 0.5–6 gray levels and exposure 2–12 ms, camera rate 15–60 Hz,
//   latency 0–100 ms; from a random stream of its own, so that the other dimensions of a seed's
//   cases are those drawn without it. Without: 0.3 px at 30 Hz, no latency, a perfect image.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "scenario.hpp"

namespace ilvs::sim {

enum class SpeedProfile { kConstant, kStep, kStopAndRestart, kSlowRamp };
const char* toString(SpeedProfile profile);

struct EnvelopeCase {
  int id = 0;
  SpeedProfile profile = SpeedProfile::kConstant;
  double speed_mps = 0.1;       // the speed after the start ramp
  double change_time_s = -1;    // kStep, kStopAndRestart: when the speed changes (−1: never)
  double changed_speed_mps = 0; // kStep: the speed after the step
  double lateral_x_m = 0, lateral_y_m = 0, above_m = 0;
  double yaw_deg = 0, tilt_x_deg = 0, tilt_y_deg = 0;
  // The sensor: corner noise (ideal features) [px], pixel noise (rendered) [gray levels], exposure
  // (rendered) [s], rate [Hz], latency [s].
  double noise_px = 0.3, image_noise = 0, exposure_s = 0, rate_hz = 30, latency_s = 0;
  Scenario scenario;            // complete: duration, belt, camera, q0 solved for the start pose
  std::string label() const;    // "step 0.11→0.16 m/s, yaw −12°, ideal"
};

struct EnvelopeOptions {
  int count = 200;
  std::uint64_t seed = 11;
  double rendered_fraction = 0.15;  // cases with rendered images and AprilTag detection
  bool ideal_only = false;          // demonstrations: the ideal projection only
  double pixel_noise_px = 0.3;      // ideal features, without `sensor`
  bool sensor = true;               // the sensor drawn per case (above); false: the fixed one
  double max_travel_m = 1.0;        // the arm's reach along the belt
  double max_duration_s = 10.0;
};

// `base` gives the work cell (belt placement, camera, controller settings), `depth_m` Z* (the
// model's), `urdf_path` the arm the start poses are solved on. Deterministic for a seed. Throws
// ScenarioError if no joint configuration reaches a drawn start (it redraws first, 50 times).
std::vector<EnvelopeCase> drawEnvelope(const Scenario& base, double depth_m, const std::string& urdf_path,
                                       const EnvelopeOptions& options);

// One case from its parameters (id, profile, speeds, start offsets and angles; the features'
// source from `base`), completed as drawEnvelope() completes its own: the reduced CI check's cases.
EnvelopeCase envelopeCase(const Scenario& base, double depth_m, const std::string& urdf_path, EnvelopeCase parameters,
                          const EnvelopeOptions& options);

// When a case's speed change has been tracked again: the first time after the change from which
// the error stays below `px` to the end; −1 if it never does, NaN for a case without a change.
double recoveredAfterChangeS(const EnvelopeCase& c, const struct RunResult& result, double px);

}  // namespace ilvs::sim
