#include "oracle_demos.hpp"


namespace ilvs::sim {

model_export::Demonstrations recordOracleDemos(const ModelView& model, const OracleDemoConfig& config) {
  const GeometryTables& g = *model.geometry;
  model_export::Demonstrations demos;
  auto& m = demos.metadata;
  m.lambda = g.lambda;
  m.depth_m = g.depth_m;
  m.camera = {g.camera.fx_px, g.camera.fy_px, g.camera.cx_px, g.camera.cy_px, g.camera.width_px, g.camera.height_px};
  for (int i = 0; i < kFeatureDim; ++i) m.desired_px(i) = g.desired_px[i];
  m.tag_size_m = g.tag_size_m;
  m.source = "ilvs-demo record-demos: kinematic camera, oracle of eq. 3, belt 0 -> " +
             std::to_string(config.belt_speed_mps) + " m/s";

  KinematicCameraConfig plant_config;
  plant_config.camera = m.camera;
  plant_config.tag_size_m = g.tag_size_m;
  plant_config.conveyor.speed_mps = config.belt_speed_mps;
  plant_config.conveyor.ramp_s = config.belt_ramp_s;
  const double control_rate_hz = 500;
  for (std::size_t d = 0; d < config.starts.size(); ++d) {
    KinematicCameraSim plant(plant_config);
    plant.reset(Vec3(0, 0, g.depth_m) + config.starts[d], KinematicCameraSim::lookingDown());
    LoopConfig loop;
    loop.duration_s = config.duration_s;
    loop.camera_rate_hz = config.camera_rate_hz;
    loop.control_rate_hz = control_rate_hz;
    const auto rate = [&plant] { return plant.featureRateFromTarget(); };
    const auto log = runLoop(plant, g, loop, oraclePolicy(rate, model, g.lambda, control_rate_hz));
    // One sample per camera frame: the error measured in that frame and the twist commanded on it.
    for (const LoopSample& s : log) {
      if (!s.frame) continue;
      model_export::DemoSample sample;
      sample.t_s = s.t_s;
      sample.demo = static_cast<int>(d);
      sample.e_px = s.s_px - m.desired_px;
      sample.v = s.twist;
      demos.samples.push_back(sample);
    }
  }
  return demos;
}

}  // namespace ilvs::sim
