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

struct ModelData {
  std::uint32_t model_version = 1;
  GeometryTablesT<double> geometry{};
  GmrScalingT<double> gmr_scaling{};
  std::vector<GmrComponentT<double>> gmr_components;  // empty: no GMR compiled in
  std::vector<std::string> provenance;                // comment lines put at the top of the file
};

// A full-covariance GMM over the joint vector (ε, ρ) (ε first), possibly on standardized data.
struct GmmJoint {
  std::vector<double> weights;                           // π_k, sum 1
  std::vector<Eigen::Matrix<double, 12, 1>> means;       // μ_k = (μ_ε, μ_ρ)
  std::vector<Eigen::Matrix<double, 12, 12>> covariances;  // Σ_k
};

// Precomputes the GMR tables of gmr.hpp from a GMM: C⁻¹ of Σ_εε, log π − ½ log det Σ_εε,
// Σ_ρε Σ_εε⁻¹, μ_ε and μ_ρ. Returns false (and says why) if a Σ_εε is not positive definite
// or the sizes disagree.
bool precomputeGmr(const GmmJoint& gmm, std::vector<GmrComponentT<double>>& components, std::string* error);

// GMR tables as the firmware stores them: every value rounded to float, held as T (T = double
// only in the double-precision check build, where the tables still carry float values).
template <typename T> struct GmrTables {
  GmrScalingT<T> scaling{};
  std::vector<GmrComponentT<T>> components;
  GmrViewT<T> view() const { return {&scaling, components.data(), static_cast<int>(components.size())}; }
};
template <typename T>
GmrTables<T> roundToFloat(const GmrScalingT<double>& scaling, const std::vector<GmrComponentT<double>>& components);
extern template GmrTables<float> roundToFloat(const GmrScalingT<double>&, const std::vector<GmrComponentT<double>>&);
extern template GmrTables<double> roundToFloat(const GmrScalingT<double>&, const std::vector<GmrComponentT<double>>&);

// The tables exactly as the firmware holds them (every value rounded to float).
struct FirmwareTables {
  std::uint32_t model_version = 0;
  GeometryTablesT<float> geometry{};
  GmrTables<float> gmr;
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
