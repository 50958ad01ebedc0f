#include "model_selection.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <exception>
#include <functional>
#include <map>
#include <optional>
#include <thread>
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

std::map<int, int> foldOfDemo(const std::vector<int>& demos, int folds) {
  std::map<int, int> fold_of_demo;
  for (std::size_t i = 0; i < demos.size(); ++i) fold_of_demo[demos[i]] = static_cast<int>(i) % folds;
  return fold_of_demo;
}

void forEachInParallel(std::size_t count, const std::function<void(std::size_t)>& fn) {
  std::vector<std::exception_ptr> errors(count);
  std::atomic<std::size_t> next{0};
  auto worker = [&] {
    for (std::size_t i = next++; i < count; i = next++) {
      try {
        fn(i);
      } catch (...) {
        errors[i] = std::current_exception();
      }
    }
  };
  const unsigned threads = std::max(1u, std::min<unsigned>(std::thread::hardware_concurrency(), static_cast<unsigned>(count)));
  std::vector<std::thread> pool;
  for (unsigned t = 1; t < threads; ++t) pool.emplace_back(worker);
  worker();
  for (std::thread& thread : pool) thread.join();
  for (const std::exception_ptr& error : errors) {
    if (error) std::rethrow_exception(error);
  }
}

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

Selection selectComponents(const TrainingSet& set, int k_min, int k_max, const TrainOptions& options, std::ostream* log,
                           int folds) {
  const std::set<int> demos(set.demo_of_row.begin(), set.demo_of_row.end());
  if (demos.size() < 2) throw TrainingError("selecting K by held-out demonstrations needs at least 2 demonstrations");
  if (k_min < 1 || k_max < k_min) throw TrainingError("the K grid must satisfy 1 <= min <= max");
  if (folds < 0) throw TrainingError("the number of folds must not be negative");
  const int fold_count = folds == 0 ? static_cast<int>(demos.size()) : std::min<int>(folds, static_cast<int>(demos.size()));
  if (fold_count < 2) throw TrainingError("selecting K by held-out demonstrations needs at least 2 folds");
  const bool lodo = fold_count == static_cast<int>(demos.size());
  const std::map<int, int> fold_of_demo =
      detail::foldOfDemo(std::vector<int>(demos.begin(), demos.end()), fold_count);
  std::vector<TrainingSet> held_out, kept;  // per fold
  for (int f = 0; f < fold_count; ++f) {
    held_out.push_back(selectFold(set, fold_of_demo, f, true));
    kept.push_back(selectFold(set, fold_of_demo, f, false));
  }
  Selection selection;
  for (int k = k_min; k <= k_max; ++k) {
    SelectionRow row;
    row.components = k;
    const long parameters = freeParameters(k, kJointDim);
    long smallest_fold = set.joint.rows();
    for (const TrainingSet& fold : kept) smallest_fold = std::min<long>(smallest_fold, fold.joint.rows());
    if (smallest_fold < parameters) {
      row.note = std::to_string(parameters) + " parameters > " + std::to_string(smallest_fold) + " samples in a fold";
      selection.rows.push_back(row);
      if (log) *log << "K = " << k << ": skipped (" << row.note << ")\n";
      continue;
    }
    detail::addGridRow(
        row, "", lodo ? "LODO RMSE" : std::to_string(fold_count) + "-fold RMSE",
        [&](SelectionRow& r) {
          // The folds' fits and the full one are independent: spread over the cores, summed in
          // fold order (the same figures as one after another).
          std::vector<double> fold_error(static_cast<std::size_t>(fold_count));
          std::optional<TrainedModel> full;
          detail::forEachInParallel(static_cast<std::size_t>(fold_count) + 1, [&](std::size_t f) {
            if (f == static_cast<std::size_t>(fold_count)) {
              full = trainModel(set, k, options);
              return;
            }
            const TrainedModel fold = trainModel(kept[f], k, options);
            fold_error[f] = predictionRmse(fold.model, held_out[f]);
          });
          double error_sum = 0;
          for (double e : fold_error) error_sum += e;
          r.lodo_rmse = error_sum / double(fold_count);
          r.bic = bic(full->model.gmm, standardize(set.joint, full->model.scaling));
          r.mean_log_likelihood = full->fit.mean_log_likelihood;
        },
        selection, log);
  }
  if (selection.chosen == 0) throw TrainingError("no K in the grid could be fitted (see the table)");
  return selection;
}

std::string formatSelectionTable(const Selection& selection) {
  std::string out = "   K   held-out RMSE of rho  BIC          mean log-lik   \n";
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
