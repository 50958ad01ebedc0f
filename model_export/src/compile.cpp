#include "compile.hpp"

#include "ilvs/interaction.hpp"

namespace ilvs::model_export {

codegen::ModelData toModelData(const ModelFile& model) {
  codegen::ModelData data;
  data.model_version = model.model_version;
  const DemoMetadata& m = model.metadata;
  if (!makeGeometryTables<double>(m.camera, m.desired_px, m.depth_m, m.lambda, m.tag_size_m, data.geometry)) {
    throw TrainingError("the interaction matrix at the desired features is rank-deficient: check desired_px and depth_m");
  }
  codegen::GmmJoint joint;
  for (int k = 0; k < model.gmm.components(); ++k) {
    joint.weights.push_back(model.gmm.weights(k));
    joint.means.push_back(model.gmm.means[static_cast<std::size_t>(k)]);
    joint.covariances.push_back(model.gmm.covariances[static_cast<std::size_t>(k)]);
  }
  std::string error;
  if (!codegen::precomputeGmr(joint, data.gmr_components, &error)) throw TrainingError(error);
  for (int i = 0; i < kGmrDim; ++i) {
    data.gmr_scaling.input_shift[i] = model.scaling.shift(i);
    data.gmr_scaling.input_inv_scale[i] = 1.0 / model.scaling.scale(i);
    data.gmr_scaling.output_shift[i] = model.scaling.shift(kGmrDim + i);
    data.gmr_scaling.output_scale[i] = model.scaling.scale(kGmrDim + i);
  }
  return data;
}

std::string compileHeader(const ModelFile& model, const std::string& name, const std::string& source_name) {
  codegen::ModelData data = toModelData(model);
  // Valid in double is not enough: the firmware holds float tables (a value beyond float's range
  // would be written as `inf`, a tiny lambda as 0) and refuses them at init.
  const ModelCheck verdict = validateModel(codegen::toFirmwareTables(data).view());
  if (verdict != ModelCheck::kOk) {
    throw TrainingError(std::string("the firmware would reject these tables: ") + toString(verdict));
  }
  const auto slash = source_name.find_last_of('/');
  data.provenance.push_back("Source: " + (slash == std::string::npos ? source_name : source_name.substr(slash + 1)));
  data.provenance.push_back("Model version " + std::to_string(model.model_version) + ", K = " +
                            std::to_string(model.gmm.components()));
  if (model.training.contains("data_sha256")) {
    data.provenance.push_back("Training data SHA-256: " + model.training["data_sha256"].get<std::string>());
  }
  return codegen::generateModelHeader(data, name);
}

}  // namespace ilvs::model_export
