// The model file: a GMM over (ε, ρ) in scikit-learn's GaussianMixture layout (full covariances),
// the standardization it was fitted in, the metadata the firmware needs, and the training record.
// Format: docs/model_export.md ("Model file").
//
// Error contract: readModelFile() throws FormatError naming the file and the field
// ("model.json: covariances[3]: not positive definite"); it never returns a partial model.
#pragma once

#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

#include "demonstrations.hpp"
#include "gmm_em.hpp"
#include "training_set.hpp"

namespace ilvs::model_export {

inline constexpr const char* kModelFormat = "ilvs-gmm";
inline constexpr int kModelFileVersion = 1;

struct ModelFile {
  std::uint32_t model_version = 1;
  Gmm gmm;                  // K components in 12-D, ε first, in the standardized space
  Scaling scaling;          // x_std = (x − shift) / scale
  DemoMetadata metadata;    // λ, Z*, camera, s*, tag size
  nlohmann::json training = nlohmann::json::object();  // data hash, options, selection table
};

ModelFile readModelFile(const std::string& path);
ModelFile parseModelFile(const std::string& text, const std::string& name);
void writeModelFile(const std::string& path, const ModelFile& model);
nlohmann::json toJson(const ModelFile& model);

}  // namespace ilvs::model_export
