// Gaussian Mixture Regression over static tables: ρ̂ = r_GMR(ε) (paper eq. 8), 6 → 6.
//
// A GMM over the joint (ε, ρ) with K components gives, for each component k,
//   h_k(ε) ∝ π_k 𝒩(ε; μ_ε,k, Σ_εε,k)                       (responsibility)
//   ρ_k(ε) = μ_ρ,k + Σ_ρε,k Σ_εε,k⁻¹ (ε − μ_ε,k)            (conditional mean)
//   ρ̂(ε)  = Σ_k h_k(ε) ρ_k(ε) / Σ_k h_k(ε).
// Everything that does not depend on ε is precomputed offline into GmrComponentT:
//   input_mean     = μ_ε,k
//   input_inv_chol = C_k⁻¹, lower triangular, where Σ_εε,k = C_k C_kᵀ
//   log_weight     = log π_k − ½ log det Σ_εε,k   (the common −3 log 2π is dropped)
//   gain           = Σ_ρε,k Σ_εε,k⁻¹               (regression matrix)
//   output_mean    = μ_ρ,k                          (offset of the local linear model at μ_ε,k)
// so log h_k = log_weight − ½ ‖C_k⁻¹ (ε − μ_ε,k)‖² up to a common constant.
//
// The GMM may have been fitted on standardized data; then ε is mapped in with
//   ε_std = (ε − input_shift) ⊙ input_inv_scale   and   ρ = output_shift + output_scale ⊙ ρ_std.
//
// Numerics: responsibilities are normalized in the log domain (log-sum-exp), so an input far
// from every component still gives a defined output (the nearest component in Mahalanobis
// distance dominates). A finite standardized input is clamped to ±kGmrInputClampStd so no square
// overflows in float; a non-finite input is refused (kNonFinite). The output is checked:
// evaluateGmr() never returns a non-finite value.
//
// Real-time: evaluateGmr() runs in the control loop; it does not allocate, block or log.
// Invariants of the tables (K ≥ 1, finite values, C⁻¹ lower triangular with positive diagonal)
// are checked once at init by validateGmr() (model.hpp), not per call.
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>

#include <Eigen/Core>

#include "ilvs/types.hpp"

namespace ilvs {

inline constexpr int kGmrDim = 6;
inline constexpr int kGmrMaxComponents = 32;
// [std] Standardized inputs beyond this are clamped: far enough to keep the regression's
// behaviour for any plausible input, small enough that squared distances stay finite in float.
inline constexpr double kGmrInputClampStd = 1.0e4;
// Components whose log-responsibility is this far below the best contribute < 1e-26 relative.
inline constexpr double kGmrNegligibleLogRatio = 60.0;

// Matrices are stored column-major ([column][row]): a matrix-vector product is then a sum of
// scaled columns, which vectorizes (~1.8× faster than row-major dot products on x86-64).
template <typename T> struct GmrComponentT {
  T input_mean[kGmrDim];
  T input_inv_chol[kGmrDim][kGmrDim];  // column-major, lower triangular: [c][r] == 0 for r < c
  T log_weight;
  T gain[kGmrDim][kGmrDim];  // column-major
  T output_mean[kGmrDim];
};

template <typename T> struct GmrScalingT {
  T input_shift[kGmrDim];
  T input_inv_scale[kGmrDim];
  T output_shift[kGmrDim];
  T output_scale[kGmrDim];
};

// Non-owning view on tables that live in flash (or wherever the caller keeps them).
template <typename T> struct GmrViewT {
  const GmrScalingT<T>* scaling = nullptr;
  const GmrComponentT<T>* components = nullptr;
  int count = 0;
  bool empty() const { return count == 0 || components == nullptr || scaling == nullptr; }
};

using GmrComponent = GmrComponentT<Scalar>;
using GmrScaling = GmrScalingT<Scalar>;
using GmrView = GmrViewT<Scalar>;

enum class GmrStatus : std::uint8_t { kOk, kNoModel, kNonFinite };

// ρ̂ = r_GMR(ε). On kOk `rho` is finite; otherwise `rho` is set to zero.
template <typename T>
GmrStatus evaluateGmr(const GmrViewT<T>& model, const Eigen::Matrix<T, kGmrDim, 1>& epsilon,
                      Eigen::Matrix<T, kGmrDim, 1>& rho) {
  using Vec = Eigen::Matrix<T, kGmrDim, 1>;
  using MatMap = Eigen::Map<const Eigen::Matrix<T, kGmrDim, kGmrDim, Eigen::ColMajor>>;
  using VecMap = Eigen::Map<const Vec>;
  rho.setZero();
  if (model.empty() || model.count > kGmrMaxComponents) return GmrStatus::kNoModel;

  if (!epsilon.allFinite()) return GmrStatus::kNonFinite;  // garbage in is reported, not clamped

  const GmrScalingT<T>& scaling = *model.scaling;
  const T clamp = T(kGmrInputClampStd);
  const Vec x = ((epsilon - VecMap(scaling.input_shift)).cwiseProduct(VecMap(scaling.input_inv_scale)))
                    .cwiseMax(-clamp)
                    .cwiseMin(clamp);
  if (!x.allFinite()) return GmrStatus::kNonFinite;

  // Pass 1: log-responsibilities (and the centred inputs, reused in pass 2).
  T log_h[kGmrMaxComponents];
  Vec centred[kGmrMaxComponents];
  T best = -std::numeric_limits<T>::infinity();
  for (int k = 0; k < model.count; ++k) {
    const GmrComponentT<T>& c = model.components[k];
    centred[k] = x - VecMap(c.input_mean);
    const Vec whitened = MatMap(&c.input_inv_chol[0][0]) * centred[k];  // a full product: the zeros cost less than a triangular loop
    log_h[k] = c.log_weight - T(0.5) * whitened.squaredNorm();
    if (log_h[k] > best) best = log_h[k];
  }
  if (!std::isfinite(best)) return GmrStatus::kNonFinite;

  // Pass 2: ρ_std = Σ h_k ρ_k / Σ h_k with h_k = exp(log h_k − best) ∈ (0, 1]; the best has h = 1.
  Vec weighted = Vec::Zero();
  T total = T(0);
  for (int k = 0; k < model.count; ++k) {
    const T log_ratio = log_h[k] - best;
    if (log_ratio < -T(kGmrNegligibleLogRatio)) continue;
    const T h = std::exp(log_ratio);
    const GmrComponentT<T>& c = model.components[k];
    weighted += h * (VecMap(c.output_mean) + MatMap(&c.gain[0][0]) * centred[k]);
    total += h;
  }
  const Vec out = VecMap(scaling.output_shift) + VecMap(scaling.output_scale).cwiseProduct(weighted / total);
  if (!out.allFinite()) return GmrStatus::kNonFinite;
  rho = out;
  return GmrStatus::kOk;
}

}  // namespace ilvs
