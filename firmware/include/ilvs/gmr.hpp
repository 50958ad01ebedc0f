// Gaussian Mixture Regression over static tables: ρ̂ = r_GMR(ε) (paper eq. 8), 6 → 6, and the
// same regression for other input and output sizes (the model's tables say which, model.hpp):
// ILVS+ regresses its correction on (ε, Δ), 12 → 6 (control_law.hpp).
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
// so log h_k = log_weight − ½ ‖C_k⁻¹ (ε − μ_ε,k)‖² up to a common constant, and
//   log p(ε) = log Σ_k h_k                          (the GMM's density of the input, in standardized
//                                                    units, without the common −(n/2) log 2π)
// comes out of the same log-sum-exp: how far an input is from everything the model was trained on.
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
#include <cstring>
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
template <typename T, int In = kGmrDim, int Out = kGmrDim> struct GmrComponentT {
  T input_mean[In];
  T input_inv_chol[In][In];  // column-major, lower triangular: [c][r] == 0 for r < c
  T log_weight;
  T gain[In][Out];  // column-major
  T output_mean[Out];
};

template <typename T, int In = kGmrDim, int Out = kGmrDim> struct GmrScalingT {
  T input_shift[In];
  T input_inv_scale[In];
  T output_shift[Out];
  T output_scale[Out];
};

// Non-owning view on tables that live in flash (or wherever the caller keeps them).
template <typename T, int In = kGmrDim, int Out = kGmrDim> struct GmrViewT {
  static constexpr int kInputDim = In;
  static constexpr int kOutputDim = Out;
  const GmrScalingT<T, In, Out>* scaling = nullptr;
  const GmrComponentT<T, In, Out>* components = nullptr;
  int count = 0;
  bool empty() const { return count == 0 || components == nullptr || scaling == nullptr; }
};

using GmrComponent = GmrComponentT<Scalar>;
using GmrScaling = GmrScalingT<Scalar>;
using GmrView = GmrViewT<Scalar>;

enum class GmrStatus : std::uint8_t { kOk, kNoModel, kNonFinite };

// Two kernels compute the same regression, each fastest on its kind of FPU:
// - vector (SSE2, NEON): Eigen's full 6 × 6 products, zeros of C⁻¹ included, and std::exp;
// - scalar (Cortex-M7): the triangular whitening product (the 15 zeros of C⁻¹ skipped),
//   h_k ρ_k accumulated as a sum of scaled columns with few live registers (no spills), and
//   expNonPositive(). Measured on each: docs/cross_targets.md.
// The skipped terms are exact zeros, so the kernels differ only by rounding (tests compare them).
#if defined(__SSE2__) || defined(__ARM_NEON)
inline constexpr bool kGmrScalarKernel = false;
#else
inline constexpr bool kGmrScalarKernel = true;
#endif

namespace detail {

// exp(x) for x ∈ [−kGmrNegligibleLogRatio, 0], the only range the GMR needs, in float:
// exp(x) = 2ⁿ exp(r), n = round(x / ln 2), r = x − n ln 2 ∈ [−ln 2 / 2, ln 2 / 2], exp(r) by its
// Taylor series to r⁷ (truncation < 5e-9 relative): within 2 ulp of exp (test_gmr), about 20
// instructions on a Cortex-M7 against ~34 for newlib's general expf.
inline float expNonPositive(float x) {
  constexpr float kLog2e = 1.44269504088896341f;
  constexpr float kLn2High = 0.693145751953125f;      // ln 2 to 15 significant bits: n · kLn2High is exact
  constexpr float kLn2Low = 1.42860682030941723e-6f;  // ln 2 − kLn2High
  const int n = static_cast<int>(x * kLog2e - 0.5f);  // x ≤ 0: truncation is ceil, so this rounds
  const float r = (x - static_cast<float>(n) * kLn2High) - static_cast<float>(n) * kLn2Low;
  float p = 1.0f / 5040.0f;
  p = p * r + 1.0f / 720.0f;
  p = p * r + 1.0f / 120.0f;
  p = p * r + 1.0f / 24.0f;
  p = p * r + 1.0f / 6.0f;
  p = p * r + 0.5f;
  p = p * r + 1.0f;
  p = p * r + 1.0f;
  // 2ⁿ from its bits; n ≥ −87 for x ≥ −60, so 2ⁿ is a normal float.
  const std::uint32_t bits = static_cast<std::uint32_t>(n + 127) << 23;
  float scale;
  std::memcpy(&scale, &bits, sizeof scale);
  return p * scale;
}
inline double expNonPositive(double x) { return std::exp(x); }

template <bool kScalar, typename T, int In, int Out>
GmrStatus evaluateGmrWith(const GmrViewT<T, In, Out>& model, const Eigen::Matrix<T, In, 1>& epsilon,
                          Eigen::Matrix<T, Out, 1>& rho, T* log_density = nullptr) {
  using Vec = Eigen::Matrix<T, In, 1>;
  using OutVec = Eigen::Matrix<T, Out, 1>;
  using VecMap = Eigen::Map<const Vec>;
  using OutMap = Eigen::Map<const OutVec>;
  using MatMap = Eigen::Map<const Eigen::Matrix<T, In, In, Eigen::ColMajor>>;
  // Column-major; with one output row the [In][1] table is that row, which Eigen must call row-major.
  using GainMap = Eigen::Map<const Eigen::Matrix<T, Out, In, Out == 1 ? Eigen::RowMajor : Eigen::ColMajor>>;
  rho.setZero();
  if (model.empty() || model.count > kGmrMaxComponents) return GmrStatus::kNoModel;

  if (!epsilon.allFinite()) return GmrStatus::kNonFinite;  // garbage in is reported, not clamped

  const GmrScalingT<T, In, Out>& scaling = *model.scaling;
  const T clamp = T(kGmrInputClampStd);
  const Vec x = ((epsilon - VecMap(scaling.input_shift)).cwiseProduct(VecMap(scaling.input_inv_scale)))
                    .cwiseMax(-clamp)
                    .cwiseMin(clamp);
  if (!x.allFinite()) return GmrStatus::kNonFinite;

  // Pass 1: log h_k = log_weight_k − ½ ‖C_k⁻¹ d_k‖², d_k = x − μ_ε,k (kept for pass 2).
  T log_h[kGmrMaxComponents];
  Vec centred[kGmrMaxComponents];
  T best = -std::numeric_limits<T>::infinity();
  for (int k = 0; k < model.count; ++k) {
    const GmrComponentT<T, In, Out>& c = model.components[k];
    centred[k] = x - VecMap(c.input_mean);
    T squared_norm;
    if constexpr (kScalar) {
      // Row by row, (C⁻¹ d)_row = Σ_{col ≤ row} C⁻¹[row][col] d_col, fully unrolled: d stays in
      // registers and each term is one load and one fused multiply-add (no stored partial sums).
      squared_norm = T(0);
#pragma GCC unroll 16
      for (int row = 0; row < In; ++row) {
        T w = T(0);
#pragma GCC unroll 16
        for (int col = 0; col <= row; ++col) w += c.input_inv_chol[col][row] * centred[k](col);
        squared_norm += w * w;
      }
    } else {
      squared_norm = (MatMap(&c.input_inv_chol[0][0]) * centred[k]).squaredNorm();
    }
    log_h[k] = c.log_weight - T(0.5) * squared_norm;
    if (log_h[k] > best) best = log_h[k];
  }
  if (!std::isfinite(best)) return GmrStatus::kNonFinite;

  // Pass 2: ρ_std = Σ h_k ρ_k / Σ h_k with h_k = exp(log h_k − best) ∈ (0, 1] (the best has h = 1)
  // and ρ_k = μ_ρ,k + gain_k d_k.
  OutVec weighted = OutVec::Zero();
  T total = T(0);
  for (int k = 0; k < model.count; ++k) {
    const T log_ratio = log_h[k] - best;
    if (!(log_ratio >= -T(kGmrNegligibleLogRatio))) continue;  // negligible (or NaN from an overflow)
    const GmrComponentT<T, In, Out>& c = model.components[k];
    if constexpr (kScalar) {
      const T h = expNonPositive(log_ratio);
      const Vec hd = h * centred[k];  // h_k ρ_k = h_k μ_ρ,k + gain_k (h_k d_k), column by column
      weighted += h * OutMap(c.output_mean);
      for (int col = 0; col < In; ++col) weighted += OutMap(c.gain[col]) * hd(col);
      total += h;
    } else {
      const T h = std::exp(log_ratio);
      weighted += h * (OutMap(c.output_mean) + GainMap(&c.gain[0][0]) * centred[k]);
      total += h;
    }
  }
  const OutVec out = OutMap(scaling.output_shift) + OutMap(scaling.output_scale).cwiseProduct(weighted / total);
  if (!out.allFinite()) return GmrStatus::kNonFinite;
  rho = out;
  if (log_density != nullptr) *log_density = best + std::log(total);  // log Σ_k h_k, total ∈ [1, K]
  return GmrStatus::kOk;
}

}  // namespace detail

// ρ̂ = r_GMR(ε). On kOk `rho` is finite; otherwise `rho` is set to zero. `log_density` (if given)
// receives log p(ε) on kOk, in the model's standardized units.
template <typename T, int In, int Out>
GmrStatus evaluateGmr(const GmrViewT<T, In, Out>& model, const Eigen::Matrix<T, In, 1>& epsilon,
                      Eigen::Matrix<T, Out, 1>& rho, T* log_density = nullptr) {
  return detail::evaluateGmrWith<kGmrScalarKernel>(model, epsilon, rho, log_density);
}

}  // namespace ilvs
