// model_export: demonstration and model files (and every way they can be malformed), the
// training set of paper eq. 7, standardization, the generated tables against the JSON, model
// selection, and the whole chain closing the loop.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <sstream>
#include <random>

#include <Eigen/Cholesky>

#include "compile.hpp"
#include "demonstrations.hpp"
#include "ilvs/interaction.hpp"
#include "model/default_model.hpp"
#include "model_file.hpp"
#include "kinematic_loop.hpp"
#include "model_selection.hpp"
#include "oracle_demos.hpp"
#include "training_set.hpp"

namespace ilvs::model_export {
namespace {

using ::testing::HasSubstr;

// A small valid file: two demonstrations of two samples each.
std::string validDemoText() {
  return "# ilvs-demonstrations 1\n"
         "# source: unit test\n"
         "# lambda: 2\n"
         "# depth_m: 0.09116\n"
         "# camera_px: 1396.8 1396.8 960 540 1920 1080\n"
         "# desired_px: 730 770 1190 770 1190 310 730 310\n"
         "time_s,demo,e0_px,e1_px,e2_px,e3_px,e4_px,e5_px,e6_px,e7_px,vx_mps,vy_mps,vz_mps,wx_radps,wy_radps,wz_radps\n"
         "0,0,1,2,3,4,5,6,7,8,0.1,0,0,0,0,0\n"
         "0.1,0,1,2,3,4,5,6,7,8,0.1,0,0,0,0,0.01\n"
         "0,1,-1,2,3,4,5,6,7,8,0.1,0,0,0,0,0\n"
         "0.1,1,-1,2,3,4,5,6,7,8,0.1,0,0,0.02,0,0\n";
}

std::string replaceLine(const std::string& text, int line, const std::string& with) {
  std::istringstream in(text);
  std::string out, l;
  for (int n = 1; std::getline(in, l); ++n) out += (n == line ? with : l) + "\n";
  return out;
}

TEST(Demonstrations, ParseAndFormatRoundTrip) {
  const Demonstrations demos = parseDemonstrations(validDemoText(), "demos.csv");
  ASSERT_EQ(demos.samples.size(), 4u);
  EXPECT_EQ(demos.demoIds(), (std::vector<int>{0, 1}));
  EXPECT_DOUBLE_EQ(demos.metadata.lambda, 2);
  EXPECT_EQ(demos.metadata.camera.width_px, 1920);
  EXPECT_DOUBLE_EQ(demos.samples[1].v(5), 0.01);
  const Demonstrations again = parseDemonstrations(formatDemonstrations(demos), "again.csv");
  ASSERT_EQ(again.samples.size(), demos.samples.size());
  for (std::size_t i = 0; i < demos.samples.size(); ++i) {
    EXPECT_EQ(again.samples[i].e_px, demos.samples[i].e_px);
    EXPECT_EQ(again.samples[i].v, demos.samples[i].v);
  }
  EXPECT_EQ(again.metadata.source, "unit test");
}

TEST(Demonstrations, EveryMalformedFileIsRejectedNamingTheLine) {
  const std::string good = validDemoText();
  struct Case {
    std::string text;
    std::string where;  // "file:line:"
    std::string says;
  };
  const std::vector<Case> cases = {
      {"", "demos.csv", "empty file"},
      {replaceLine(good, 1, "# something else"), "demos.csv:1:", "not an ilvs demonstration file"},
      {replaceLine(good, 3, "# lambda: -2"), "demos.csv:3:", "lambda must be positive"},
      {replaceLine(good, 3, "# lambda: two"), "demos.csv:3:", "not a number"},
      {replaceLine(good, 3, "# lambda: nan"), "demos.csv:3:", "not finite"},
      {replaceLine(good, 3, "# lamda: 2"), "demos.csv:3:", "unknown metadata 'lamda'"},
      {replaceLine(good, 2, "# depth_m: 0.1"), "demos.csv:4:", "given twice"},
      {replaceLine(good, 4, "# note 0.09116"), "demos.csv:4:", "'# key: value'"},
      {replaceLine(good, 5, "# camera_px: 1396.8 1396.8 960 540 1920.5 1080"), "demos.csv:5:", "whole numbers"},
      {replaceLine(good, 6, "# desired_px: 730 770 1190"), "demos.csv:6:", "expected 8 values, got 3"},
      {replaceLine(good, 4, "# tag_size_m: 0.03"), "demos.csv:7:", "'depth_m' is missing"},
      {replaceLine(good, 7, "time,demo"), "demos.csv:7:", "the column header must be"},
      {replaceLine(good, 8, "0,0,1,2,3,4,5,6,7,8,0.1,0,0,0,0"), "demos.csv:8:", "expected 16 values, got 15"},
      {replaceLine(good, 8, "0,0,1,2,3,4,5,6,7,8,0.1,0,0,0,0,0,9"), "demos.csv:8:", "expected 16 values, got 17"},
      {replaceLine(good, 9, "0.1,0,1,2,3,4,5,6,7,x,0.1,0,0,0,0,0"), "demos.csv:9:", "e7_px: 'x' is not a number"},
      {replaceLine(good, 9, "0.1,0,1,2,3,4,5,6,7,inf,0.1,0,0,0,0,0"), "demos.csv:9:", "not finite"},
      {replaceLine(good, 10, "0,-1,1,2,3,4,5,6,7,8,0.1,0,0,0,0,0"), "demos.csv:10:", "demo must be a whole number"},
      {replaceLine(good, 10, "0,1.5,1,2,3,4,5,6,7,8,0.1,0,0,0,0,0"), "demos.csv:10:", "demo must be a whole number"},
      {replaceLine(good, 9, "-1,0,1,2,3,4,5,6,7,8,0.1,0,0,0,0,0"), "demos.csv:9:", "time goes backwards"},
      {good + "# lambda: 3\n", "demos.csv:12:", "metadata after the column header"},
      {good.substr(0, good.find("time_s")), "demos.csv:6:", "no column header"},
      {good.substr(0, good.find("0,0,1")), "demos.csv:7:", "no samples"},
  };
  for (const Case& c : cases) {
    try {
      parseDemonstrations(c.text, "demos.csv");
      ADD_FAILURE() << "accepted: expected '" << c.says << "'";
    } catch (const FormatError& e) {
      EXPECT_THAT(e.what(), HasSubstr(c.where)) << e.what();
      EXPECT_THAT(e.what(), HasSubstr(c.says)) << e.what();
    }
  }
  EXPECT_THROW(readDemonstrations("/nonexistent/demos.csv"), FormatError);
}

TEST(TrainingSet, IsPaperEquation7WithTheFirmwaresConstantPseudoInverse) {
  const Demonstrations demos = parseDemonstrations(validDemoText(), "demos.csv");
  const TrainingSet set = buildTrainingSet(demos);
  ASSERT_EQ(set.joint.rows(), 4);
  // L̂⁺ is the left inverse of L(s*, Z*): an error produced by a twist maps back to that twist.
  const auto& m = demos.metadata;
  const InteractionMatrixT<double> l = interactionMatrixPx<double>(m.desired_px, m.depth_m, m.camera);
  const Eigen::Map<const Eigen::Matrix<double, 6, 8, Eigen::RowMajor>> lplus(&set.geometry.lplus[0][0]);
  Eigen::Matrix<double, 6, 1> twist;
  twist << 0.01, -0.02, 0.005, 0.03, -0.01, 0.02;
  EXPECT_LT((lplus * (l * twist) - twist).norm(), 1e-12);
  for (Eigen::Index r = 0; r < set.joint.rows(); ++r) {
    const auto& s = demos.samples[static_cast<std::size_t>(r)];
    const Eigen::Matrix<double, 6, 1> epsilon = lplus * s.e_px;
    EXPECT_LT((set.joint.row(r).head<6>().transpose() - epsilon).norm(), 1e-15);                     // ε = L̂⁺ e
    EXPECT_LT((set.joint.row(r).tail<6>().transpose() - (s.v + m.lambda * epsilon)).norm(), 1e-15);  // ρ = v + λ L̂⁺ e
  }
  EXPECT_EQ(set.demo_of_row, (std::vector<int>{0, 0, 1, 1}));
  EXPECT_EQ(selectDemos(set, 1, true).joint.rows(), 2);
  EXPECT_EQ(selectDemos(set, 1, false).demo_of_row, (std::vector<int>{0, 0}));
}

TEST(TrainingSet, ScalingFloorsNearConstantDimensionsPerGroup) {
  SampleMatrix joint(200, kJointDim);
  std::mt19937 rng(3);
  std::normal_distribution<double> normal;
  for (Eigen::Index r = 0; r < joint.rows(); ++r) {
    for (int c = 0; c < kJointDim; ++c) joint(r, c) = (c == 4 ? 1e-12 : (c < 6 ? 0.01 : 0.5)) * normal(rng) + c;
  }
  const Scaling scaling = fitScaling(joint, 0.05);
  EXPECT_NEAR(scaling.scale(4), 0.05 * scaling.scale.head<6>().maxCoeff(), 1e-15) << "floored";
  EXPECT_NEAR(scaling.scale(0), 0.01, 0.002) << "not floored";
  EXPECT_NEAR(scaling.scale(7), 0.5, 0.1);
  const SampleMatrix standardized = standardize(joint, scaling);
  EXPECT_LT(standardized.colwise().mean().cwiseAbs().maxCoeff(), 1e-9);
  SampleMatrix constant = SampleMatrix::Ones(10, kJointDim);
  EXPECT_THROW(fitScaling(constant, 0.05), TrainingError);
}

// --- Model file ------------------------------------------------------------------------------

std::string defaultModelText() {
  std::ifstream in(ILVS_DEFAULT_MODEL_JSON);
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

TEST(ModelFile, RoundTripKeepsEveryValue) {
  const ModelFile model = parseModelFile(defaultModelText(), "default_model.json");
  ASSERT_GE(model.gmm.components(), 1);
  const ModelFile again = parseModelFile(toJson(model).dump(), "again.json");
  EXPECT_EQ(again.gmm.weights, model.gmm.weights);
  for (int k = 0; k < model.gmm.components(); ++k) {
    EXPECT_EQ(again.gmm.means[std::size_t(k)], model.gmm.means[std::size_t(k)]);
    EXPECT_EQ(again.gmm.covariances[std::size_t(k)], model.gmm.covariances[std::size_t(k)]);
  }
  EXPECT_EQ(again.scaling.scale, model.scaling.scale);
  EXPECT_EQ(again.metadata.desired_px, model.metadata.desired_px);
  EXPECT_EQ(again.training, model.training);
}

TEST(ModelFile, EveryMalformedModelIsRejectedNamingTheField) {
  const nlohmann::json good = nlohmann::json::parse(defaultModelText());
  struct Case {
    std::function<void(nlohmann::json&)> corrupt;
    std::string says;
  };
  const std::vector<Case> cases = {
      {[](nlohmann::json& j) { j["format"] = "other"; }, "format: expected \"ilvs-gmm\""},
      {[](nlohmann::json& j) { j["format_version"] = 7; }, "format_version: this tool reads version 1"},
      {[](nlohmann::json& j) { j["covariance_type"] = "diag"; }, "covariance_type: only \"full\""},
      {[](nlohmann::json& j) { j.erase("weights"); }, "weights: missing"},
      {[](nlohmann::json& j) { j["weights"] = nlohmann::json::array(); }, "weights: at least one component"},
      {[](nlohmann::json& j) { j["weights"][0] = -0.1; }, "weights[0]: weights must be positive"},
      {[](nlohmann::json& j) { j["weights"][0] = j["weights"][0].get<double>() + 0.5; }, "weights: weights must sum to 1"},
      {[](nlohmann::json& j) { j["means"].erase(0); }, "means: expected"},
      {[](nlohmann::json& j) { j["means"][0].erase(3); }, "means[0]: expected 12 entries, got 11"},
      {[](nlohmann::json& j) { j["means"][1][2] = "x"; }, "means[1][2]: expected a number"},
      {[](nlohmann::json& j) { j["covariances"][1][0][1] = 5.0; }, "covariances[1]: not symmetric"},
      {[](nlohmann::json& j) { j["covariances"][0][3][3] = -1.0; }, "covariances[0]: not positive definite"},
      {[](nlohmann::json& j) { j["scaling"]["scale"][2] = 0; }, "scaling.scale[2]: scales must be positive"},
      {[](nlohmann::json& j) { j["metadata"].erase("lambda"); }, "metadata.lambda: missing"},
      {[](nlohmann::json& j) { j["metadata"]["depth_m"] = 0; }, "metadata.depth_m: must be positive"},
      {[](nlohmann::json& j) { j["metadata"]["camera_px"][4] = 1920.5; }, "metadata.camera_px: width and height"},
      {[](nlohmann::json& j) { j["metadata"]["desired_px"] = {1, 2, 3}; }, "metadata.desired_px: expected 8 entries"},
      {[](nlohmann::json& j) { j["model_version"] = -1; }, "model_version: must fit in 32 bits"},
      {[](nlohmann::json& j) {
         for (int k = 0; k < 40; ++k) j["weights"].push_back(0.0);
       },
       "the firmware holds at most 32"},
  };
  for (const Case& c : cases) {
    nlohmann::json j = good;
    c.corrupt(j);
    try {
      parseModelFile(j.dump(), "model.json");
      ADD_FAILURE() << "accepted: expected '" << c.says << "'";
    } catch (const FormatError& e) {
      EXPECT_THAT(e.what(), HasSubstr("model.json: "));
      EXPECT_THAT(e.what(), HasSubstr(c.says)) << e.what();
    }
  }
  EXPECT_THROW(parseModelFile("{not json", "model.json"), FormatError);
  EXPECT_THROW(parseModelFile("", "model.json"), FormatError);
}

// --- Generated tables ------------------------------------------------------------------------

TEST(Compile, FloatTablesCompiledIntoTheFirmwareMatchDoubleGmrFromTheJson) {
  const ModelFile model = readModelFile(ILVS_DEFAULT_MODEL_JSON);
  const GmrPredictor reference(model);  // double, from the JSON
  const ModelView compiled = defaultModel();  // the float tables of the generated header
  ASSERT_EQ(validateModel(compiled), ModelCheck::kOk);
  ASSERT_EQ(compiled.gmr.count, model.gmm.components());
  std::mt19937 rng(17);
  std::normal_distribution<double> normal;
  int checked = 0;
  double worst = 0;
  for (int k = 0; k < model.gmm.components(); ++k) {
    // Inputs drawn from each component's ε marginal, mapped back to raw units.
    const Eigen::LLT<Eigen::MatrixXd> llt(model.gmm.covariances[std::size_t(k)].topLeftCorner(6, 6));
    for (int trial = 0; trial < 200; ++trial) {
      Eigen::VectorXd z(6);
      for (int i = 0; i < 6; ++i) z(i) = normal(rng);
      const Eigen::VectorXd x_std = model.gmm.means[std::size_t(k)].head(6) + Eigen::MatrixXd(llt.matrixL()) * z;
      Eigen::Matrix<double, 6, 1> epsilon;
      for (int i = 0; i < 6; ++i) epsilon(i) = model.scaling.shift(i) + model.scaling.scale(i) * x_std(i);
      // The firmware's input is float: compare both at that same input, so only the tables differ.
      epsilon = epsilon.cast<Scalar>().cast<double>();
      const Eigen::Matrix<double, 6, 1> expected = reference.predict(epsilon);
      Twist got;
      ASSERT_EQ(evaluateGmr(compiled.gmr, Twist(epsilon.cast<Scalar>()), got), GmrStatus::kOk);
      // Relative to the size of ρ: |ρ̂| itself, or the spread of ρ in the data where ρ̂ nears 0.
      const double size = std::max(expected.cwiseAbs().maxCoeff(), model.scaling.scale.tail(6).maxCoeff());
      const double relative = (got.cast<double>() - expected).cwiseAbs().maxCoeff() / size;
      worst = std::max(worst, relative);
      EXPECT_LT(relative, 1e-5) << "component " << k << " trial " << trial;
      ++checked;
    }
  }
  EXPECT_GT(checked, 0);
  std::printf("float tables vs double GMR from the JSON: worst relative difference %.2e over %d inputs\n", worst, checked);
}

TEST(Compile, HeaderCarriesTheFirmwaresCrcAndLayoutChecks) {
  const ModelFile model = readModelFile(ILVS_DEFAULT_MODEL_JSON);
  const std::string header = compileHeader(model, "unit_test", "default_model.json");
  char crc[16];
  std::snprintf(crc, sizeof crc, "0x%08Xu", defaultModel().crc32);
  EXPECT_THAT(header, HasSubstr(std::string("kCrc32 = ") + crc));
  EXPECT_THAT(header, HasSubstr("namespace ilvs::generated::unit_test"));
  EXPECT_THAT(header, HasSubstr("static_assert(ilvs::kModelFormatVersion == 2"));
  EXPECT_THAT(header, HasSubstr("ilvs::kGmrDim == 6"));
}

// --- Selection and the whole chain -----------------------------------------------------------

const TrainingSet& oracleTrainingSet() {
  static const TrainingSet set = [] {
    sim::OracleDemoConfig config;
    config.duration_s = 10;
    return buildTrainingSet(sim::recordOracleDemos(defaultModel(), config));
  }();
  return set;
}

TEST(Selection, GridSkipsInfeasibleKAndChoosesByLodoError) {
  TrainOptions options;
  options.em.restarts = 1;
  std::ostringstream log;
  const Selection selection = selectComponents(oracleTrainingSet(), 1, 4, options, &log);
  ASSERT_EQ(selection.rows.size(), 4u);
  double best = 1e300;
  for (const SelectionRow& row : selection.rows) {
    ASSERT_TRUE(row.feasible) << row.components << ": " << row.note;
    EXPECT_GT(row.lodo_rmse, 0);
    EXPECT_TRUE(std::isfinite(row.bic));
    best = std::min(best, row.lodo_rmse);
  }
  EXPECT_EQ(selection.rows[std::size_t(selection.chosen - 1)].lodo_rmse, best);
  EXPECT_THAT(formatSelectionTable(selection), HasSubstr("<- chosen"));
  EXPECT_THAT(log.str(), HasSubstr("K =  4"));
}

// Folds of whole demonstrations: as many folds as demonstrations is leave-one-out exactly; fewer
// hold out several at a time (another error, the same kind of table). Run in parallel, the
// figures are those of one fit after another: the same for the same data.
TEST(Selection, FoldsOfWholeDemonstrationsAndAsManyAsThereAreIsLodo) {
  TrainOptions options;
  options.em.restarts = 1;
  const Selection lodo = selectComponents(oracleTrainingSet(), 1, 3, options, nullptr);
  const Selection three = selectComponents(oracleTrainingSet(), 1, 3, options, nullptr, 3);
  const Selection many = selectComponents(oracleTrainingSet(), 1, 3, options, nullptr, 50);
  std::ostringstream log;
  const Selection two = selectComponents(oracleTrainingSet(), 1, 3, options, &log, 2);
  ASSERT_EQ(lodo.rows.size(), 3u);
  ASSERT_EQ(two.rows.size(), 3u);
  for (std::size_t k = 0; k < 3; ++k) {
    EXPECT_EQ(three.rows[k].lodo_rmse, lodo.rows[k].lodo_rmse) << "K = " << k + 1;
    EXPECT_EQ(many.rows[k].lodo_rmse, lodo.rows[k].lodo_rmse) << "K = " << k + 1;
    EXPECT_EQ(two.rows[k].bic, lodo.rows[k].bic) << "the full fit does not depend on the folds";
    ASSERT_TRUE(two.rows[k].feasible);
    EXPECT_NE(two.rows[k].lodo_rmse, lodo.rows[k].lodo_rmse) << "2 folds hold out demonstrations 0 and 2 together";
  }
  EXPECT_THAT(log.str(), HasSubstr("2-fold RMSE"));
  EXPECT_THROW(selectComponents(oracleTrainingSet(), 1, 2, options, nullptr, -1), TrainingError);
  EXPECT_THROW(selectComponents(oracleTrainingSet(), 1, 2, options, nullptr, 1), TrainingError);
}

TEST(Selection, NeedsTwoDemonstrationsAndAFeasibleGrid) {
  TrainOptions options;
  options.em.restarts = 1;
  EXPECT_THROW(selectComponents(selectDemos(oracleTrainingSet(), 0, true), 1, 2, options, nullptr), TrainingError);
  EXPECT_THROW(selectComponents(oracleTrainingSet(), 3, 2, options, nullptr), TrainingError);
  try {
    selectComponents(oracleTrainingSet(), 30, 30, options, nullptr);
    ADD_FAILURE() << "K = 30 has more parameters than samples";
  } catch (const TrainingError& e) {
    EXPECT_THAT(e.what(), HasSubstr("no K in the grid"));
  }
}

// Demonstrations → training set → EM → tables → the firmware controller closing the loop on the
// moving target, from a start near (not at) the demonstrations.
TEST(WholeChain, LearnedCompensationTracksTheBeltWherePlainIbvsCannot) {
  TrainOptions options;
  const TrainedModel trained = trainModel(oracleTrainingSet(), 4, options);
  const codegen::ModelData data = toModelData(trained.model);
  const auto gmr = codegen::roundToFloat<Scalar>(data.gmr_scaling, data.gmr_components);
  GeometryTables geometry{};
  const GeometryTables& g = *defaultModel().geometry;
  geometry = g;  // the demonstrations were recorded with the default geometry
  ModelView model = defaultModel();
  model.geometry = &geometry;
  model.gmr = gmr.view();
  model.crc32 = modelCrc(model);

  auto run = [&](CompensationMode mode) {
    sim::KinematicCameraConfig plant_config;
    plant_config.camera = {g.camera.fx_px, g.camera.fy_px, g.camera.cx_px, g.camera.cy_px, g.camera.width_px,
                           g.camera.height_px};
    plant_config.tag_size_m = g.tag_size_m;
    sim::KinematicCameraSim plant(plant_config);
    plant.reset(sim::Vec3(0.006, -0.003, g.depth_m + 0.015), sim::KinematicCameraSim::lookingDown());
    ControllerConfig config;
    config.mode = mode;
    config.start_enabled = true;
    Controller controller;
    EXPECT_EQ(controller.init(model, config), ModelCheck::kOk);
    sim::LoopConfig loop;
    loop.duration_s = 8;
    return sim::steadyStateErrorPx(sim::runLoop(plant, geometry, loop, sim::controllerPolicy(controller)), 6.0);
  };
  const double ilvs = run(CompensationMode::kGmr);
  const double ibvs = run(CompensationMode::kNone);
  std::printf("steady-state error over 6-8 s: ILVS (K = 4) %.3f px, plain IBVS %.1f px (-1: tag lost)\n", ilvs, ibvs);
  EXPECT_GE(ilvs, 0) << "ILVS lost the tag";
  EXPECT_LT(ilvs, 1.0);
  EXPECT_TRUE(ibvs < 0 || ibvs > 100 * ilvs);
}

}  // namespace
}  // namespace ilvs::model_export
