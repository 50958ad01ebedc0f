#include "ilvs_plus_replay.hpp"

#include <cmath>
#include <cstdio>

namespace ilvs::sim {

std::vector<ReplayedStep> replayIlvsPlus(const RunResult& run, const ModelView& model, double control_rate_hz, double lambda) {
  std::vector<ReplayedStep> steps(run.samples.size());
  if (model.plus == nullptr) return steps;
  LawConfig config;
  config.mode = CompensationMode::kIlvsPlus;
  config.lambda = static_cast<Scalar>(lambda);
  setIlvsPlusFilters(*model.geometry, *model.plus, config);
  LawState state;
  FeatureVector s_px = FeatureVector::Zero();
  bool seen = false;
  SetTiming timing;
  Twist previous = Twist::Zero();
  const auto dt = static_cast<Scalar>(1.0 / control_rate_hz);
  for (std::size_t k = 0; k < run.samples.size(); ++k) {
    const RunSample& sample = run.samples[k];
    if (sample.frame) {
      s_px = sample.measured_px.cast<Scalar>();
      seen = true;
      // As the controller measures it: its step time (the simulation's) less the camera time.
      const auto now_ms = static_cast<std::uint32_t>(std::llround(sample.t_s * 1e6) / 1000 % kCameraClockModulo_ms);
      timing.camera_time_ms = sample.camera_time_ms;
      timing.age_known = true;
      timing.age_s = Scalar(cameraTimeDifferenceMs(now_ms, sample.camera_time_ms)) * Scalar(1e-3);
    }
    if (seen) {
      computeLawInto(s_px, model, config, state, dt, false, sample.frame, previous, steps[k].law, timing);
      steps[k].law_evaluated = true;
    }
    previous = sample.twist.cast<Scalar>();  // what moved the camera until the next step
  }
  return steps;
}

void appendIlvsPlusSamples(const RunResult& run, const ModelView& model, double control_rate_hz, double lambda, int demo,
                           model_export::PlusSamples& out) {
  const std::vector<ReplayedStep> steps = replayIlvsPlus(run, model, control_rate_hz, lambda);
  using PinvMap = Eigen::Map<const Eigen::Matrix<Scalar, kTwistDim, kFeatureDim, Eigen::RowMajor>>;
  const PinvMap lplus(&model.geometry->lplus[0][0]);
  for (std::size_t k = 0; k < steps.size(); ++k) {
    const RunSample& sample = run.samples[k];
    if (!sample.frame || !steps[k].law_evaluated || !sample.visible) continue;
    // A slow filter restarted within T_u is still the fast one's copy: its label (τ* = ½ at the
    // restart, Δ = 0) says nothing of whether a settled slow filter is right, and DAgger rounds'
    // runs are full of them. Left out, the trust near Δ = 0 is learned from settled filters.
    if (steps[k].law.slow_settling) continue;
    model_export::PlusSample s;
    s.t_s = sample.t_s;
    s.demo = demo;
    s.epsilon = steps[k].law.epsilon.cast<double>();
    s.fast = steps[k].law.fast_motion.cast<double>();
    s.slow = steps[k].law.slow_motion.cast<double>();
    // x is formed where the trust is evaluated: this set's own step, or the next one.
    std::size_t evaluated = k;
    while (evaluated < steps.size() && !(steps[evaluated].law_evaluated && steps[evaluated].law.trust_evaluated)) ++evaluated;
    if (evaluated >= steps.size() || evaluated > k + 1) continue;
    s.input = steps[evaluated].law.trust_input.cast<double>();
    s.noise_px = steps[k].law.noise_px;
    s.latency_s = steps[k].law.latency_s;
    s.period_s = steps[k].law.period_s;
    s.rho = -(lplus * sample.target_rate_px_s.cast<Scalar>()).cast<double>();  // ρ* = −L̂⁺ ∂e/∂t (eq. 3)
    out.samples.push_back(s);
  }
}

model_export::PlusSamples emptyIlvsPlusSamples(const ModelView& model, const IlvsPlusTables& filters, const std::string& source) {
  model_export::PlusSamples out;
  const GeometryTables& g = *model.geometry;
  out.metadata.lambda = g.lambda;
  out.metadata.depth_m = g.depth_m;
  out.metadata.camera = {g.camera.fx_px, g.camera.fy_px, g.camera.cx_px, g.camera.cy_px, g.camera.width_px, g.camera.height_px};
  out.metadata.desired_px = Eigen::Map<const FeatureVector>(g.desired_px).cast<double>();
  out.metadata.tag_size_m = g.tag_size_m;
  out.metadata.source = source;
  for (int i = 0; i < kTwistDim; ++i) {
    out.filters.fast_process_noise[i] = filters.fast_process_noise[i];
    out.filters.slow_process_noise[i] = filters.slow_process_noise[i];
    out.filters.measurement_variance[i] = filters.measurement_variance[i];
  }
  out.filters.error_gain = filters.error_gain;
  out.filters.input_normalized = filters.input_normalized;
  out.filters.estimate_noise = filters.estimate_noise;
  out.filters.delay_update = filters.delay_update;
  return out;
}

void writeIlvsPlusLawLog(const std::string& path, const RunResult& result, const ModelView& model,
                 const Scenario& sc) {
  if (sc.controller.kind != ControllerKind::kIlvsPlus) throw ScenarioError("--law-log needs an ilvs-plus run");
  const auto steps = replayIlvsPlus(result, model, sc.controller.rate_hz, sc.controller.lambda);
  std::FILE* out = std::fopen(path.c_str(), "w");
  if (out == nullptr) throw ScenarioError(path + ": cannot write");
  std::fprintf(out, "time_s,frame,error_rms_px");
  for (const char* name : {"eps", "fast", "slow", "rho"}) {
    for (int i = 0; i < kTwistDim; ++i) std::fprintf(out, ",%s%d", name, i);
  }
  std::fprintf(out, ",trust,fade,slow_weight,noise_px,latency_s,period_s,sensor_outside\n");
  for (std::size_t k = 0; k < steps.size(); ++k) {
    if (!steps[k].law_evaluated) continue;
    const LawOutput& law = steps[k].law;
    std::fprintf(out, "%.3f,%d,%.4f", result.samples[k].t_s, int(result.samples[k].frame), result.samples[k].error_rms_px);
    for (const Twist* v : {&law.epsilon, &law.fast_motion, &law.slow_motion, &law.compensation}) {
      for (int i = 0; i < kTwistDim; ++i) std::fprintf(out, ",%.7g", double((*v)(i)));
    }
    std::fprintf(out, ",%.4f,%.4f,%.4f,%.4f,%.4f,%.4f,%d\n", double(law.trust), double(law.fade), double(law.slow_weight),
                 double(law.noise_px), double(law.latency_s), double(law.period_s), int(law.sensor_outside));
  }
  if (std::fclose(out) != 0) throw ScenarioError(path + ": cannot write");
}


}  // namespace ilvs::sim
