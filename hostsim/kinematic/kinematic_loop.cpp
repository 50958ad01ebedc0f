#include "kinematic_loop.hpp"

#include <cmath>
#include <memory>


namespace ilvs::sim {

std::vector<LoopSample> runLoop(KinematicCameraSim& sim, const GeometryTables& geometry, const LoopConfig& config,
                                const Policy& policy) {
  const double dt = 1.0 / config.control_rate_hz;
  const auto steps = static_cast<long>(std::llround(config.duration_s * config.control_rate_hz));
  const Features8d desired = Eigen::Map<const FeatureVector>(geometry.desired_px).cast<double>();
  std::vector<LoopSample> log;
  log.reserve(static_cast<std::size_t>(steps));
  std::uint8_t sequence = config.first_sequence;
  double next_frame_s = 0;
  for (long k = 0; k < steps; ++k) {
    const double t = k * dt;
    const auto now_us = static_cast<std::uint64_t>(std::llround(t * 1e6));
    LoopSample sample;
    sample.t_s = t;
    sample.visible = sim.project(sample.s_px);
    sample.error_rms_px = std::sqrt((sample.s_px - desired).squaredNorm() / kFeatureDim);
    FeatureSet set{};
    const FeatureSet* arrived = nullptr;
    if (t + 1e-9 >= next_frame_s) {
      next_frame_s += 1.0 / config.camera_rate_hz;
      if (sample.visible) {  // no detection, no features: nothing is sent
        set.sequence = sequence++;
        set.camera_time_ms = static_cast<std::uint16_t>((now_us / 1000) % 4096);
        for (int i = 0; i < kFeatureDim; ++i) set.corners_px[i] = static_cast<float>(sample.s_px(i));
        arrived = &set;
        sample.frame = true;
      }
    }
    sample.twist = policy(now_us, arrived, &sample.state);
    log.push_back(sample);
    sim.advance(sample.twist, dt);
  }
  return log;
}

double steadyStateErrorPx(const std::vector<LoopSample>& samples, double from_s) {
  double sum = 0;
  int count = 0;
  for (const LoopSample& s : samples) {
    if (s.t_s < from_s) continue;
    if (!s.visible) return -1;
    sum += s.error_rms_px;
    ++count;
  }
  return count > 0 ? sum / count : -1;
}

}  // namespace ilvs::sim
