// From a model file to the firmware's tables: GMR constants precomputed from the GMM, the
// geometry (L̂⁺ at s*, Z*) recomputed with the firmware's code, and the C++ header.
#pragma once

#include <string>

#include "model_codegen.hpp"
#include "model_file.hpp"

namespace ilvs::model_export {

// Throws TrainingError if L(s*, Z*) is rank-deficient or a Σ_εε is not positive definite.
codegen::ModelData toModelData(const ModelFile& model);
// The ILVS+ part of the tables (its GMR precomputed, its filters and fade), into `data`.
void addPlusTables(const IlvsPlusModel& plus, codegen::ModelData& data);

// The header of constexpr tables for namespace ilvs::generated::<name>. Throws TrainingError, as
// toModelData(), and also if the firmware would reject the tables (validateModel() on their floats).
std::string compileHeader(const ModelFile& model, const std::string& name, const std::string& source_name);

}  // namespace ilvs::model_export
