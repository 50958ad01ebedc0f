// The model the controller runs with: camera geometry, desired features, the constant L̂⁺,
// the trained gain λ and (optionally) the GMR tables, plus an integrity record.
//
// Invariants (checked once at init by validateModel(), never assumed):
// - geometry is present and finite; fx, fy, Z*, λ > 0;
// - GMR: 0 ≤ K ≤ kGmrMaxComponents; every C⁻¹ is lower triangular with a positive diagonal;
//   input scales are positive; every table value is finite;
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
inline constexpr std::uint32_t kModelFormatVersion = 1;

template <typename T> struct GeometryTablesT {
  CameraIntrinsicsT<T> camera;
  T desired_px[kFeatureDim];      // s*, libapriltag corner order
  T depth_m;                      // Z*, depth of the features at convergence
  T tag_size_m;                   // edge of the tag's black square
  T lambda;                       // control gain λ the model was made for [1/s]
  T lplus[kTwistDim][kFeatureDim];  // L̂⁺ at s*, Z* (row-major) [m/px, rad/px]
};
using GeometryTables = GeometryTablesT<Scalar>;

template <typename T> struct ModelViewT {
  std::uint32_t format_version = 0;
  std::uint32_t model_version = 0;
  const GeometryTablesT<T>* geometry = nullptr;
  GmrViewT<T> gmr;
  std::uint32_t crc32 = 0;  // stored at generation time
};
using ModelView = ModelViewT<Scalar>;

enum class ModelCheck : std::uint8_t {
  kOk,
  kMissingGeometry,
  kWrongFormat,
  kNonFinite,
  kBadGeometry,       // fx, fy, Z* or λ not positive
  kBadComponentCount, // K > kGmrMaxComponents
  kBadCholesky,       // C⁻¹ not lower triangular with a positive diagonal
  kBadScaling,        // a GMR input scale is not positive
  kCrcMismatch,
};
const char* toString(ModelCheck check);

namespace detail {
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
  if (model.gmr.empty()) return;
  const GmrScalingT<T>& sc = *model.gmr.scaling;
  for (int i = 0; i < kGmrDim; ++i) visit(sc.input_shift[i]);
  for (int i = 0; i < kGmrDim; ++i) visit(sc.input_inv_scale[i]);
  for (int i = 0; i < kGmrDim; ++i) visit(sc.output_shift[i]);
  for (int i = 0; i < kGmrDim; ++i) visit(sc.output_scale[i]);
  for (int k = 0; k < model.gmr.count && k < kGmrMaxComponents; ++k) {
    const GmrComponentT<T>& c = model.gmr.components[k];
    for (T v : c.input_mean) visit(v);
    for (const auto& row : c.input_inv_chol) for (T v : row) visit(v);
    visit(c.log_weight);
    for (const auto& row : c.gain) for (T v : row) visit(v);
    for (T v : c.output_mean) visit(v);
  }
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
  bool finite = true;
  detail::forEachTableValue(model, [&finite](T value) { finite = finite && std::isfinite(value); });
  if (!finite) return ModelCheck::kNonFinite;
  const GeometryTablesT<T>& g = *model.geometry;
  if (!(g.camera.fx_px > T(0) && g.camera.fy_px > T(0) && g.depth_m > T(0) && g.lambda > T(0))) {
    return ModelCheck::kBadGeometry;
  }
  for (int i = 0; !model.gmr.empty() && i < kGmrDim; ++i) {
    if (!(model.gmr.scaling->input_inv_scale[i] > T(0))) return ModelCheck::kBadScaling;
  }
  for (int k = 0; !model.gmr.empty() && k < model.gmr.count; ++k) {
    const GmrComponentT<T>& c = model.gmr.components[k];
    for (int col = 0; col < kGmrDim; ++col) {  // column-major: [col][row]
      if (!(c.input_inv_chol[col][col] > T(0))) return ModelCheck::kBadCholesky;
      for (int row = 0; row < col; ++row) {
        if (c.input_inv_chol[col][row] != T(0)) return ModelCheck::kBadCholesky;
      }
    }
  }
  if (modelCrc(model) != model.crc32) return ModelCheck::kCrcMismatch;
  return ModelCheck::kOk;
}

}  // namespace ilvs
