#include "loaded_model.hpp"

#include "compile.hpp"

namespace ilvs::sim {

LoadedModel::LoadedModel(const model_export::ModelFile& file) {
  const codegen::ModelData data = model_export::toModelData(file);
  const codegen::FirmwareTables tables = codegen::toFirmwareTables(data);  // the float values, and their CRC
  const auto& g = tables.geometry;
  geometry_.camera = {g.camera.fx_px, g.camera.fy_px, g.camera.cx_px, g.camera.cy_px, g.camera.width_px, g.camera.height_px};
  for (int i = 0; i < kFeatureDim; ++i) geometry_.desired_px[i] = g.desired_px[i];
  geometry_.depth_m = g.depth_m;
  geometry_.tag_size_m = g.tag_size_m;
  geometry_.lambda = g.lambda;
  for (int r = 0; r < kTwistDim; ++r)
    for (int c = 0; c < kFeatureDim; ++c) geometry_.lplus[r][c] = g.lplus[r][c];
  gmr_ = codegen::roundToFloat<Scalar>(data.gmr_scaling, data.gmr_components);
  view_.format_version = kModelFormatVersion;
  view_.model_version = data.model_version;
  view_.geometry = &geometry_;
  view_.gmr = gmr_.view();
  if (!data.plus_components.empty()) {
    plus_gmr_ = codegen::roundToFloat<Scalar>(data.plus_scaling, data.plus_components);
    const IlvsPlusTablesT<float> p = tables.plus;
    for (int i = 0; i < kTwistDim; ++i) {
      plus_.fast_process_noise[i] = p.fast_process_noise[i];
      plus_.slow_process_noise[i] = p.slow_process_noise[i];
      plus_.measurement_variance[i] = p.measurement_variance[i];
    }
    plus_.error_gain = p.error_gain;
    plus_.fade_full_log_density = p.fade_full_log_density;
    plus_.fade_zero_log_density = p.fade_zero_log_density;
    plus_.input_normalized = p.input_normalized;
    plus_.estimate_noise = p.estimate_noise;
    plus_.delay_update = p.delay_update;
    for (int i = 0; i < 2; ++i) {
      plus_.sensor_noise_px[i] = p.sensor_noise_px[i];
      plus_.sensor_latency_s[i] = p.sensor_latency_s[i];
      plus_.sensor_period_s[i] = p.sensor_period_s[i];
    }
    view_.plus_gmr = plus_gmr_.view();
    view_.plus = &plus_;
  }
  view_.crc32 = tables.crc32;
  const ModelCheck check = validateModel(view_);
  if (check != ModelCheck::kOk) throw model_export::TrainingError(std::string("the firmware would reject this model: ") + toString(check));
}

std::unique_ptr<LoadedModel> LoadedModel::fromFile(const std::string& path) {
  return std::make_unique<LoadedModel>(model_export::readModelFile(path));
}

}  // namespace ilvs::sim
