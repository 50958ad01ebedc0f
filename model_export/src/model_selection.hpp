// Training one model, predicting with it through the firmware's GMR, and choosing K.
//
// K is chosen by leave-one-demonstration-out (LODO) prediction error of ρ̂: for each
// demonstration d, fit on the others and predict ρ on d; or, for many demonstrations, by the same
// error over a few folds of whole demonstrations. BIC is computed on the full fit and
// printed beside it, but not used: on a few thousand autocorrelated trajectory samples it keeps
// falling up to the top of the grid.
#pragma once

#include <functional>
#include <iosfwd>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "model_codegen.hpp"
#include "model_file.hpp"
#include "training_set.hpp"

namespace ilvs::model_export {

// Defaults chosen for trajectory data seen through a real detector (docs/model_export.md,
// "Regularization"): on the Simbody demonstrations, the covariance floor 1e-6 and the scale
// floor 0.05 gave GMR gains that turned AprilTag corner noise of ~0.2 px into commands that lost
// the tag within a second; 1e-2 and 0.2 tracked at ~0.15 px from every start tried.
inline EmOptions defaultTrainingEm() {
  EmOptions em;
  em.seed = 1;
  em.restarts = 3;
  em.reg_covar = 1e-2;
  em.tolerance = 1e-3;
  em.max_iterations = 200;
  return em;
}

struct TrainOptions {
  EmOptions em = defaultTrainingEm();  // components is set per fit
  double scale_floor_fraction = 0.2;   // see fitScaling()
};

struct TrainedModel {
  ModelFile model;
  EmResult fit;
};

DemoMetadata metadataOf(const GeometryTablesT<double>& geometry);

// Standardizes the set (fitScaling), fits the GMM with K components, fills the model file.
TrainedModel trainModel(const TrainingSet& set, int components, const TrainOptions& options);

// ρ̂(ε) through the firmware's GMR evaluator, in double, from the model file's tables.
class GmrPredictor {
 public:
  explicit GmrPredictor(const ModelFile& model);
  Eigen::Matrix<double, 6, 1> predict(const Eigen::Matrix<double, 6, 1>& epsilon) const;

 private:
  codegen::ModelData data_;
};

// RMS over rows of ‖ρ̂(ε) − ρ‖ [m/s and rad/s together].
double predictionRmse(const ModelFile& model, const TrainingSet& set);

struct SelectionRow {
  int components = 0;
  bool feasible = false;  // enough samples in every fold for the parameters
  std::string note;       // why not, when not feasible
  double lodo_rmse = 0;   // mean over held-out demonstrations
  double bic = 0;         // of the fit on all demonstrations
  double mean_log_likelihood = 0;
};

struct Selection {
  std::vector<SelectionRow> rows;
  int chosen = 0;  // K with the lowest LODO error
};

// Needs ≥ 2 demonstrations. `folds`: 0 leaves one demonstration out at a time; N > 0 holds out
// N folds of whole demonstrations in turn (the i-th in id order in fold i mod N; LODO if N is at
// least their number). Writes progress lines to `log` if given.
Selection selectComponents(const TrainingSet& set, int k_min, int k_max, const TrainOptions& options, std::ostream* log,
                           int folds = 0);

namespace detail {
// Folds of whole demonstrations, shared by both selections: the i-th of `demos` (ids in
// ascending order) goes to fold i mod `folds`.
std::map<int, int> foldOfDemo(const std::vector<int>& demos, int folds);

// fn(0), …, fn(count − 1) on up to one thread per core. The first exception, in index order, is
// rethrown once all are done: the error a serial loop would have stopped at.
void forEachInParallel(std::size_t count, const std::function<void(std::size_t)>& fn);

// One K of a grid search, shared by the paper's selection and ILVS+'s: `fit` fills the row's
// held-out error (lodo_rmse), BIC and mean log-likelihood, or throws TrainingError; the row is then
// feasible if that error is finite, K is chosen if its error is the lowest so far, a line
// "<prefix>K = k: <error_name> …" is logged, and the row is appended.
void addGridRow(SelectionRow row, const std::string& prefix, const std::string& error_name,
                const std::function<void(SelectionRow&)>& fit, Selection& selection, std::ostream* log);
}  // namespace detail
std::string formatSelectionTable(const Selection& selection);
nlohmann::json toJson(const Selection& selection);

}  // namespace ilvs::model_export
