// ilvs-gmm-fit: fits a Gaussian mixture to a CSV matrix with fitGmm() and prints one JSON line
//   {"mean_log_likelihood": ..., "seconds": ..., "iterations": ..., ...}
// for comparisons against other implementations (tests/model_export/compare_sklearn.py).
// "seconds" is wall time around fitGmm() only, not the CSV parsing.
#include <chrono>
#include <cstdio>
#include <exception>
#include <string>

#include <CLI/CLI.hpp>

#include "csv_matrix.hpp"
#include "gmm_em.hpp"

int main(int argc, char** argv) {
  using namespace ilvs::model_export;
  CLI::App app{"Fit a full-covariance Gaussian mixture to a CSV matrix (rows = samples)"};
  std::string csv;
  EmOptions options;
  app.add_option("csv", csv, "comma-separated samples, one per line, no header")->required();
  app.add_option("-k,--components", options.components, "number of components")->required();
  app.add_option("--seed", options.seed, "seed of the k-means++ initializations");
  app.add_option("--restarts", options.restarts, "initializations (n_init); the best final likelihood wins");
  app.add_option("--tol", options.tolerance, "stop when the mean log-likelihood changes by less");
  app.add_option("--reg-covar", options.reg_covar, "covariance floor relative to the mean data variance");
  app.add_option("--max-iter", options.max_iterations, "EM iterations per restart at most");
  app.add_option("--kmeans-iter", options.kmeans_iterations, "Lloyd iterations after k-means++ seeding");
  CLI11_PARSE(app, argc, argv);

  try {
    const SampleMatrix data = readCsvMatrix(csv);
    const auto start = std::chrono::steady_clock::now();
    const EmResult result = fitGmm(data, options);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    std::printf(
        "{\"mean_log_likelihood\": %.17g, \"seconds\": %.6f, \"iterations\": %d, \"converged\": %s, "
        "\"best_restart\": %d, \"samples\": %ld, \"dimension\": %ld}\n",
        result.mean_log_likelihood, seconds, result.iterations, result.converged ? "true" : "false",
        result.best_restart, static_cast<long>(data.rows()), static_cast<long>(data.cols()));
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "ilvs-gmm-fit: %s\n", e.what());
    return 1;
  }
}
