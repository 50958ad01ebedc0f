// Model tables: CRC, validation of every invariant, and the compiled-in default model.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>

#include "ilvs/crc.hpp"
#include "ilvs/model.hpp"
#include "model/default_model.hpp"
#include "model_codegen.hpp"
#include "random_gmm.hpp"

namespace ilvs {
namespace {

TEST(Crc32, PublishedCheckValue) {
  const char* text = "123456789";
  Crc32 crc;
  crc.update(reinterpret_cast<const std::uint8_t*>(text), 9);
  EXPECT_EQ(crc.value(), 0xCBF43926u);
}

TEST(Model, DefaultModelPassesValidation) {
  const ModelView model = defaultModel();
  EXPECT_EQ(validateModel(model), ModelCheck::kOk) << toString(validateModel(model));
  EXPECT_GE(model.gmr.count, 1) << "the default model carries trained GMR tables";
  EXPECT_FLOAT_EQ(model.geometry->depth_m, 0.09116f);
  EXPECT_FLOAT_EQ(model.geometry->lambda, 2.0f);
}

// A mutable copy of the default geometry plus a random GMR, with a correct CRC.
struct MutableModel {
  GeometryTables geometry = *defaultModel().geometry;
  codegen::GmrTables<Scalar> gmr;
  ModelView view() {
    ModelView v;
    v.format_version = kModelFormatVersion;
    v.model_version = 3;
    v.geometry = &geometry;
    v.gmr = {&gmr.scaling, gmr.components.data(), int(gmr.components.size())};
    return v;
  }
  ModelView sealed() {
    ModelView v = view();
    v.crc32 = modelCrc(v);
    return v;
  }
};

MutableModel makeModel() {
  MutableModel m;
  const testing::RandomGmr random = testing::makeRandomGmr(11, 77);
  m.gmr = random.tables;
  return m;
}

TEST(Model, SealedModelValidatesAndEveryBitFlipIsCaught) {
  MutableModel m = makeModel();
  ModelView v = m.sealed();
  ASSERT_EQ(validateModel(v), ModelCheck::kOk);
  // Flip one bit (of the value's float representation, what the tables hold) in a sample of
  // values across the tables: the CRC must notice each.
  auto flip = [](Scalar& value, int bit) {
    float as_float = static_cast<float>(value);
    std::uint32_t bits;
    std::memcpy(&bits, &as_float, 4);
    bits ^= 1u << bit;
    std::memcpy(&as_float, &bits, 4);
    value = as_float;
  };
  Scalar* targets[] = {&m.geometry.camera.fx_px, &m.geometry.desired_px[5], &m.geometry.lplus[3][7],
                      &m.geometry.lambda, &m.gmr.scaling.output_scale[2], &m.gmr.components[0].gain[1][1],
                      &m.gmr.components[10].output_mean[5], &m.gmr.components[4].log_weight};
  for (Scalar* target : targets) {
    for (int bit : {0, 13, 22}) {
      flip(*target, bit);
      const ModelCheck check = validateModel(v);
      EXPECT_NE(check, ModelCheck::kOk);
      flip(*target, bit);
    }
  }
  EXPECT_EQ(validateModel(v), ModelCheck::kOk);
}

TEST(Model, EachInvariantHasItsOwnVerdict) {
  {
    ModelView v = makeModel().sealed();
    v.geometry = nullptr;
    EXPECT_EQ(validateModel(v), ModelCheck::kMissingGeometry);
  }
  {
    MutableModel m = makeModel();
    ModelView v = m.sealed();
    v.format_version = kModelFormatVersion + 1;
    EXPECT_EQ(validateModel(v), ModelCheck::kWrongFormat);
  }
  {
    MutableModel m = makeModel();
    m.gmr.components[2].gain[0][3] = std::numeric_limits<float>::quiet_NaN();
    EXPECT_EQ(validateModel(m.sealed()), ModelCheck::kNonFinite);
  }
  {
    MutableModel m = makeModel();
    m.geometry.depth_m = 0;
    EXPECT_EQ(validateModel(m.sealed()), ModelCheck::kBadGeometry);
  }
  {
    MutableModel m = makeModel();
    m.gmr.components[1].input_inv_chol[4][0] = 0.5f;  // column 4, row 0: not lower triangular
    EXPECT_EQ(validateModel(m.sealed()), ModelCheck::kBadCholesky);
    m.gmr.components[1].input_inv_chol[4][0] = 0;
    m.gmr.components[1].input_inv_chol[3][3] = -1;  // not a Cholesky factor
    EXPECT_EQ(validateModel(m.sealed()), ModelCheck::kBadCholesky);
  }
  {
    MutableModel m = makeModel();
    m.gmr.scaling.input_inv_scale[4] = 0;
    EXPECT_EQ(validateModel(m.sealed()), ModelCheck::kBadScaling);
  }
  {
    MutableModel m = makeModel();
    ModelView v = m.sealed();
    v.gmr.count = kGmrMaxComponents + 1;
    EXPECT_EQ(validateModel(v), ModelCheck::kBadComponentCount);
  }
  {
    MutableModel m = makeModel();
    ModelView v = m.sealed();
    v.crc32 ^= 1;
    EXPECT_EQ(validateModel(v), ModelCheck::kCrcMismatch);
  }
}

TEST(Model, CodegenCrcAgreesWithTheFirmwareCrc) {
  // The generator computes the CRC of what it writes; the firmware recomputes it at init.
  const ModelView model = defaultModel();
  codegen::ModelData data;
  const GeometryTables& g = *model.geometry;
  data.geometry.camera = {g.camera.fx_px, g.camera.fy_px, g.camera.cx_px, g.camera.cy_px, g.camera.width_px,
                          g.camera.height_px};
  for (int i = 0; i < kFeatureDim; ++i) data.geometry.desired_px[i] = g.desired_px[i];
  data.geometry.depth_m = g.depth_m;
  data.geometry.tag_size_m = g.tag_size_m;
  data.geometry.lambda = g.lambda;
  for (int r = 0; r < kTwistDim; ++r)
    for (int c = 0; c < kFeatureDim; ++c) data.geometry.lplus[r][c] = g.lplus[r][c];
  const GmrScaling& sc = *model.gmr.scaling;
  for (int i = 0; i < kGmrDim; ++i) {
    data.gmr_scaling.input_shift[i] = sc.input_shift[i];
    data.gmr_scaling.input_inv_scale[i] = sc.input_inv_scale[i];
    data.gmr_scaling.output_shift[i] = sc.output_shift[i];
    data.gmr_scaling.output_scale[i] = sc.output_scale[i];
  }
  for (int k = 0; k < model.gmr.count; ++k) {
    const GmrComponent& c = model.gmr.components[k];
    GmrComponentT<double> d{};
    for (int i = 0; i < kGmrDim; ++i) {
      d.input_mean[i] = c.input_mean[i];
      d.output_mean[i] = c.output_mean[i];
      for (int j = 0; j < kGmrDim; ++j) {
        d.input_inv_chol[i][j] = c.input_inv_chol[i][j];
        d.gain[i][j] = c.gain[i][j];
      }
    }
    d.log_weight = c.log_weight;
    data.gmr_components.push_back(d);
  }
  if (model.hasIlvsPlus()) {  // and ILVS+'s part (12 → 1)
    const auto& ps = *model.plus_gmr.scaling;
    for (int i = 0; i < kIlvsPlusInputDim; ++i) {
      data.plus_scaling.input_shift[i] = ps.input_shift[i];
      data.plus_scaling.input_inv_scale[i] = ps.input_inv_scale[i];
    }
    for (int i = 0; i < kIlvsPlusOutputDim; ++i) {
      data.plus_scaling.output_shift[i] = ps.output_shift[i];
      data.plus_scaling.output_scale[i] = ps.output_scale[i];
    }
    for (int k = 0; k < model.plus_gmr.count; ++k) {
      const auto& c = model.plus_gmr.components[k];
      codegen::PlusComponent d{};
      for (int i = 0; i < kIlvsPlusInputDim; ++i) {
        d.input_mean[i] = c.input_mean[i];
        for (int j = 0; j < kIlvsPlusInputDim; ++j) d.input_inv_chol[i][j] = c.input_inv_chol[i][j];
        for (int j = 0; j < kIlvsPlusOutputDim; ++j) d.gain[i][j] = c.gain[i][j];
      }
      for (int j = 0; j < kIlvsPlusOutputDim; ++j) d.output_mean[j] = c.output_mean[j];
      d.log_weight = c.log_weight;
      data.plus_components.push_back(d);
    }
    const IlvsPlusTables& p = *model.plus;
    for (int i = 0; i < kTwistDim; ++i) {
      data.plus.fast_process_noise[i] = p.fast_process_noise[i];
      data.plus.slow_process_noise[i] = p.slow_process_noise[i];
      data.plus.measurement_variance[i] = p.measurement_variance[i];
    }
    data.plus.error_gain = p.error_gain;
    data.plus.fade_full_log_density = p.fade_full_log_density;
    data.plus.fade_zero_log_density = p.fade_zero_log_density;
    // The flags and the sensor the trust was trained on are tables too (in the CRC).
    data.plus.input_normalized = p.input_normalized;
    data.plus.estimate_noise = p.estimate_noise;
    data.plus.delay_update = p.delay_update;
    for (int i = 0; i < 2; ++i) {
      data.plus.sensor_noise_px[i] = p.sensor_noise_px[i];
      data.plus.sensor_latency_s[i] = p.sensor_latency_s[i];
      data.plus.sensor_period_s[i] = p.sensor_period_s[i];
    }
  }
  data.model_version = model.model_version;
  EXPECT_EQ(codegen::tablesCrc(data), model.crc32);
}

}  // namespace
}  // namespace ilvs
