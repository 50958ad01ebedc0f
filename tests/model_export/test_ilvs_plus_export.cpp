// ILVS+'s side of model_export (ilvs_plus.hpp): the samples file, the trust label, training (K, the
// fade, determinism) and the model file's "ilvs_plus" section.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <sstream>

#include "ilvs/control_law.hpp"
#include "ilvs_plus.hpp"
#include "model_file.hpp"

namespace ilvs::model_export {
namespace {

using ::testing::HasSubstr;

DemoMetadata metadata() {
  DemoMetadata m;
  m.lambda = 2;
  m.depth_m = 0.09116;
  m.camera = {1396.8, 1396.8, 960, 540, 1920, 1080};
  m.desired_px << 730, 770, 1190, 770, 1190, 310, 730, 310;
  m.source = "unit test";
  return m;
}

IlvsPlusTablesT<double> filters() {
  const IlvsPlusTables f = defaultIlvsPlusFilters();
  IlvsPlusTablesT<double> out{};
  for (int i = 0; i < kTwistDim; ++i) {
    out.fast_process_noise[i] = f.fast_process_noise[i];
    out.slow_process_noise[i] = f.slow_process_noise[i];
    out.measurement_variance[i] = f.measurement_variance[i];
  }
  out.error_gain = f.error_gain;
  // Recorded behind a law with raw x = (ε, Δ) and the model's own r and q (the synthetic samples'
  // x below is that raw x).
  out.input_normalized = 0;
  out.estimate_noise = 0;
  out.delay_update = 0;
  return out;
}

// Synthetic samples of the two situations ILVS+ tells apart: at a steady belt speed the slow
// filter is right and the fast one noisy (Δ small, τ* near 1); just after a speed change the slow
// one lags and the fast one is right (Δ large, τ* near 0).
PlusSamples synthetic(int demos, int per_demo, unsigned seed) {
  PlusSamples out;
  out.metadata = metadata();
  out.filters = filters();
  std::mt19937 rng(seed);
  std::normal_distribution<double> normal;
  for (int d = 0; d < demos; ++d) {
    Vector6d truth;
    for (int i = 0; i < kTwistDim; ++i) truth(i) = 0.05 * normal(rng);
    for (int n = 0; n < per_demo; ++n) {
      PlusSample s;
      s.t_s = n / 30.0;
      s.demo = d;
      const bool changed = n % 4 == 0;
      for (int i = 0; i < kTwistDim; ++i) {
        s.epsilon(i) = 1e-4 * normal(rng);
        s.fast(i) = truth(i) + 2e-3 * normal(rng);
        s.slow(i) = changed ? truth(i) + 0.05 * (normal(rng) > 0 ? 1 : -1) : truth(i) + 1e-5 * normal(rng);
      }
      s.rho = -truth;
      s.input << s.epsilon, s.fast - s.slow;  // x = (ε, Δ), raw (filters().input_normalized = 0)
      // The law's sensor estimate: 0.25-0.35 px of corner noise, 20-40 ms of age, a 30 Hz camera.
      s.noise_px = 0.3 + 0.05 * std::sin(0.1 * n + d);
      s.latency_s = 0.03 + 0.01 * std::cos(0.07 * n + d);
      s.period_s = 1.0 / 30;
      out.samples.push_back(s);
    }
  }
  return out;
}

TEST(IlvsPlusSamples, FormatAndParseRoundTrip) {
  const PlusSamples samples = synthetic(2, 5, 1);
  const PlusSamples again = parsePlusSamples(formatPlusSamples(samples), "samples.csv");
  ASSERT_EQ(again.samples.size(), samples.samples.size());
  for (std::size_t i = 0; i < samples.samples.size(); ++i) {
    EXPECT_EQ(again.samples[i].demo, samples.samples[i].demo);
    EXPECT_TRUE(again.samples[i].slow.isApprox(samples.samples[i].slow, 1e-9));
    EXPECT_TRUE(again.samples[i].rho.isApprox(samples.samples[i].rho, 1e-9));
  }
  EXPECT_DOUBLE_EQ(again.filters.error_gain, samples.filters.error_gain);
  EXPECT_NEAR(again.filters.slow_process_noise[3], samples.filters.slow_process_noise[3], 1e-18);
  EXPECT_EQ(again.metadata.source, "unit test");
}

// Format 2 carries the law's own x and sensor estimate per sample and, in its header, how x was
// formed and the sensor handling the samples were recorded behind: all of it survives the file.
TEST(IlvsPlusSamples, FormatTwoKeepsTheLawsInputItsSensorEstimateAndTheFlags) {
  for (const bool normalized : {false, true}) {
    PlusSamples samples = synthetic(2, 6, 11);
    samples.filters.input_normalized = normalized ? 1 : 0;
    samples.filters.estimate_noise = normalized ? 1 : 0;
    samples.filters.delay_update = 1;  // the two handling flags independent of each other
    for (std::size_t i = 0; i < samples.samples.size(); ++i) {
      PlusSample& s = samples.samples[i];
      // An x that is not (ε, Δ): the file must keep it as given, not recompute it.
      for (int j = 0; j < kIlvsPlusInputDim; ++j) s.input(j) = 0.37 * double(j) - 1.1 * double(i) + 1e-7;
      s.noise_px = 0.1 + 0.17 * double(i);
      s.latency_s = 0.004 * double(i);
      s.period_s = i == 0 ? 0 : 1.0 / (15 + double(i));  // 0: no period measured yet
    }
    const std::string text = formatPlusSamples(samples);
    EXPECT_NE(text.find(normalized ? "# trust_input: normalized\n" : "# trust_input: raw\n"), std::string::npos) << text;
    EXPECT_NE(text.find(normalized ? "# sensor_handling: 1 1\n" : "# sensor_handling: 0 1\n"), std::string::npos) << text;
    const PlusSamples again = parsePlusSamples(text, "samples.csv");
    EXPECT_EQ(again.filters.input_normalized, samples.filters.input_normalized);
    EXPECT_EQ(again.filters.estimate_noise, samples.filters.estimate_noise);
    EXPECT_EQ(again.filters.delay_update, samples.filters.delay_update);
    ASSERT_EQ(again.samples.size(), samples.samples.size());
    for (std::size_t i = 0; i < samples.samples.size(); ++i) {
      const PlusSample &a = again.samples[i], &s = samples.samples[i];
      for (int j = 0; j < kIlvsPlusInputDim; ++j) {
        EXPECT_NEAR(a.input(j), s.input(j), 1e-9 * std::max(1.0, std::abs(s.input(j)))) << "sample " << i << " x" << j;
      }
      // Written with 10 significant digits.
      EXPECT_NEAR(a.noise_px, s.noise_px, 1e-9 * s.noise_px) << "sample " << i;
      EXPECT_NEAR(a.latency_s, s.latency_s, 1e-9 * s.latency_s) << "sample " << i;
      EXPECT_NEAR(a.period_s, s.period_s, 1e-9 * s.period_s) << "sample " << i;
      EXPECT_TRUE(a.epsilon.isApprox(s.epsilon, 1e-9)) << "sample " << i;
      EXPECT_TRUE(a.fast.isApprox(s.fast, 1e-9)) << "sample " << i;
    }
    // And once more: formatting what was parsed gives the same file.
    EXPECT_EQ(formatPlusSamples(again), text);
  }
}

// ",0" n times: the rest of a row of zeros.
std::string zeros(int n) {
  std::string out;
  for (int i = 0; i < n; ++i) out += ",0";
  return out;
}

TEST(IlvsPlusSamples, MalformedFilesAreRejectedNamingTheLine) {
  const std::string good = formatPlusSamples(synthetic(1, 3, 2));
  ASSERT_EQ(std::count(good.begin(), good.end(), '\n'), 16) << "13 header lines and 3 rows:\n" << good;
  auto replaced = [&good](const std::string& from, const std::string& to) {
    std::string text = good;
    const auto at = text.find(from);
    EXPECT_NE(at, std::string::npos) << from;
    return at == std::string::npos ? text : text.replace(at, from.size(), to);
  };
  const std::vector<std::pair<std::string, std::string>> cases = {
      {replaced("# ilvs-plus-samples 2", "# ilvs-demonstrations 1"), "ILVS+ samples"},
      // A format-1 file (no x, no sensor columns) is not read as format 2.
      {replaced("# ilvs-plus-samples 2", "# ilvs-plus-samples 1"), "samples.csv:1: not an ILVS+ samples file"},
      {replaced("# error_gain: 1", "# error_gain: -1"), "error_gain must not be negative"},
      {replaced("# fast_process_noise:", "# fast_process_noise: 0"), "fast_process_noise"},
      {replaced("# trust_input: raw", "# trust_input: scaled"), "trust_input must be normalized or raw"},
      {replaced("# sensor_handling: 0 0", "# sensor_handling: 0 2"), "sensor_handling: two flags, each 0 or 1"},
      {replaced("# sensor_handling: 0 0", "# sensor_handling: 1"), "sensor_handling"},
      {replaced("# trust_input: raw\n", ""), "metadata 'trust_input' is missing"},
      {replaced("# sensor_handling: 0 0\n", ""), "metadata 'sensor_handling' is missing"},
      // Format 2's rows: 2 + 4 × 6 + 12 + 3 = 41 values (the column header is line 13, the rows 14-16).
      {good + "1,0,1,2,3\n", "samples.csv:17: expected 41 values, got 5"},
      {good + "1,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n", "samples.csv:17: expected 41 values, got 26"},
      {good + "1,0,nan" + zeros(38) + "\n", "samples.csv:17: eps0: 'nan' is not finite"},
      {good + "1,0" + zeros(36) + ",inf,0,0\n", "samples.csv:17: noise_px: 'inf' is not finite"},
  };
  for (const auto& [text, says] : cases) {
    try {
      parsePlusSamples(text, "samples.csv");
      ADD_FAILURE() << "accepted; expected '" << says << "'";
    } catch (const FormatError& e) {
      EXPECT_THAT(e.what(), HasSubstr("samples.csv")) << e.what();
      EXPECT_THAT(e.what(), HasSubstr(says)) << e.what();
    }
  }
}

// The paper's training set from ILVS+ samples: ε as recorded, ρ = ρ*, the samples' geometry.
TEST(IlvsPlusSamples, GiveThePapersTrainingSetTheirEpsilonAndRho) {
  const PlusSamples samples = synthetic(3, 7, 9);
  const TrainingSet set = paperTrainingSet(samples);
  ASSERT_EQ(set.joint.rows(), 21);
  ASSERT_EQ(set.joint.cols(), kJointDim);
  for (std::size_t n = 0; n < samples.samples.size(); ++n) {
    const auto row = static_cast<Eigen::Index>(n);
    EXPECT_EQ(Vector6d(set.joint.row(row).head<kTwistDim>().transpose()), samples.samples[n].epsilon);
    EXPECT_EQ(Vector6d(set.joint.row(row).tail<kTwistDim>().transpose()), samples.samples[n].rho);
    EXPECT_EQ(set.demo_of_row[n], samples.samples[n].demo);
  }
  EXPECT_DOUBLE_EQ(set.geometry.depth_m, 0.09116);
  EXPECT_DOUBLE_EQ(set.geometry.lambda, 2);
  PlusSamples flat = samples;
  flat.metadata.depth_m = 0;  // no interaction matrix
  EXPECT_THROW(paperTrainingSet(flat), TrainingError);
}

TEST(IlvsPlusTraining, TheLabelIsTheShareOfTheFastFiltersError) {
  PlusSample s;
  s.rho = -Vector6d::Constant(0.1);
  s.fast = Vector6d::Constant(0.1);
  s.slow = Vector6d::Constant(0.2);
  EXPECT_DOUBLE_EQ(trustLabel(s, filters()), 0.0) << "the fast one is right: no trust in the slow one";
  std::swap(s.fast, s.slow);
  EXPECT_DOUBLE_EQ(trustLabel(s, filters()), 1.0);
  s.fast = s.slow = Vector6d::Constant(0.1);
  EXPECT_DOUBLE_EQ(trustLabel(s, filters()), 0.5) << "both right: nothing to choose";
}

TEST(IlvsPlusTraining, LearnsWhenToTrustTheSlowFilterAndIsDeterministic) {
  const PlusSamples samples = synthetic(6, 200, 3);
  PlusTrainOptions options;
  const IlvsPlusModel a = trainIlvsPlus(samples, 2, options);
  const IlvsPlusModel b = trainIlvsPlus(samples, 2, options);
  EXPECT_EQ(a.gmm.weights, b.gmm.weights);
  EXPECT_EQ(a.gmm.means, b.gmm.means);
  EXPECT_EQ(a.tables.fade_full_log_density, b.tables.fade_full_log_density);
  EXPECT_GT(a.tables.fade_full_log_density, a.tables.fade_zero_log_density);
  EXPECT_EQ(a.tables.error_gain, samples.filters.error_gain) << "the filters come from the samples";

  const PlusPredictor predictor(a);
  Eigen::Matrix<double, kIlvsPlusInputDim, 1> steady = Eigen::Matrix<double, kIlvsPlusInputDim, 1>::Zero();
  Eigen::Matrix<double, kIlvsPlusInputDim, 1> changed = steady;
  changed.tail<kTwistDim>() = Vector6d::Constant(0.05);
  double steady_density = 0, far_density = 0;
  EXPECT_GT(predictor.predict(steady, &steady_density), 0.5) << "Δ ≈ 0: trust the slow filter";
  EXPECT_LT(predictor.predict(changed), 0.5) << "Δ large: the slow filter lags";
  Eigen::Matrix<double, kIlvsPlusInputDim, 1> far = steady;
  far.head<kTwistDim>() = Vector6d::Constant(0.5);  // ε far beyond every sample
  predictor.predict(far, &far_density);
  EXPECT_GT(steady_density, a.tables.fade_full_log_density) << "inside the data: full weight";
  EXPECT_LT(far_density, a.tables.fade_zero_log_density) << "far from the data: faded out";
  EXPECT_LT(plusPredictionRmse(a, samples), 0.2);
}

TEST(IlvsPlusTraining, KIsChosenByFoldsOverWholeDemonstrations) {
  const PlusSamples samples = synthetic(4, 120, 4);
  PlusTrainOptions options;
  options.folds = 2;
  IlvsPlusModel chosen;
  const Selection selection = selectPlusComponents(samples, 1, 2, options, nullptr, &chosen);
  ASSERT_EQ(selection.rows.size(), 2u);
  EXPECT_GE(selection.chosen, 1);
  for (const SelectionRow& row : selection.rows) EXPECT_TRUE(row.feasible) << row.note;
  // The search's own fit of the chosen K (its folds ran in parallel) is the one a new fit gives.
  const IlvsPlusModel again = trainIlvsPlus(samples, selection.chosen, options);
  EXPECT_EQ(chosen.gmm.weights, again.gmm.weights);
  EXPECT_EQ(chosen.gmm.means, again.gmm.means);
  EXPECT_EQ(chosen.scaling.shift, again.scaling.shift);
  EXPECT_EQ(chosen.tables.fade_zero_log_density, again.tables.fade_zero_log_density);
  EXPECT_EQ(chosen.training.dump(), again.training.dump());
  const Selection twice = selectPlusComponents(samples, 1, 2, options, nullptr);
  for (std::size_t i = 0; i < selection.rows.size(); ++i) EXPECT_EQ(twice.rows[i].lodo_rmse, selection.rows[i].lodo_rmse);
  PlusSamples one = synthetic(1, 120, 5);
  EXPECT_THROW(selectPlusComponents(one, 1, 2, options, nullptr), TrainingError);
}

TEST(IlvsPlusTraining, MergingRoundsBehindOtherFiltersIsRefused) {
  PlusSamples a = synthetic(2, 10, 6), b = synthetic(2, 10, 7);
  const PlusSamples merged = mergePlusSamples({a, b});
  EXPECT_EQ(merged.demoIds().size(), 4u) << "ids renumbered, kept distinct";
  b.filters.error_gain = 2;
  EXPECT_THROW(mergePlusSamples({a, b}), TrainingError);
}

// Rounds whose x was formed differently (raw or in noise units), or recorded behind a different
// sensor handling, are not one data set: the trust would be fitted on inputs of two kinds.
TEST(IlvsPlusTraining, MergingRoundsOfAnotherInputOrSensorHandlingIsRefused) {
  const PlusSamples a = synthetic(2, 10, 6);
  ASSERT_NO_THROW(mergePlusSamples({a, synthetic(2, 10, 7)}));
  double IlvsPlusTablesT<double>::*const flags[] = {&IlvsPlusTablesT<double>::input_normalized,
                                                    &IlvsPlusTablesT<double>::estimate_noise,
                                                    &IlvsPlusTablesT<double>::delay_update};
  for (auto flag : flags) {
    PlusSamples b = synthetic(2, 10, 7);
    b.filters.*flag = 1;
    EXPECT_THROW(mergePlusSamples({a, b}), TrainingError);
    EXPECT_THROW(mergePlusSamples({b, a}), TrainingError);
    PlusSamples c = a;
    c.filters.*flag = 1;
    EXPECT_NO_THROW(mergePlusSamples({b, c})) << "the same flags: one data set";
  }
  // Through the files, as train-plus merges them: the header's flags are what differ.
  PlusSamples normalized = synthetic(2, 10, 8);
  normalized.filters.input_normalized = 1;
  const PlusSamples read_a = parsePlusSamples(formatPlusSamples(a), "round0.csv");
  const PlusSamples read_b = parsePlusSamples(formatPlusSamples(normalized), "round1.csv");
  EXPECT_THROW(mergePlusSamples({read_a, read_b}), TrainingError);
}

// train-plus fits the trust on the x the law formed (PlusSample::input), not on (ε, Δ) recomputed,
// keeps the samples' flags in the model and sets the model's sensor from the law's estimates over
// the samples: their 1st to 99th percentiles (periods of 0, none measured yet, left out).
TEST(IlvsPlusTraining, TheModelTakesTheSamplesFlagsAndTheirSensorRange) {
  PlusSamples samples = synthetic(4, 150, 12);
  samples.filters.input_normalized = 1;
  samples.filters.estimate_noise = 1;
  samples.filters.delay_update = 0;
  for (std::size_t i = 0; i < samples.samples.size(); ++i) {
    PlusSample& s = samples.samples[i];
    s.noise_px = 0.2 + 0.8 * double(i % 101) / 100;     // uniform over 0.2-1.0 px
    s.latency_s = 0.01 * double(i % 11);                // 0-100 ms
    s.period_s = i % 10 == 0 ? 0 : 1.0 / (15 + double(i % 46));  // 15-60 Hz, some not yet measured
  }
  const IlvsPlusModel model = trainIlvsPlus(samples, 2, PlusTrainOptions{});
  EXPECT_EQ(model.tables.input_normalized, 1);
  EXPECT_EQ(model.tables.estimate_noise, 1);
  EXPECT_EQ(model.tables.delay_update, 0);
  EXPECT_NEAR(model.tables.sensor_noise_px[0], 0.2 + 0.8 * 0.01, 0.01);
  EXPECT_NEAR(model.tables.sensor_noise_px[1], 0.2 + 0.8 * 0.99, 0.01);
  EXPECT_NEAR(model.tables.sensor_latency_s[0], 0.0, 1e-9);
  EXPECT_NEAR(model.tables.sensor_latency_s[1], 0.1, 1e-9);
  EXPECT_GT(model.tables.sensor_period_s[0], 1.0 / 60 - 1e-9) << "the unmeasured periods (0) are left out";
  EXPECT_LT(model.tables.sensor_period_s[0], 1.0 / 55);
  EXPECT_GT(model.tables.sensor_period_s[1], 1.0 / 16);
  EXPECT_LT(model.tables.sensor_period_s[1], 1.0 / 15 + 1e-9);

  // The fit is on x: the same samples with x scaled by 10 give means 10 × as far out.
  PlusSamples scaled = samples;
  for (PlusSample& s : scaled.samples) s.input *= 10;
  const IlvsPlusModel wider = trainIlvsPlus(scaled, 2, PlusTrainOptions{});
  EXPECT_NEAR(wider.scaling.scale(0), 10 * model.scaling.scale(0), 1e-6 * wider.scaling.scale(0));
  EXPECT_NEAR(wider.scaling.scale(kTwistDim), 10 * model.scaling.scale(kTwistDim), 1e-6 * wider.scaling.scale(kTwistDim));
}

TEST(IlvsPlusModelFile, TheSectionRoundTripsAndBadValuesAreRefused) {
  ModelFile model;
  model.metadata = metadata();
  const PlusSamples samples = synthetic(3, 100, 8);
  // The paper's part: a one-component GMM of the right shape.
  model.gmm.weights = Eigen::VectorXd::Ones(1);
  model.gmm.means = {Eigen::VectorXd::Zero(2 * kTwistDim)};
  model.gmm.covariances = {Eigen::MatrixXd::Identity(2 * kTwistDim, 2 * kTwistDim)};
  model.scaling.shift = Eigen::VectorXd::Zero(2 * kTwistDim);
  model.scaling.scale = Eigen::VectorXd::Ones(2 * kTwistDim);
  model.plus = trainIlvsPlus(samples, 1, PlusTrainOptions{});
  // The flags and the sensor it was trained on, each different from the defaults of a file without them.
  model.plus->tables.input_normalized = 1;
  model.plus->tables.estimate_noise = 0;
  model.plus->tables.delay_update = 1;
  const double noise[2] = {0.21, 0.43}, latency[2] = {0.005, 0.075}, period[2] = {1.0 / 60, 1.0 / 25};
  std::copy(noise, noise + 2, model.plus->tables.sensor_noise_px);
  std::copy(latency, latency + 2, model.plus->tables.sensor_latency_s);
  std::copy(period, period + 2, model.plus->tables.sensor_period_s);
  const nlohmann::json good = toJson(model);
  const ModelFile again = parseModelFile(good.dump(), "model.json");
  ASSERT_TRUE(again.plus.has_value());
  EXPECT_EQ(again.plus->gmm.means, model.plus->gmm.means);
  EXPECT_EQ(again.plus->tables.error_gain, model.plus->tables.error_gain);
  EXPECT_EQ(again.plus->tables.fade_zero_log_density, model.plus->tables.fade_zero_log_density);
  EXPECT_EQ(again.plus->tables.input_normalized, 1);
  EXPECT_EQ(again.plus->tables.estimate_noise, 0);
  EXPECT_EQ(again.plus->tables.delay_update, 1);
  EXPECT_TRUE(good["ilvs_plus"]["input_normalized"].is_boolean()) << "written as booleans";
  for (int i = 0; i < 2; ++i) {
    EXPECT_EQ(again.plus->tables.sensor_noise_px[i], noise[i]) << i;
    EXPECT_EQ(again.plus->tables.sensor_latency_s[i], latency[i]) << i;
    EXPECT_EQ(again.plus->tables.sensor_period_s[i], period[i]) << i;
  }
  EXPECT_EQ(toJson(again).dump(), good.dump()) << "written again, the same file";
  const std::vector<std::pair<std::function<void(nlohmann::json&)>, std::string>> cases = {
      {[](nlohmann::json& j) { j["ilvs_plus"]["error_gain"] = -0.5; }, "error_gain: must not be negative"},
      {[](nlohmann::json& j) { j["ilvs_plus"]["filters"]["slow_process_noise"][2] = 0; }, "must be positive"},
      {[](nlohmann::json& j) { j["ilvs_plus"]["fade"]["full_log_density"] = -1e9; }, "full_log_density must be above"},
      {[](nlohmann::json& j) { j["ilvs_plus"]["means"][0].erase(0); }, "expected 13 entries"},
      // The sensor's ranges: [low, high] with 0 <= low <= high, each named.
      {[](nlohmann::json& j) { j["ilvs_plus"]["sensor"]["noise_px"] = {1, 0.5}; }, "ilvs_plus.sensor.noise_px: must be [low, high]"},
      {[](nlohmann::json& j) { j["ilvs_plus"]["sensor"]["latency_s"] = {-0.01, 0.05}; }, "ilvs_plus.sensor.latency_s: must be [low, high]"},
      {[](nlohmann::json& j) { j["ilvs_plus"]["sensor"]["period_s"] = {-0.04, -0.02}; }, "ilvs_plus.sensor.period_s: must be [low, high]"},
      {[](nlohmann::json& j) { j["ilvs_plus"]["sensor"]["period_s"] = {0.02}; }, "ilvs_plus.sensor.period_s: expected 2 entries"},
      {[](nlohmann::json& j) { j["ilvs_plus"]["sensor"].erase("latency_s"); }, "ilvs_plus.sensor.latency_s: missing"},
      // The flags are booleans: not 0/1, not strings.
      {[](nlohmann::json& j) { j["ilvs_plus"]["input_normalized"] = 1; }, "ilvs_plus.input_normalized: must be true or false"},
      {[](nlohmann::json& j) { j["ilvs_plus"]["estimate_noise"] = "true"; }, "ilvs_plus.estimate_noise: must be true or false"},
      {[](nlohmann::json& j) { j["ilvs_plus"]["delay_update"] = nullptr; }, "ilvs_plus.delay_update: must be true or false"},
  };
  for (const auto& [corrupt, says] : cases) {
    nlohmann::json j = good;
    corrupt(j);
    try {
      parseModelFile(j.dump(), "model.json");
      ADD_FAILURE() << "accepted; expected '" << says << "'";
    } catch (const FormatError& e) {
      EXPECT_THAT(e.what(), HasSubstr(says)) << e.what();
    }
  }
}

// A model file written before the flags and the sensor range reads as trained before them: raw x,
// the model's r and q throughout, every set as if taken now, any sensor; each flag and the sensor
// are optional on their own.
TEST(IlvsPlusModelFile, AFileWithoutTheNewFieldsReadsAsTrainedBeforeThem) {
  ModelFile model;
  model.metadata = metadata();
  model.gmm.weights = Eigen::VectorXd::Ones(1);
  model.gmm.means = {Eigen::VectorXd::Zero(2 * kTwistDim)};
  model.gmm.covariances = {Eigen::MatrixXd::Identity(2 * kTwistDim, 2 * kTwistDim)};
  model.scaling.shift = Eigen::VectorXd::Zero(2 * kTwistDim);
  model.scaling.scale = Eigen::VectorXd::Ones(2 * kTwistDim);
  model.plus = trainIlvsPlus(synthetic(3, 100, 8), 1, PlusTrainOptions{});
  model.plus->tables.input_normalized = model.plus->tables.estimate_noise = model.plus->tables.delay_update = 1;
  model.plus->tables.sensor_noise_px[0] = 0.3;
  nlohmann::json old = toJson(model);
  for (const char* key : {"input_normalized", "estimate_noise", "delay_update", "sensor"}) {
    ASSERT_TRUE(old["ilvs_plus"].contains(key)) << key;
    old["ilvs_plus"].erase(key);
  }
  const ModelFile read = parseModelFile(old.dump(), "old.json");
  ASSERT_TRUE(read.plus.has_value());
  const IlvsPlusTablesT<double>& t = read.plus->tables;
  EXPECT_EQ(t.input_normalized, 0);
  EXPECT_EQ(t.estimate_noise, 0);
  EXPECT_EQ(t.delay_update, 0);
  for (const double* range : {t.sensor_noise_px, t.sensor_latency_s, t.sensor_period_s}) {
    EXPECT_EQ(range[0], 0);
    EXPECT_EQ(range[1], 1e6);
  }
  // One flag given alone is read; the others keep their defaults.
  nlohmann::json one = old;
  one["ilvs_plus"]["delay_update"] = true;
  const ModelFile partly = parseModelFile(one.dump(), "one.json");
  EXPECT_EQ(partly.plus->tables.delay_update, 1);
  EXPECT_EQ(partly.plus->tables.input_normalized, 0);
  EXPECT_EQ(partly.plus->tables.estimate_noise, 0);
}

// The checked-in default model is the paper's model with ILVS+ beside it: its paper part is the
// 3-demonstration model checked in beside it (kind "ilvs" and experiments 1–6 run exactly that).
TEST(IlvsPlusModelFile, TheDefaultModelsPaperPartIsThePaperModel) {
  const ModelFile with_plus = readModelFile(ILVS_CHECKED_IN_DEFAULT_MODEL_JSON);
  const ModelFile paper = readModelFile(ILVS_PAPER_MODEL_JSON);
  ASSERT_TRUE(with_plus.plus.has_value()) << "the default model has an ILVS+ part";
  EXPECT_FALSE(paper.plus.has_value());
  EXPECT_EQ(with_plus.gmm.weights, paper.gmm.weights);
  EXPECT_EQ(with_plus.gmm.means, paper.gmm.means);
  EXPECT_EQ(with_plus.gmm.covariances, paper.gmm.covariances);
  EXPECT_EQ(with_plus.scaling.shift, paper.scaling.shift);
  EXPECT_EQ(with_plus.scaling.scale, paper.scaling.scale);
  EXPECT_EQ(with_plus.metadata.desired_px, paper.metadata.desired_px);
  EXPECT_EQ(with_plus.metadata.depth_m, paper.metadata.depth_m);
  EXPECT_EQ(with_plus.training, paper.training);
}

}  // namespace
}  // namespace ilvs::model_export
