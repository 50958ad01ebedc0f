// ILVS+'s side of model_export (ilvs_plus.hpp): the samples file, the trust label, training (K, the
// fade, determinism) and the model file's "ilvs_plus" section.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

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

TEST(IlvsPlusSamples, MalformedFilesAreRejectedNamingTheLine) {
  const std::string good = formatPlusSamples(synthetic(1, 3, 2));
  auto replaced = [&good](const std::string& from, const std::string& to) {
    std::string text = good;
    const auto at = text.find(from);
    EXPECT_NE(at, std::string::npos) << from;
    return at == std::string::npos ? text : text.replace(at, from.size(), to);
  };
  const std::vector<std::pair<std::string, std::string>> cases = {
      {replaced("# ilvs-plus-samples 1", "# ilvs-demonstrations 1"), "ILVS+ samples"},
      {replaced("# error_gain: 1", "# error_gain: -1"), "error_gain must not be negative"},
      {replaced("# fast_process_noise:", "# fast_process_noise: 0"), "fast_process_noise"},
      {good + "1,0,1,2,3\n", "samples.csv:15: expected 26 values, got 5"},
      {good + "1,0,nan,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0\n", "samples.csv:15: eps0: 'nan' is not finite"},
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
  const nlohmann::json good = toJson(model);
  const ModelFile again = parseModelFile(good.dump(), "model.json");
  ASSERT_TRUE(again.plus.has_value());
  EXPECT_EQ(again.plus->gmm.means, model.plus->gmm.means);
  EXPECT_EQ(again.plus->tables.error_gain, model.plus->tables.error_gain);
  EXPECT_EQ(again.plus->tables.fade_zero_log_density, model.plus->tables.fade_zero_log_density);
  const std::vector<std::pair<std::function<void(nlohmann::json&)>, std::string>> cases = {
      {[](nlohmann::json& j) { j["ilvs_plus"]["error_gain"] = -0.5; }, "error_gain: must not be negative"},
      {[](nlohmann::json& j) { j["ilvs_plus"]["filters"]["slow_process_noise"][2] = 0; }, "must be positive"},
      {[](nlohmann::json& j) { j["ilvs_plus"]["fade"]["full_log_density"] = -1e9; }, "full_log_density must be above"},
      {[](nlohmann::json& j) { j["ilvs_plus"]["means"][0].erase(0); }, "expected 13 entries"},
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
