// bench-firmware: the real-time path's cost on this machine (Google Benchmark).
//   Gmr/11            GMR alone, K = 11 (target ≤ 300 ns)
//   CanNodeFullStep   4 feature frames decoded, law + GMR K = 11, limits, 2 twist frames encoded
//                     (target ≤ 1 µs)
//   CanNodeFullStepAuthenticated             the same inputs on an authenticated link: the feature
//                     set's authenticator verified (AES-128-CMAC, 2 blocks), the twist pair signed
//                     (1 block) and its authenticator encoded; AES on the CPU's AES instructions
//                     where it has them (x86-64 AES-NI)
//   CanNodeFullStepAuthenticatedPortableAes  the same with useAesInstructions(false): the portable
//                     bit-plane AES, as on aarch64
//   ControllerStep    CanNodeFullStep without the bus
// With the console output, the end of the run prints each authenticated step's time (and CPU time,
// the steadier figure on a shared machine) as a ratio of the unauthenticated one's (medians when
// repeated).
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cstdio>
#include <cstring>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "ilvs/can_node.hpp"
#include "ilvs/gmr.hpp"
#include "ilvs/protocol/authentication.hpp"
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

// The same step on an authenticated link: the same feature sets, each followed by its
// authenticator, and a signed twist pair out. The host signs the sets in chunks outside the timed
// loop (each set's freshness is new, so a recorded cycle cannot be replayed as the plain bench
// does).
void stepCanNodeAuthenticated(benchmark::State& state, const ModelView& model, CompensationMode mode,
                              bool aes_instructions) {
  crypto::useAesInstructions(aes_instructions);  // for the keys set from here on: the node's and the host's
  CanNodeConfig config;
  config.controller.mode = mode;
  config.controller.start_enabled = true;
  config.authenticated = true;
  LinkKey key;
  for (std::size_t i = 0; i < key.key.size(); ++i) key.key[i] = static_cast<std::uint8_t>(0x5C ^ (i * 29));
  key.boot_seed = 1;
  CanNode node;
  node.init(model, config, &key);
  can::SessionAuth host;
  host.start(can::AuthRole::kHost, key.key, 2);
  can::HostRx host_rx;
  host_rx.authenticateWith(&host);
  can::E2eSender host_tx;
  can::CanFrame tx[kMaxTxFramesPerStep];
  std::uint64_t now_us = 0;
  int twists = 0;
  auto toHost = [&](std::size_t sent) {
    for (std::size_t k = 0; k < sent; ++k) {
      can::HostRxEvent event;
      host_rx.accept(tx[k], event);
      twists += event.has_twist ? 1 : 0;
    }
  };
  // The handshake: the node's Session frame to the host, the host's to the node.
  toHost(node.step(now_us += 2000, nullptr, 0, 0, tx, kMaxTxFramesPerStep));
  const can::CanFrame session = can::encodeSession(can::kIdHostSession, host.announcement(), host_tx);
  toHost(node.step(now_us += 2000, &session, 1, 0, tx, kMaxTxFramesPerStep));
  if (!host.canSend()) {
    state.SkipWithError("no session");
    crypto::useAesInstructions(true);
    return;
  }
  constexpr std::size_t kChunk = 4096;
  std::vector<std::array<can::CanFrame, kCorners + 1>> frames(kChunk);
  std::size_t set_index = 0;
  auto sign = [&] {
    for (auto& group : frames) {
      can::CanFrame out[kCorners + 1];
      can::encodeFeatureSetAuthenticated(featureSet(std::uint8_t(set_index++ % 240 + 1)), host_tx, host, out);
      std::copy(out, out + kCorners + 1, group.begin());
    }
  };
  sign();
  std::size_t i = 0;
  for (; i < 4; ++i) toHost(node.step(now_us += 2000, frames[i].data(), frames[i].size(), 0, tx, kMaxTxFramesPerStep));  // boot → servo
  for (auto _ : state) {
    if (i == kChunk) {
      state.PauseTiming();
      sign();
      i = 0;
      state.ResumeTiming();
    }
    const auto& rx = frames[i++];
    benchmark::DoNotOptimize(node.step(now_us += 2000, rx.data(), rx.size(), 0, tx, kMaxTxFramesPerStep));
    benchmark::ClobberMemory();
  }
  // The host verified the warm-up's twists; the node took every set (none refused, the last
  // step's too).
  if (node.outputs().status.state != ControllerState::kServoing) {
    state.SkipWithError("controller is not servoing");
  } else if (twists == 0 || node.rejects().total() != 0 || !node.lastStepHadFeatures()) {
    state.SkipWithError("the authenticated link refused frames");
  }
  crypto::useAesInstructions(true);
}

void CanNodeFullStepAuthenticated(benchmark::State& state) {
  const GmrModel m(11);
  if (!crypto::aesInstructionsInUse()) state.SetLabel("no AES instructions: portable AES");
  stepCanNodeAuthenticated(state, m.model, CompensationMode::kGmr, true);
}
BENCHMARK(CanNodeFullStepAuthenticated);

void CanNodeFullStepAuthenticatedPortableAes(benchmark::State& state) {
  const GmrModel m(11);
  stepCanNodeAuthenticated(state, m.model, CompensationMode::kGmr, false);
}
BENCHMARK(CanNodeFullStepAuthenticatedPortableAes);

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

// The console output, and at its end the cost of authentication: each authenticated step's time
// over the unauthenticated one's.
class RatioReporter : public benchmark::ConsoleReporter {
 public:
  using benchmark::ConsoleReporter::ConsoleReporter;
  void ReportRuns(const std::vector<Run>& runs) override {
    benchmark::ConsoleReporter::ReportRuns(runs);
    for (const Run& run : runs) {
      if (run.error_occurred) continue;
      const std::string name = run.run_name.function_name;
      // One figure per benchmark: the median of repetitions, else the only run.
      if (run.run_type == Run::RT_Aggregate && run.aggregate_name != "median") continue;
      if (run.run_type == Run::RT_Iteration && run.repetitions > 1) continue;
      const double unit_ns = timeUnitToNs(run.time_unit);
      ns_[name] = {run.GetAdjustedRealTime() * unit_ns, run.GetAdjustedCPUTime() * unit_ns};
    }
  }
  void Finalize() override {
    benchmark::ConsoleReporter::Finalize();
    const auto plain = ns_.find("CanNodeFullStep");
    if (plain == ns_.end()) return;
    for (const char* name : {"CanNodeFullStepAuthenticated", "CanNodeFullStepAuthenticatedPortableAes"}) {
      const auto it = ns_.find(name);
      if (it == ns_.end()) continue;
      const Times& a = it->second;
      const Times& b = plain->second;
      std::fprintf(stdout, "%s / CanNodeFullStep: %.2f in time (%.0f / %.0f ns), %.2f in CPU (%.0f / %.0f ns)\n", name,
                   a.real / b.real, a.real, b.real, a.cpu / b.cpu, a.cpu, b.cpu);
    }
    std::fflush(stdout);
  }

 private:
  static double timeUnitToNs(benchmark::TimeUnit unit) {
    switch (unit) {
      case benchmark::kSecond: return 1e9;
      case benchmark::kMillisecond: return 1e6;
      case benchmark::kMicrosecond: return 1e3;
      default: return 1;
    }
  }
  struct Times {
    double real, cpu;  // ns per iteration
  };
  std::map<std::string, Times> ns_;
};

}  // namespace
}  // namespace ilvs

int main(int argc, char** argv) {
  // Another output format (--benchmark_format=json|csv): the library's own reporter, no ratio.
  bool console = true;
  for (int i = 1; i < argc; ++i) {
    if (std::strncmp(argv[i], "--benchmark_format=", 19) == 0 && std::strcmp(argv[i] + 19, "console") != 0) console = false;
  }
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  if (console) {
    ilvs::RatioReporter reporter(isatty(STDOUT_FILENO) ? benchmark::ConsoleReporter::OO_Color
                                                       : benchmark::ConsoleReporter::OO_None);
    benchmark::RunSpecifiedBenchmarks(&reporter);
  } else {
    benchmark::RunSpecifiedBenchmarks();
  }
  benchmark::Shutdown();
  return 0;
}
