// Host-side generation of the firmware's compiled-in model tables (C++ source).
//
// The data is held in double; the generated tables are the firmware's Scalar, written with
// 9 significant digits so every value is the float the CRC was computed over.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "ilvs/model.hpp"

namespace ilvs::codegen {

using PlusScaling = GmrScalingT<double, kIlvsPlusInputDim, kIlvsPlusOutputDim>;
using PlusComponent = GmrComponentT<double, kIlvsPlusInputDim, kIlvsPlusOutputDim>;

struct ModelData {
  std::uint32_t model_version = 1;
  GeometryTablesT<double> geometry{};
  GmrScalingT<double> gmr_scaling{};
  std::vector<GmrComponentT<double>> gmr_components;  // empty: no GMR compiled in
  // ILVS+ (model.hpp): its regression on (ε, Δ) and its filters and fade; no components: none.
  PlusScaling plus_scaling{};
  std::vector<PlusComponent> plus_components;
  IlvsPlusTablesT<double> plus{};
  std::vector<std::string> provenance;                // comment lines put at the top of the file
};

// A full-covariance GMM over the joint vector (input, output) (input first), possibly on
// standardized data: (ε, ρ) for the paper's GMR, ((ε, Δ), c) for ILVS+'s.
template <int In, int Out> struct GmmJointT {
  std::vector<double> weights;                                        // π_k, sum 1
  std::vector<Eigen::Matrix<double, In + Out, 1>> means;              // μ_k = (μ_in, μ_out)
  std::vector<Eigen::Matrix<double, In + Out, In + Out>> covariances;  // Σ_k
};
using GmmJoint = GmmJointT<kGmrDim, kGmrDim>;

// Precomputes the GMR tables of gmr.hpp from a GMM: C⁻¹ of Σ_in,in, log π − ½ log det Σ_in,in,
// Σ_out,in Σ_in,in⁻¹, μ_in and μ_out. Returns false (and says why) if a Σ_in,in is not positive
// definite or the sizes disagree.
template <int In, int Out>
bool precomputeGmrOf(const GmmJointT<In, Out>& gmm, std::vector<GmrComponentT<double, In, Out>>& components,
                     std::string* error);
bool precomputeGmr(const GmmJoint& gmm, std::vector<GmrComponentT<double>>& components, std::string* error);

// GMR tables as the firmware stores them: every value rounded to float, held as T (T = double
// only in the double-precision check build, where the tables still carry float values).
template <typename T, int In = kGmrDim, int Out = kGmrDim> struct GmrTables {
  GmrScalingT<T, In, Out> scaling{};
  std::vector<GmrComponentT<T, In, Out>> components;
  GmrViewT<T, In, Out> view() const { return {&scaling, components.data(), static_cast<int>(components.size())}; }
};
template <typename T, int In = kGmrDim, int Out = kGmrDim>
GmrTables<T, In, Out> roundToFloat(const GmrScalingT<double, In, Out>& scaling,
                                   const std::vector<GmrComponentT<double, In, Out>>& components);
IlvsPlusTablesT<float> roundToFloat(const IlvsPlusTablesT<double>& tables);

// The tables exactly as the firmware holds them (every value rounded to float).
struct FirmwareTables {
  std::uint32_t model_version = 0;
  GeometryTablesT<float> geometry{};
  GmrTables<float> gmr;
  GmrTables<float, kIlvsPlusInputDim, kIlvsPlusOutputDim> plus_gmr;
  IlvsPlusTablesT<float> plus{};
  std::uint32_t crc32 = 0;  // tablesCrc()
  ModelViewT<float> view() const;
};
FirmwareTables toFirmwareTables(const ModelData& data);

// The CRC-32 of the tables as the firmware holds them (modelCrc()).
std::uint32_t tablesCrc(const ModelData& data);

// A C++ header of constexpr tables in namespace ilvs::generated::<name>, with kCrc32,
// kModelVersion, compile-time checks of the layout it was written for, and `view()`.
std::string generateModelHeader(const ModelData& data, const std::string& name);

}  // namespace ilvs::codegen
