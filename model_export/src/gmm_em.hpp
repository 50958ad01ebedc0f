// Expectation–Maximization for full-covariance Gaussian mixtures (host-side, double precision).
//
// The caller passes data already standardized (or in whatever units it wants the mixture in);
// fitGmm() does not rescale it. The covariance floor is relative to the data scale:
// reg_covar × (mean per-dimension variance of the data) is added to every covariance diagonal,
// so the same option means the same thing on standardized and raw data.
//
// Error contract: bad input or a fit that cannot succeed throws TrainingError with a message
// that says what is wrong (NaN at row r, too few samples for the parameters, a collapsed
// component in every restart, ...). Deterministic for a given seed.
#pragma once

#include <cstdint>
#include <functional>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace ilvs::model_export {

class TrainingError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Samples as rows: N × D.
using SampleMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct Gmm {
  Eigen::VectorXd weights;                   // K, sum 1
  std::vector<Eigen::VectorXd> means;        // K × (D)
  std::vector<Eigen::MatrixXd> covariances;  // K × (D × D), full, symmetric positive definite
  int components() const { return static_cast<int>(weights.size()); }
  int dimension() const { return means.empty() ? 0 : static_cast<int>(means.front().size()); }
};

struct EmProgress {
  int restart = 0;           // 0-based
  int restarts = 0;
  int iteration = 0;         // 1-based within the restart
  double mean_log_likelihood = 0;
};

struct EmOptions {
  int components = 1;
  int restarts = 3;            // k-means++ initializations; the best final likelihood wins
  std::uint64_t seed = 0;
  int max_iterations = 100;
  double tolerance = 1e-3;     // stop when the mean log-likelihood changes by less than this
  double reg_covar = 1e-6;     // covariance floor, relative to the data scale (see above)
  int kmeans_iterations = 10;  // Lloyd iterations after k-means++ seeding
  std::function<void(const EmProgress&)> progress;  // called once per EM iteration, if set
};

struct EmResult {
  Gmm gmm;
  double mean_log_likelihood = 0;       // of the returned model on the training data
  int iterations = 0;                   // of the winning restart
  bool converged = false;               // tolerance reached before max_iterations
  int best_restart = 0;
  std::vector<double> log_likelihood_history;  // mean log-likelihood after each iteration (winning restart)
};

EmResult fitGmm(const SampleMatrix& data, const EmOptions& options);

// Mean over rows of log p(x) under the mixture (log-sum-exp, finite for any finite x).
double meanLogLikelihood(const Gmm& gmm, const SampleMatrix& data);

// Number of free parameters of a K-component full-covariance mixture in D dimensions.
long freeParameters(int components, int dimension);

// Bayesian information criterion: −2 N mean_ll + p log N.
double bic(const Gmm& gmm, const SampleMatrix& data);

}  // namespace ilvs::model_export
