// bench-firmware: the real-time path's cost on this machine (Google Benchmark).
//   Gmr/11            GMR alone, K = 11 (target ≤ 300 ns)
//   CanNodeFullStep   4 feature frames decoded, law + GMR K = 11, limits, 2 twist frames encoded
//                     (target ≤ 1 µs)
//   ControllerStep    the same without the bus
#include <benchmark/benchmark.h>

#include <random>

#include "ilvs/can_node.hpp"
#include "ilvs/gmr.hpp"
#include "model/default_model.hpp"
#include "random_gmm.hpp"

namespace ilvs {
namespace {

struct GmrModel {
  testing::RandomGmr random;
  ModelView model = defaultModel();
  explicit GmrModel(int k) : random(testing::makeRandomGmr(k, 1234)) {
    model.gmr = random.tables.view();
    model.crc32 = modelCrc(model);
  }
};

// Inputs spread around the data (standardized radius ~1–3), cycled so branch predictors and
// caches see varying values.
std::vector<Eigen::Matrix<Scalar, 6, 1>> gmrInputs(const GmrModel& m, int count) {
  std::mt19937 rng(7);
  std::normal_distribution<Scalar> normal(0, Scalar(1.5));
  std::vector<Eigen::Matrix<Scalar, 6, 1>> inputs(count);
  for (auto& x : inputs) {
    for (int i = 0; i < 6; ++i) {
      x(i) = m.random.tables.scaling.input_shift[i] + normal(rng) / m.random.tables.scaling.input_inv_scale[i];
    }
  }
  return inputs;
}

void Gmr(benchmark::State& state) {
  const GmrModel m(static_cast<int>(state.range(0)));
  const auto inputs = gmrInputs(m, 256);
  Eigen::Matrix<Scalar, 6, 1> rho;
  std::size_t i = 0;
  for (auto _ : state) {
    evaluateGmr(m.model.gmr, inputs[i++ & 255], rho);
    benchmark::DoNotOptimize(rho);
  }
}
BENCHMARK(Gmr)->Arg(1)->Arg(5)->Arg(11)->Arg(15);

FeatureSet featureSet(std::uint8_t sequence) {
  FeatureSet set{};
  set.sequence = sequence;
  set.camera_time_ms = static_cast<std::uint16_t>(sequence * 33u % 4096u);
  const GeometryTables& g = *defaultModel().geometry;
  for (int i = 0; i < kFeatureDim; ++i) set.corners_px[i] = g.desired_px[i] + float((sequence * (i + 3)) % 17) - 8.0f;
  return set;
}

// CanNode::step with 4 corner frames in, the law in `mode`, twist frames out.
void stepCanNode(benchmark::State& state, const ModelView& model, CompensationMode mode) {
  CanNodeConfig config;
  config.controller.mode = mode;
  config.controller.start_enabled = true;
  CanNode node;
  node.init(model, config);
  // Pre-encode a cycle of feature sets (the host's work, not the firmware's).
  can::E2eSender host;
  std::vector<std::array<can::CanFrame, kCorners>> frames;
  for (int s = 0; s < 240; ++s) frames.push_back(can::encodeFeatureSet(featureSet(std::uint8_t(s + 1)), host));
  can::CanFrame tx[kMaxTxFramesPerStep];
  std::uint64_t now_us = 0;
  std::size_t i = 0;
  for (; i < 4; ++i) node.step(now_us += 2000, frames[i].data(), kCorners, 0, tx, kMaxTxFramesPerStep);  // boot → servo
  for (auto _ : state) {
    const auto& rx = frames[i++ % frames.size()];
    benchmark::DoNotOptimize(node.step(now_us += 2000, rx.data(), rx.size(), 0, tx, kMaxTxFramesPerStep));
    benchmark::ClobberMemory();
  }
  if (node.outputs().status.state != ControllerState::kServoing) {
    state.SkipWithError("controller is not servoing");
  }
}

void CanNodeFullStep(benchmark::State& state) {
  const GmrModel m(11);
  stepCanNode(state, m.model, CompensationMode::kGmr);
}
BENCHMARK(CanNodeFullStep);

// ILVS+ with the compiled-in model's tables (two filters, the trust GMR 12 -> 1).
void CanNodeFullStepIlvsPlus(benchmark::State& state) {
  if (!defaultModel().hasIlvsPlus()) {
    state.SkipWithError("the compiled-in model has no ILVS+ part");
    return;
  }
  stepCanNode(state, defaultModel(), CompensationMode::kIlvsPlus);
}
BENCHMARK(CanNodeFullStepIlvsPlus);

void ControllerStep(benchmark::State& state) {
  const GmrModel m(11);
  ControllerConfig config;
  config.mode = CompensationMode::kGmr;
  config.start_enabled = true;
  Controller controller;
  controller.init(m.model, config);
  std::vector<FeatureSet> sets;
  for (int s = 0; s < 240; ++s) sets.push_back(featureSet(std::uint8_t(s + 1)));
  std::uint64_t now_us = 0;
  std::size_t i = 0;
  for (auto _ : state) {
    ControllerInputs in;
    in.features = &sets[i++ % sets.size()];
    benchmark::DoNotOptimize(controller.step(now_us += 2000, in));
  }
}
BENCHMARK(ControllerStep);

}  // namespace
}  // namespace ilvs

BENCHMARK_MAIN();
