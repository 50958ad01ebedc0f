// libFuzzer harness: model JSON → parseModelFile() → what `ilvs-export compile` and `check` do
// (tables, header, the firmware's validateModel()) → the controller initialised and stepped with
// those tables. FormatError and TrainingError are the documented refusals; any other exception,
// a crash, a sanitizer report, or a broken invariant below is a finding.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <string>

#include "fuzz_check.hpp"
#include "compile.hpp"
#include "ilvs/can_node.hpp"
#include "ilvs/controller.hpp"
#include "ilvs/gmr.hpp"
#include "model_file.hpp"

namespace mx = ilvs::model_export;

namespace ilvs::fuzz {
namespace {

// What parseModelFile() promises about a model it returns (docs/model_export.md, "Model file").
void checkParsed(const mx::ModelFile& model) {
  const int k = model.gmm.components();
  FUZZ_CHECK(k >= 1 && k <= kGmrMaxComponents);
  FUZZ_CHECK(model.gmm.weights.allFinite() && (model.gmm.weights.array() > 0).all());
  FUZZ_CHECK(std::fabs(model.gmm.weights.sum() - 1.0) <= 1e-6);
  FUZZ_CHECK(model.gmm.means.size() == static_cast<std::size_t>(k) && model.gmm.covariances.size() == model.gmm.means.size());
  for (int i = 0; i < k; ++i) {
    const auto& mean = model.gmm.means[static_cast<std::size_t>(i)];
    const auto& cov = model.gmm.covariances[static_cast<std::size_t>(i)];
    FUZZ_CHECK(mean.size() == mx::kJointDim && mean.allFinite());
    FUZZ_CHECK(cov.rows() == mx::kJointDim && cov.cols() == mx::kJointDim && cov.allFinite());
  }
  FUZZ_CHECK(model.scaling.shift.size() == mx::kJointDim && model.scaling.shift.allFinite());
  FUZZ_CHECK(model.scaling.scale.size() == mx::kJointDim && model.scaling.scale.allFinite());
  FUZZ_CHECK((model.scaling.scale.array() > 0).all());
  const mx::DemoMetadata& m = model.metadata;
  FUZZ_CHECK(std::isfinite(m.lambda) && m.lambda > 0 && std::isfinite(m.depth_m) && m.depth_m > 0);
  FUZZ_CHECK(std::isfinite(m.camera.fx_px) && m.camera.fx_px > 0 && std::isfinite(m.camera.fy_px) && m.camera.fy_px > 0);
  FUZZ_CHECK(std::isfinite(m.camera.cx_px) && std::isfinite(m.camera.cy_px));
  FUZZ_CHECK(m.camera.width_px >= 1 && m.camera.height_px >= 1);
  FUZZ_CHECK(m.desired_px.allFinite() && std::isfinite(m.tag_size_m));
  if (model.plus) {  // the "ilvs_plus" section (docs/ilvs_plus.md)
    const mx::IlvsPlusModel& p = *model.plus;
    FUZZ_CHECK(p.gmm.components() >= 1 && p.gmm.components() <= kGmrMaxComponents);
    for (const auto& mean : p.gmm.means) FUZZ_CHECK(mean.size() == mx::kPlusJointDim && mean.allFinite());
    for (int i = 0; i < kTwistDim; ++i) {
      FUZZ_CHECK(p.tables.fast_process_noise[i] > 0 && p.tables.slow_process_noise[i] > 0);
      FUZZ_CHECK(p.tables.measurement_variance[i] > 0);
    }
    FUZZ_CHECK(p.tables.error_gain >= 0 && p.tables.fade_full_log_density > p.tables.fade_zero_log_density);
    // The flags are 0 or 1 (booleans in the file, false when absent) and the trained sensor's
    // ranges are [low, high] with 0 <= low <= high <= 1e6 ([0, 1e6] when absent).
    for (double flag : {p.tables.input_normalized, p.tables.estimate_noise, p.tables.delay_update}) {
      FUZZ_CHECK(flag == 0 || flag == 1);
    }
    for (const double* range : {p.tables.sensor_noise_px, p.tables.sensor_latency_s, p.tables.sensor_period_s}) {
      FUZZ_CHECK(range[0] >= 0 && range[1] >= range[0] && range[1] <= 1e6);
    }
  }
}

void checkTwist(const Twist& v, const OutputLimits& limits) {
  for (int i = 0; i < kTwistDim; ++i) FUZZ_CHECK(std::isfinite(v(i)) && std::fabs(v(i)) <= limits.max_velocity(i));
}

// Both GMR kernels (the host's vector one and the Cortex-M7's scalar one) on a few inputs.
void evaluateBothKernels(const GmrView& gmr) {
  const float probes[] = {0.0f, 1e-3f, -0.05f, 3.0f, -1e6f, 1e30f};
  for (float p : probes) {
    Eigen::Matrix<Scalar, kGmrDim, 1> epsilon;
    for (int i = 0; i < kGmrDim; ++i) epsilon(i) = p * Scalar(i % 2 ? -1 : 1) + Scalar(1e-4) * Scalar(i);
    Eigen::Matrix<Scalar, kGmrDim, 1> rho;
    // On kOk ρ̂ is finite, otherwise it is zero (gmr.hpp).
    const GmrStatus scalar = detail::evaluateGmrWith<true>(gmr, epsilon, rho);
    FUZZ_CHECK(scalar == GmrStatus::kOk ? rho.allFinite() : rho.isZero(0));
    const GmrStatus vector = detail::evaluateGmrWith<false>(gmr, epsilon, rho);
    FUZZ_CHECK(vector == GmrStatus::kOk ? rho.allFinite() : rho.isZero(0));
  }
}

// The tables behind the node, servoing in GMR (or ILVS+) mode from features near and far from s*:
// the command stays finite and within the limits whatever the tables hold; refused tables never
// move it.
void runController(const ModelView& view, ModelCheck verdict, CompensationMode mode) {
  CanNodeConfig config;
  config.controller.mode = mode;
  config.controller.start_enabled = true;
  CanNode node;
  FUZZ_CHECK(node.init(view, config) == verdict);
  const OutputLimits limits = config.controller.limits;
  const std::uint16_t width = view.geometry->camera.width_px;
  const std::uint16_t height = view.geometry->camera.height_px;
  can::E2eSender host;
  const float shifts[] = {0.0f, 4.0f, -25.0f, 300.0f};
  std::uint64_t now_us = 0;
  std::uint8_t sequence = 0;
  for (int step = 0; step < 40; ++step) {
    FeatureSet set{};
    set.sequence = ++sequence;
    set.camera_time_ms = static_cast<std::uint16_t>(now_us / 1000);
    for (int i = 0; i < kFeatureDim; ++i) {
      const float limit = float(i % 2 ? height : width) - 1.0f;
      const float s = float(view.geometry->desired_px[i]) + shifts[(step / 10) % 4] * (i % 3 ? 1.0f : -0.5f);
      set.corners_px[i] = std::fmin(std::fmax(std::isfinite(s) ? s : 0.0f, 0.0f), limit);
    }
    const auto frames = can::encodeFeatureSet(set, host);
    can::CanFrame tx[kMaxTxFramesPerStep];
    node.step(now_us, frames.data(), frames.size(), 0, tx, kMaxTxFramesPerStep);
    now_us += 2000;
    checkTwist(node.outputs().velocity, limits);
    if (verdict != ModelCheck::kOk) {
      FUZZ_CHECK(node.outputs().velocity.isZero(0));
      FUZZ_CHECK(node.outputs().status.state == ControllerState::kSafeStop);
    }
  }
}

}  // namespace
}  // namespace ilvs::fuzz

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace ilvs;
  using namespace ilvs::fuzz;
  const std::string text(reinterpret_cast<const char*>(data), size);
  mx::ModelFile model;
  try {
    model = mx::parseModelFile(text, "fuzz.json");
  } catch (const mx::FormatError&) {
    return 0;
  }
  checkParsed(model);

  codegen::ModelData tables_data;
  try {
    tables_data = mx::toModelData(model);
  } catch (const mx::TrainingError&) {
    return 0;
  }
  // `ilvs-export check`: the float tables as the firmware holds them, and its own verdict.
  const codegen::FirmwareTables tables = codegen::toFirmwareTables(tables_data);
  const ModelView view = tables.view();
  const ModelCheck verdict = validateModel(view);
  FUZZ_CHECK(verdict != ModelCheck::kCrcMismatch && verdict != ModelCheck::kMissingGeometry &&
             verdict != ModelCheck::kWrongFormat && verdict != ModelCheck::kBadComponentCount);
  if (verdict == ModelCheck::kOk) evaluateBothKernels(view.gmr);
  runController(view, verdict, CompensationMode::kGmr);
  if (view.hasIlvsPlus()) runController(view, verdict, CompensationMode::kIlvsPlus);

  // `ilvs-export compile`: a header is written only for tables the firmware accepts.
  bool compiled = false;
  try {
    const std::string header = mx::compileHeader(model, "fuzz_model", "fuzz.json");
    FUZZ_CHECK(!header.empty());
    compiled = true;
  } catch (const mx::TrainingError&) {
  } catch (const mx::FormatError&) {
  }
  if (compiled) FUZZ_CHECK(verdict == ModelCheck::kOk);
  return 0;
}
