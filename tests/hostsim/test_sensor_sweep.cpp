// Experiment 7's sensor sweeps (hostsim/experiments/sensor_sweep.hpp), reduced: one belt speed,
// one start, two levels, two controllers, through the same link as the main job's runs.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>

#include "arm_model.hpp"
#include "model/default_model.hpp"
#include "sensor_sweep.hpp"

namespace ilvs::sim {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

TEST(SensorSweep, MedianCountsALostStartAsInfinite) {
  EXPECT_EQ(sweepMedianPx({0.5, kInf, 0.2}), 0.5);
  EXPECT_EQ(sweepMedianPx({kInf, 0.2, kInf}), kInf) << "most starts lost: failed";
  EXPECT_DOUBLE_EQ(sweepMedianPx({0.2, 0.6}), 0.4);
  EXPECT_EQ(sweepMedianPx({0.2, kInf}), kInf) << "not NaN, as 0 × ∞ would give";
}

ExperimentOptions reducedOptions() {
  ExperimentOptions options;
  options.scenario_dir = ILVS_SCENARIO_DIR;
  options.urdf_path = defaultPandaUrdfPath();
  return options;  // no figures, no logs: nothing drawn, nothing written
}

SensorSweepOptions oneSpeedOneStart() {
  SensorSweepOptions sweep;
  sweep.speeds_mps = {0.05};  // slow enough for IBVS's lag (V/λ) to keep the tag in view
  sweep.starts = {{0.005, -0.005, 5}};
  sweep.controllers = {{"oracle (eq. 3)", ControllerKind::kOracle}, {"IBVS", ControllerKind::kIbvs}};
  return sweep;
}

TEST(SensorSweep, NoiseRaisesTheOraclesErrorAndEveryPointIsFinite) {
  SensorSweepOptions sweep = oneSpeedOneStart();
  sweep.noise_px = {0.1, 2.0};
  sweep.latency_sweep = false;
  std::ostringstream progress;
  const SensorSweepResult r = runSensorSweeps(defaultModel(), reducedOptions(), sweep, progress);
  ASSERT_EQ(r.runs, 4);
  ASSERT_EQ(r.noise.points.size(), 2u);
  EXPECT_TRUE(r.latency.levels.empty());
  for (std::size_t c = 0; c < 2; ++c) {
    for (const SweepPoint& p : r.noise.points[c][0]) {
      EXPECT_TRUE(std::isfinite(p.median_px)) << r.controllers[c].name;
      EXPECT_EQ(p.failed, 0);
      EXPECT_EQ(p.starts, 1);
    }
  }
  const double oracle_low = r.noise.points[0][0][0].median_px, oracle_high = r.noise.points[0][0][1].median_px;
  EXPECT_GT(oracle_high, 2 * oracle_low) << "20 × the corner noise";
  std::printf("oracle %.3f -> %.3f px, IBVS %.3f -> %.3f px\n", oracle_low, oracle_high, r.noise.points[1][0][0].median_px,
              r.noise.points[1][0][1].median_px);
  // Proportional: IBVS lags the belt by tens of pixels at either noise, far above the oracle.
  EXPECT_GT(r.noise.points[1][0][0].median_px, 5 * oracle_low);

  const std::string md = sensorSweepMarkdown(r, reducedOptions(), progress);
  EXPECT_NE(md.find("### Sensor: error against corner noise and latency"), std::string::npos);
  EXPECT_NE(md.find("Figures not drawn"), std::string::npos);
  EXPECT_NE(md.find("| oracle (eq. 3) | 0.05 m/s |"), std::string::npos) << md;
  EXPECT_EQ(md.find("sweep_latency"), std::string::npos) << "no latency sweep was run";
}

TEST(SensorSweep, LatencyRaisesTheOraclesErrorAndTheSharedSettingRunsOnce) {
  SensorSweepOptions sweep = oneSpeedOneStart();
  sweep.controllers.resize(1);
  sweep.noise_px = {0.3};  // the latency sweep's noise: its 0 ms is this setting
  sweep.latency_ms = {0, 100};
  std::ostringstream progress;
  const SensorSweepResult r = runSensorSweeps(defaultModel(), reducedOptions(), sweep, progress);
  ASSERT_EQ(r.runs, 2);
  const SweepPoint& none = r.latency.points[0][0][0];
  const SweepPoint& late = r.latency.points[0][0][1];
  ASSERT_TRUE(std::isfinite(none.median_px) && std::isfinite(late.median_px));
  EXPECT_EQ(r.noise.points[0][0][0].median_px, none.median_px);
  EXPECT_GT(late.median_px, none.median_px);
  std::printf("oracle at 0 ms %.3f px, at 100 ms %.3f px\n", none.median_px, late.median_px);
}

}  // namespace
}  // namespace ilvs::sim
