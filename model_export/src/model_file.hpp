// The model file: a GMM over (ε, ρ) in scikit-learn's GaussianMixture layout (full covariances),
// the standardization it was fitted in, the metadata the firmware needs, and the training record.
// Format: docs/model_export.md ("Model file").
//
// Error contract: readModelFile() throws FormatError naming the file and the field
// ("model.json: covariances[3]: not positive definite"); it never returns a partial model.
#pragma once

#include <optional>

#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

#include "demonstrations.hpp"
#include "gmm_em.hpp"
#include "training_set.hpp"

namespace ilvs::model_export {

inline constexpr const char* kModelFormat = "ilvs-gmm";
inline constexpr int kModelFileVersion = 1;

// ILVS+ (firmware control_law.hpp): a GMM over ((ε, Δ), τ), 13-D, the filters its samples were
// recorded behind and its fade. Format: docs/model_export.md ("ILVS+").
inline constexpr int kPlusJointDim = kIlvsPlusInputDim + kIlvsPlusOutputDim;
struct IlvsPlusModel {
  Gmm gmm;                          // K components in 13-D, input first, in the standardized space
  Scaling scaling;                  // x_std = (x − shift) / scale
  IlvsPlusTablesT<double> tables{};  // filters (q fast, q slow, r) and fade (log-densities)
  nlohmann::json training = nlohmann::json::object();
};

struct ModelFile {
  std::uint32_t model_version = 1;
  Gmm gmm;                  // K components in 12-D, ε first, in the standardized space
  Scaling scaling;          // x_std = (x − shift) / scale
  DemoMetadata metadata;    // λ, Z*, camera, s*, tag size
  nlohmann::json training = nlohmann::json::object();  // data hash, options, selection table
  std::optional<IlvsPlusModel> plus;  // "ilvs_plus": ILVS+, trained beside the paper's GMM
};

ModelFile readModelFile(const std::string& path);
ModelFile parseModelFile(const std::string& text, const std::string& name);
void writeModelFile(const std::string& path, const ModelFile& model);
nlohmann::json toJson(const ModelFile& model);

}  // namespace ilvs::model_export
