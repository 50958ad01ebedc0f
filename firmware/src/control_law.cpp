#include "ilvs/control_law.hpp"

#include <algorithm>
#include <cmath>

namespace ilvs {

LawOutput computeLaw(const FeatureVector& s_px, const GeometryTables& geometry, const GmrView& gmr,
                     const LawConfig& config, LawState& state, Scalar dt, bool output_limited) {
  using PinvMap = Eigen::Map<const Eigen::Matrix<Scalar, kTwistDim, kFeatureDim, Eigen::RowMajor>>;
  LawOutput out;
  out.error_px = s_px - Eigen::Map<const FeatureVector>(geometry.desired_px);
  out.epsilon = PinvMap(&geometry.lplus[0][0]) * out.error_px;  // ε = L̂⁺ e (eq. 7)

  switch (config.mode) {
    case CompensationMode::kNone:
      out.compensation.setZero();
      break;
    case CompensationMode::kGmr:
      out.gmr_status = evaluateGmr(gmr, out.epsilon, out.compensation);  // ρ̂ = r_GMR(ε) (eq. 8)
      break;
    case CompensationMode::kIntegral: {
      for (int i = 0; i < kTwistDim; ++i) {
        const Scalar grown = state.integral(i) + out.epsilon(i) * dt;
        const bool winds_up = output_limited && std::abs(grown) > std::abs(state.integral(i));
        if (!winds_up) state.integral(i) = grown;
        const Scalar bound = config.integral_limit(i) / config.integral_gain;
        state.integral(i) = std::min(std::max(state.integral(i), -bound), bound);
      }
      out.compensation = -config.integral_gain * state.integral;  // ρ̂ = −k_i ∫ε dt
      break;
    }
  }
  out.velocity = -config.lambda * out.epsilon + out.compensation;  // v = −λ ε + ρ̂(ε) (eq. 5)
  return out;
}

}  // namespace ilvs
