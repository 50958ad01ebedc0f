#include "ilvs_plus_replay.hpp"

namespace ilvs::sim {

std::vector<ReplayedStep> replayIlvsPlus(const RunResult& run, const ModelView& model, double control_rate_hz, double lambda) {
  std::vector<ReplayedStep> steps(run.samples.size());
  if (model.plus == nullptr) return steps;
  LawConfig config;
  config.mode = CompensationMode::kIlvsPlus;
  config.lambda = static_cast<Scalar>(lambda);
  setIlvsPlusFilters(*model.plus, config);
  LawState state;
  FeatureVector s_px = FeatureVector::Zero();
  bool seen = false;
  Twist previous = Twist::Zero();
  const auto dt = static_cast<Scalar>(1.0 / control_rate_hz);
  for (std::size_t k = 0; k < run.samples.size(); ++k) {
    const RunSample& sample = run.samples[k];
    if (sample.frame) {
      s_px = sample.measured_px.cast<Scalar>();
      seen = true;
    }
    if (seen) {
      computeLawInto(s_px, model, config, state, dt, false, sample.frame, previous, steps[k].law);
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
    model_export::PlusSample s;
    s.t_s = sample.t_s;
    s.demo = demo;
    s.epsilon = steps[k].law.epsilon.cast<double>();
    s.fast = steps[k].law.fast_motion.cast<double>();
    s.slow = steps[k].law.slow_motion.cast<double>();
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
  return out;
}

}  // namespace ilvs::sim
