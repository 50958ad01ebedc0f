#include "compile.hpp"

#include "ilvs/interaction.hpp"

namespace ilvs::model_export {

namespace {
// The firmware's GMR scaling (gmr.hpp) from a GMM's standardization, input dimensions first.
template <int In, int Out> void setScaling(const Scaling& scaling, GmrScalingT<double, In, Out>& out) {
  for (int i = 0; i < In; ++i) {
    out.input_shift[i] = scaling.shift(i);
    out.input_inv_scale[i] = 1.0 / scaling.scale(i);
  }
  for (int i = 0; i < Out; ++i) {
    out.output_shift[i] = scaling.shift(In + i);
    out.output_scale[i] = scaling.scale(In + i);
  }
}
}  // namespace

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
  setScaling(model.scaling, data.gmr_scaling);
  if (model.plus) addPlusTables(*model.plus, data);
  return data;
}

void addPlusTables(const IlvsPlusModel& plus, codegen::ModelData& data) {
  codegen::GmmJointT<kIlvsPlusInputDim, kIlvsPlusOutputDim> joint;
  for (int k = 0; k < plus.gmm.components(); ++k) {
    joint.weights.push_back(plus.gmm.weights(k));
    joint.means.push_back(plus.gmm.means[static_cast<std::size_t>(k)]);
    joint.covariances.push_back(plus.gmm.covariances[static_cast<std::size_t>(k)]);
  }
  std::string error;
  if (!codegen::precomputeGmrOf(joint, data.plus_components, &error)) throw TrainingError("ilvs_plus: " + error);
  setScaling(plus.scaling, data.plus_scaling);
  data.plus = plus.tables;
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
                            std::to_string(model.gmm.components()) +
                            (model.plus ? ", ILVS+ K = " + std::to_string(model.plus->gmm.components()) : std::string()));
  if (model.training.contains("data_sha256")) {
    data.provenance.push_back("Training data SHA-256: " + model.training["data_sha256"].get<std::string>());
  }
  return codegen::generateModelHeader(data, name);
}

}  // namespace ilvs::model_export
