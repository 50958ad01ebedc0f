#include "model_selection.hpp"

#include <chrono>
#include <functional>
#include <cmath>
#include <cstdio>
#include <limits>
#include <ostream>
#include <set>

#include "compile.hpp"
#include "ilvs/gmr.hpp"

namespace ilvs::model_export {

DemoMetadata metadataOf(const GeometryTablesT<double>& g) {
  DemoMetadata m;
  m.lambda = g.lambda;
  m.depth_m = g.depth_m;
  m.camera = g.camera;
  for (int i = 0; i < kFeatureDim; ++i) m.desired_px(i) = g.desired_px[i];
  m.tag_size_m = g.tag_size_m;
  return m;
}

TrainedModel trainModel(const TrainingSet& set, int components, const TrainOptions& options) {
  TrainedModel trained;
  trained.model.scaling = fitScaling(set.joint, options.scale_floor_fraction);
  EmOptions em = options.em;
  em.components = components;
  trained.fit = fitGmm(standardize(set.joint, trained.model.scaling), em);
  trained.model.gmm = trained.fit.gmm;
  trained.model.metadata = metadataOf(set.geometry);
  trained.model.training = {
      {"components", components},
      {"samples", set.joint.rows()},
      {"demonstrations", std::set<int>(set.demo_of_row.begin(), set.demo_of_row.end()).size()},
      {"mean_log_likelihood", trained.fit.mean_log_likelihood},
      {"iterations", trained.fit.iterations},
      {"converged", trained.fit.converged},
      {"seed", options.em.seed},
      {"restarts", options.em.restarts},
      {"reg_covar", options.em.reg_covar},
      {"tolerance", options.em.tolerance},
      {"scale_floor_fraction", options.scale_floor_fraction},
  };
  return trained;
}

GmrPredictor::GmrPredictor(const ModelFile& model) : data_(toModelData(model)) {}

Eigen::Matrix<double, 6, 1> GmrPredictor::predict(const Eigen::Matrix<double, 6, 1>& epsilon) const {
  const GmrViewT<double> view{&data_.gmr_scaling, data_.gmr_components.data(), static_cast<int>(data_.gmr_components.size())};
  Eigen::Matrix<double, 6, 1> rho;
  if (evaluateGmr<double>(view, epsilon, rho) != GmrStatus::kOk) {
    rho.setConstant(std::numeric_limits<double>::quiet_NaN());  // the RMSE then says so
  }
  return rho;
}

double predictionRmse(const ModelFile& model, const TrainingSet& set) {
  const GmrPredictor predictor(model);
  double sum = 0;
  for (Eigen::Index r = 0; r < set.joint.rows(); ++r) {
    const Eigen::Matrix<double, 6, 1> epsilon = set.joint.row(r).head<6>().transpose();
    const Eigen::Matrix<double, 6, 1> rho = set.joint.row(r).tail<6>().transpose();
    sum += (predictor.predict(epsilon) - rho).squaredNorm();
  }
  return std::sqrt(sum / double(set.joint.rows()));
}

namespace detail {

void addGridRow(SelectionRow row, const std::string& prefix, const std::string& error_name,
                const std::function<void(SelectionRow&)>& fit, Selection& selection, std::ostream* log) {
  const auto start = std::chrono::steady_clock::now();
  try {
    fit(row);
    row.feasible = std::isfinite(row.lodo_rmse);
    if (!row.feasible) row.note = "prediction not finite";
  } catch (const TrainingError& e) {
    row.note = e.what();
  }
  const SelectionRow* best = nullptr;
  for (const SelectionRow& r : selection.rows) {
    if (r.components == selection.chosen) best = &r;
  }
  if (row.feasible && (best == nullptr || row.lodo_rmse < best->lodo_rmse)) selection.chosen = row.components;
  if (log) {
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    char line[200];
    if (row.feasible) {
      std::snprintf(line, sizeof line, "%sK = %2d: %s %.6g, BIC %.1f (%.1f s)\n", prefix.c_str(), row.components,
                    error_name.c_str(), row.lodo_rmse, row.bic, seconds);
    } else {
      std::snprintf(line, sizeof line, "%sK = %2d: failed: %s\n", prefix.c_str(), row.components, row.note.c_str());
    }
    *log << line << std::flush;
  }
  selection.rows.push_back(row);
}

}  // namespace detail

Selection selectComponents(const TrainingSet& set, int k_min, int k_max, const TrainOptions& options, std::ostream* log) {
  const std::set<int> demos(set.demo_of_row.begin(), set.demo_of_row.end());
  if (demos.size() < 2) throw TrainingError("selecting K by leave-one-demonstration-out needs at least 2 demonstrations");
  if (k_min < 1 || k_max < k_min) throw TrainingError("the K grid must satisfy 1 <= min <= max");
  Selection selection;
  for (int k = k_min; k <= k_max; ++k) {
    SelectionRow row;
    row.components = k;
    const long parameters = freeParameters(k, kJointDim);
    long smallest_fold = set.joint.rows();
    for (int d : demos) smallest_fold = std::min<long>(smallest_fold, selectDemos(set, d, false).joint.rows());
    if (smallest_fold < parameters) {
      row.note = std::to_string(parameters) + " parameters > " + std::to_string(smallest_fold) + " samples in a fold";
      selection.rows.push_back(row);
      if (log) *log << "K = " << k << ": skipped (" << row.note << ")\n";
      continue;
    }
    detail::addGridRow(
        row, "", "LODO RMSE",
        [&](SelectionRow& r) {
          double error_sum = 0;
          for (int d : demos) {
            const TrainedModel fold = trainModel(selectDemos(set, d, false), k, options);
            error_sum += predictionRmse(fold.model, selectDemos(set, d, true));
          }
          r.lodo_rmse = error_sum / double(demos.size());
          const TrainedModel full = trainModel(set, k, options);
          r.bic = bic(full.model.gmm, standardize(set.joint, full.model.scaling));
          r.mean_log_likelihood = full.fit.mean_log_likelihood;
        },
        selection, log);
  }
  if (selection.chosen == 0) throw TrainingError("no K in the grid could be fitted (see the table)");
  return selection;
}

std::string formatSelectionTable(const Selection& selection) {
  std::string out = "   K   LODO RMSE of rho      BIC          mean log-lik   \n";
  for (const SelectionRow& row : selection.rows) {
    char line[200];
    if (row.feasible) {
      std::snprintf(line, sizeof line, "  %2d   %-18.6g %-12.1f %-14.4f %s\n", row.components, row.lodo_rmse, row.bic,
                    row.mean_log_likelihood, row.components == selection.chosen ? "<- chosen" : "");
    } else {
      std::snprintf(line, sizeof line, "  %2d   -                  -            -              %s\n", row.components,
                    row.note.c_str());
    }
    out += line;
  }
  return out;
}

nlohmann::json toJson(const Selection& selection) {
  nlohmann::json rows = nlohmann::json::array();
  for (const SelectionRow& row : selection.rows) {
    nlohmann::json r = {{"components", row.components}, {"feasible", row.feasible}};
    if (row.feasible) {
      r["lodo_rmse"] = row.lodo_rmse;
      r["bic"] = row.bic;
      r["mean_log_likelihood"] = row.mean_log_likelihood;
    } else {
      r["note"] = row.note;
    }
    rows.push_back(r);
  }
  return {{"criterion", "leave-one-demonstration-out RMSE of rho"}, {"chosen", selection.chosen}, {"grid", rows}};
}

}  // namespace ilvs::model_export
