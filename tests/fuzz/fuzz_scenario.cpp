// libFuzzer harness: scenario TOML → parseScenario(). ScenarioError is the documented refusal; any
// other exception, a crash, a sanitizer report, or a value outside what the loader promises
// (docs/hostsim.md: every value finite and in range, the belt direction a unit vector) is a finding.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <string>

#include "fuzz_check.hpp"
#include "scenario.hpp"

namespace sim = ilvs::sim;

namespace {

bool positive(double value) { return std::isfinite(value) && value > 0; }
bool nonNegative(double value) { return std::isfinite(value) && value >= 0; }

void checkParsed(const sim::Scenario& s) {
  FUZZ_CHECK(positive(s.duration_s));
  FUZZ_CHECK(s.q0.allFinite());
  for (const sim::JointVector& q : s.demonstration_starts) FUZZ_CHECK(q.allFinite());
  FUZZ_CHECK(std::isfinite(s.tag_yaw_rad));

  const sim::ConveyorProfile& belt = s.conveyor;
  FUZZ_CHECK(nonNegative(belt.speed_mps) && nonNegative(belt.ramp_s));
  FUZZ_CHECK(belt.direction.allFinite() && std::fabs(belt.direction.norm() - 1.0) <= 1e-9);
  FUZZ_CHECK(belt.start_m.allFinite());
  for (const sim::SuddenDisplacement& d : belt.displacements) FUZZ_CHECK(nonNegative(d.time_s) && d.offset_m.allFinite());

  const sim::CameraSettings& camera = s.camera;
  FUZZ_CHECK(positive(camera.rate_hz) && nonNegative(camera.latency_s) && nonNegative(camera.pixel_noise_px));
  FUZZ_CHECK(positive(camera.decimate));
  FUZZ_CHECK(camera.threads >= 1 && camera.threads <= 64 && camera.supersample >= 1 && camera.supersample <= 16);
  FUZZ_CHECK(camera.source == sim::FeatureSource::kIdeal || camera.source == sim::FeatureSource::kRendered);
  FUZZ_CHECK(nonNegative(camera.image_noise));
  FUZZ_CHECK(nonNegative(camera.exposure_s) && camera.exposure_s <= 0.05);
  FUZZ_CHECK(camera.exposure_samples >= 0 && camera.exposure_samples <= 32);

  const sim::ControllerSettings& controller = s.controller;
  FUZZ_CHECK(positive(controller.lambda) && positive(controller.integral_gain) && positive(controller.rate_hz));
  FUZZ_CHECK(std::string(sim::toString(controller.kind)) != "unknown");
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    checkParsed(sim::parseScenario(text, "fuzz.toml"));
  } catch (const sim::ScenarioError&) {
  }
  return 0;
}
