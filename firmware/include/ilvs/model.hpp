// The model the controller runs with: camera geometry, desired features, the constant L̂⁺,
// the trained gain λ and (optionally) the GMR tables of the paper's law (ε → ρ, 6 → 6) and those of
// ILVS+ (its trust in the slow filter given (ε, Δ), 12 → 1, with the two filters it was trained
// behind and its fade), plus an integrity record.
//
// Invariants (checked once at init by validateModel(), never assumed):
// - geometry is present and finite; fx, fy, Z*, λ > 0;
// - each GMR: 0 ≤ K ≤ kGmrMaxComponents; every C⁻¹ is lower triangular with a positive diagonal;
//   input scales are positive; every table value is finite;
// - ILVS+: its filters' noises are positive, its fade's full-weight density above its zero one;
// - the stored CRC-32 equals modelCrc() over the tables (catches corrupted flash or a header
//   edited by hand).
// A model that fails any of these must not be servoed with (the supervisor latches
// StopReason::kModelIntegrity).
#pragma once

#include <cmath>
#include <cstdint>
#include <cstring>

#include "ilvs/crc.hpp"
#include "ilvs/gmr.hpp"
#include "ilvs/types.hpp"

namespace ilvs {

// Version of the table layout below; bump when it changes (part of the CRC).
inline constexpr std::uint32_t kModelFormatVersion = 2;  // 2: the ILVS+ tables

template <typename T> struct GeometryTablesT {
  CameraIntrinsicsT<T> camera;
  T desired_px[kFeatureDim];      // s*, libapriltag corner order
  T depth_m;                      // Z*, depth of the features at convergence
  T tag_size_m;                   // edge of the tag's black square
  T lambda;                       // control gain λ the model was made for [1/s]
  T lplus[kTwistDim][kFeatureDim];  // L̂⁺ at s*, Z* (row-major) [m/px, rad/px]
};
using GeometryTables = GeometryTablesT<Scalar>;

// ILVS+ (CompensationMode::kIlvsPlus, control_law.hpp): the regression input is (ε, Δ), Δ the fast
// filter's estimate of the target's motion minus the slow one's; its output the trust in the slow one.
inline constexpr int kIlvsPlusInputDim = 2 * kTwistDim;
inline constexpr int kIlvsPlusOutputDim = 1;

// What ILVS+ was trained behind: the regression learned the states these two filters produce, so
// they belong to the model, not to the controller's configuration. Per axis of ε.
template <typename T> struct IlvsPlusTablesT {
  T fast_process_noise[kTwistDim];    // q of the responsive filter [m²/s³, rad²/s³]
  T slow_process_noise[kTwistDim];    // q of the precise one
  T measurement_variance[kTwistDim];  // r of both [m², rad²]
  T error_gain;                       // κ ≥ 0 [1/s]: ILVS+'s feedback on ε beside the paper's λ
  // Fade: weight 1 where log p(ε, Δ) ≥ fade_full_log_density (inside the training data), 0 where
  // it is ≤ fade_zero_log_density, linear between (gmr.hpp's log p, standardized units).
  T fade_full_log_density;
  T fade_zero_log_density;
  // 1: the trust's input is x in units of the sensor's noise (ε/√r̂, Δ/√p_dd,f: control_law.hpp);
  // 0: x = (ε, Δ) as measured (models trained before the sensor estimate). Trained that way.
  T input_normalized;
  // 1: the filters' r (and q, in proportion) follow the estimated corner noise σ̂, and a set updates
  // them at its measured age; 0: the model's r and q throughout, and every set as if taken now.
  T estimate_noise;
  T delay_update;
  // The sensor the trust was trained on, as the law itself estimated it over the training samples
  // (1st and 99th percentiles): corner noise σ̂ [px], a set's age at arrival [s], the camera's
  // period [s], each {low, high}. Outside it the Status frame says so (fault bit 7).
  T sensor_noise_px[2];
  T sensor_latency_s[2];
  T sensor_period_s[2];
};

template <typename T> struct ModelViewT {
  std::uint32_t format_version = 0;
  std::uint32_t model_version = 0;
  const GeometryTablesT<T>* geometry = nullptr;
  GmrViewT<T> gmr;                                        // the paper's ρ̂(ε) (kGmr)
  GmrViewT<T, kIlvsPlusInputDim, kIlvsPlusOutputDim> plus_gmr;  // ILVS+'s trust in the slow filter given (ε, Δ)
  const IlvsPlusTablesT<T>* plus = nullptr;               // with plus_gmr
  std::uint32_t crc32 = 0;  // stored at generation time
  bool hasIlvsPlus() const { return !plus_gmr.empty() && plus != nullptr; }
};
using ModelView = ModelViewT<Scalar>;
using IlvsPlusGmrView = GmrViewT<Scalar, kIlvsPlusInputDim, kIlvsPlusOutputDim>;
using IlvsPlusTables = IlvsPlusTablesT<Scalar>;

enum class ModelCheck : std::uint8_t {
  kOk,
  kMissingGeometry,
  kWrongFormat,
  kNonFinite,
  kBadGeometry,       // fx, fy, Z* or λ not positive
  kBadComponentCount, // K > kGmrMaxComponents
  kBadCholesky,       // C⁻¹ not lower triangular with a positive diagonal
  kBadScaling,        // a GMR input scale is not positive
  kBadIlvsPlus,       // ILVS+ filter noises not positive, or its fade's densities in the wrong order
  kCrcMismatch,
};
const char* toString(ModelCheck check);

namespace detail {
template <typename T, int In, int Out, typename Visitor> void forEachGmrValue(const GmrViewT<T, In, Out>& gmr, Visitor& visit) {
  if (gmr.empty()) return;
  const GmrScalingT<T, In, Out>& sc = *gmr.scaling;
  for (int i = 0; i < In; ++i) visit(sc.input_shift[i]);
  for (int i = 0; i < In; ++i) visit(sc.input_inv_scale[i]);
  for (int i = 0; i < Out; ++i) visit(sc.output_shift[i]);
  for (int i = 0; i < Out; ++i) visit(sc.output_scale[i]);
  for (int k = 0; k < gmr.count && k < kGmrMaxComponents; ++k) {
    const GmrComponentT<T, In, Out>& c = gmr.components[k];
    for (T v : c.input_mean) visit(v);
    for (const auto& row : c.input_inv_chol) for (T v : row) visit(v);
    visit(c.log_weight);
    for (const auto& row : c.gain) for (T v : row) visit(v);
    for (T v : c.output_mean) visit(v);
  }
}

// Visits every table value in the one canonical order shared by the CRC and the finiteness check.
template <typename T, typename Visitor> void forEachTableValue(const ModelViewT<T>& model, Visitor&& visit) {
  const GeometryTablesT<T>& g = *model.geometry;
  visit(g.camera.fx_px);
  visit(g.camera.fy_px);
  visit(g.camera.cx_px);
  visit(g.camera.cy_px);
  visit(T(g.camera.width_px));
  visit(T(g.camera.height_px));
  for (T v : g.desired_px) visit(v);
  visit(g.depth_m);
  visit(g.tag_size_m);
  visit(g.lambda);
  for (const auto& row : g.lplus) for (T v : row) visit(v);
  forEachGmrValue(model.gmr, visit);
  if (!model.hasIlvsPlus()) return;
  forEachGmrValue(model.plus_gmr, visit);
  const IlvsPlusTablesT<T>& p = *model.plus;
  for (T v : p.fast_process_noise) visit(v);
  for (T v : p.slow_process_noise) visit(v);
  for (T v : p.measurement_variance) visit(v);
  visit(p.error_gain);
  visit(p.fade_full_log_density);
  visit(p.fade_zero_log_density);
  visit(p.input_normalized);
  visit(p.estimate_noise);
  visit(p.delay_update);
  for (T v : p.sensor_noise_px) visit(v);
  for (T v : p.sensor_latency_s) visit(v);
  for (T v : p.sensor_period_s) visit(v);
}

template <typename T, int In, int Out>
ModelCheck validateGmr(const GmrViewT<T, In, Out>& gmr) {
  if (gmr.empty()) return ModelCheck::kOk;
  for (int i = 0; i < In; ++i) {
    if (!(gmr.scaling->input_inv_scale[i] > T(0))) return ModelCheck::kBadScaling;
  }
  for (int k = 0; k < gmr.count; ++k) {
    const GmrComponentT<T, In, Out>& c = gmr.components[k];
    for (int col = 0; col < In; ++col) {  // column-major: [col][row]
      if (!(c.input_inv_chol[col][col] > T(0))) return ModelCheck::kBadCholesky;
      for (int row = 0; row < col; ++row) {
        if (c.input_inv_chol[col][row] != T(0)) return ModelCheck::kBadCholesky;
      }
    }
  }
  return ModelCheck::kOk;
}
}  // namespace detail

// CRC-32 over the versions, K and every table value in a fixed order, each value as IEEE-754
// binary32 little endian, so float and double builds of the same tables agree.
// Precondition: model.geometry != nullptr.
template <typename T> std::uint32_t modelCrc(const ModelViewT<T>& model) {
  Crc32 crc;
  crc.updateU32(model.format_version);
  crc.updateU32(model.model_version);
  crc.updateU32(static_cast<std::uint32_t>(model.gmr.empty() ? 0 : model.gmr.count));
  crc.updateU32(static_cast<std::uint32_t>(model.hasIlvsPlus() ? model.plus_gmr.count : 0));
  detail::forEachTableValue(model, [&crc](T value) {
    const float as_float = static_cast<float>(value);
    std::uint32_t bits = 0;
    std::memcpy(&bits, &as_float, sizeof bits);
    crc.updateU32(bits);
  });
  return crc.value();
}

template <typename T> ModelCheck validateModel(const ModelViewT<T>& model) {
  if (model.geometry == nullptr) return ModelCheck::kMissingGeometry;
  if (model.format_version != kModelFormatVersion) return ModelCheck::kWrongFormat;
  if (!model.gmr.empty() && model.gmr.count > kGmrMaxComponents) return ModelCheck::kBadComponentCount;
  if (model.hasIlvsPlus() && model.plus_gmr.count > kGmrMaxComponents) return ModelCheck::kBadComponentCount;
  bool finite = true;
  detail::forEachTableValue(model, [&finite](T value) { finite = finite && std::isfinite(value); });
  if (!finite) return ModelCheck::kNonFinite;
  const GeometryTablesT<T>& g = *model.geometry;
  if (!(g.camera.fx_px > T(0) && g.camera.fy_px > T(0) && g.depth_m > T(0) && g.lambda > T(0))) {
    return ModelCheck::kBadGeometry;
  }
  ModelCheck gmr_check = detail::validateGmr(model.gmr);
  if (gmr_check == ModelCheck::kOk && model.hasIlvsPlus()) gmr_check = detail::validateGmr(model.plus_gmr);
  if (gmr_check != ModelCheck::kOk) return gmr_check;
  if (model.hasIlvsPlus()) {
    const IlvsPlusTablesT<T>& p = *model.plus;
    for (int i = 0; i < kTwistDim; ++i) {
      if (!(p.fast_process_noise[i] > T(0) && p.slow_process_noise[i] > T(0) && p.measurement_variance[i] > T(0))) {
        return ModelCheck::kBadIlvsPlus;
      }
    }
    if (!(p.fade_full_log_density > p.fade_zero_log_density) || !(p.error_gain >= T(0))) return ModelCheck::kBadIlvsPlus;
    for (T flag : {p.input_normalized, p.estimate_noise, p.delay_update}) {
      if (!(flag == T(0) || flag == T(1))) return ModelCheck::kBadIlvsPlus;
    }
    for (const T* range : {p.sensor_noise_px, p.sensor_latency_s, p.sensor_period_s}) {
      if (!(range[0] >= T(0) && range[1] >= range[0] && range[1] < T(1e30))) return ModelCheck::kBadIlvsPlus;
    }
  }
  if (modelCrc(model) != model.crc32) return ModelCheck::kCrcMismatch;
  return ModelCheck::kOk;
}

}  // namespace ilvs
