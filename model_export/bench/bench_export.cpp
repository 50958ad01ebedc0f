// bench-export: fitGmm() against scikit-learn's GaussianMixture on the same data, in one run.
//
// gmm_reference.py (run with Debian's Python) makes 5000 × 12 standardized trajectory-like data,
// writes it to a temporary CSV, and times sklearn's fit() for each n_init inside Python; this
// program reads the CSV and times fitGmm() in-process with the same K, seed, tol, reg_covar,
// max_iter and n_init. Prints times, speed ratio and both final mean log-likelihoods.
// The environment (OPENBLAS_*, thread counts) is left as it is; the BLAS numpy uses is printed.
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "csv_matrix.hpp"
#include "gmm_em.hpp"

namespace {

std::string shellQuote(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

// Runs the command and returns its standard output; throws if it fails.
std::string runCapture(const std::string& command) {
  FILE* pipe = popen(command.c_str(), "r");
  if (pipe == nullptr) throw std::runtime_error("cannot run: " + command);
  std::string out;
  char buffer[4096];
  for (std::size_t n; (n = std::fread(buffer, 1, sizeof buffer, pipe)) > 0;) out.append(buffer, n);
  const int status = pclose(pipe);
  if (status != 0) throw std::runtime_error("failed (status " + std::to_string(status) + "): " + command);
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace ilvs::model_export;
  CLI::App app{"Train fitGmm() and scikit-learn's GaussianMixture on the same data and compare"};
  std::string python = ILVS_DEBIAN_PYTHON;
  std::string script = ILVS_GMM_REFERENCE_PY;
  int samples = 5000, dim = 12, components = 11, max_iter = 100, data_seed = 2024;
  std::uint64_t seed = 0;
  double tol = 1e-3, reg_covar = 1e-6;
  std::vector<int> n_inits{1, 3};
  app.add_option("--python", python, "Python with numpy and scikit-learn");
  app.add_option("--script", script, "gmm_reference.py");
  app.add_option("--samples", samples);
  app.add_option("--dim", dim);
  app.add_option("-k,--components", components);
  app.add_option("--seed", seed, "random_state / fitGmm seed");
  app.add_option("--data-seed", data_seed);
  app.add_option("--tol", tol);
  app.add_option("--reg-covar", reg_covar, "relative to the mean data variance (1 on standardized data)");
  app.add_option("--max-iter", max_iter);
  app.add_option("--n-init", n_inits, "restarts, the same for both")->expected(1, -1);
  CLI11_PARSE(app, argc, argv);

  const std::filesystem::path csv =
      std::filesystem::temp_directory_path() / ("ilvs-bench-export-" + std::to_string(getpid()) + ".csv");
  try {
    std::string command = shellQuote(python) + " " + shellQuote(script) + " bench --csv " + shellQuote(csv.string()) +
                          " --samples " + std::to_string(samples) + " --dim " + std::to_string(dim) +
                          " --components " + std::to_string(components) + " --seed " + std::to_string(seed) +
                          " --data-seed " + std::to_string(data_seed) + " --tol " + std::to_string(tol) +
                          " --reg-covar " + std::to_string(reg_covar) + " --max-iter " + std::to_string(max_iter) +
                          " --n-init";
    for (int n : n_inits) command += " " + std::to_string(n);

    std::printf("bench-export: fitGmm vs scikit-learn GaussianMixture(covariance_type='full')\n");
    std::printf("data: %d x %d trajectory-like, standardized (data seed %d); K = %d, tol = %g, reg_covar = %g, "
                "max_iter = %d, seed = %llu\n",
                samples, dim, data_seed, components, tol, reg_covar, max_iter,
                static_cast<unsigned long long>(seed));
    std::fflush(stdout);

    const std::string reference_out = runCapture(command);
    std::vector<nlohmann::json> lines;
    for (std::size_t begin = 0, end; begin < reference_out.size(); begin = end + 1) {
      end = reference_out.find('\n', begin);
      if (end == std::string::npos) end = reference_out.size();
      if (end > begin) lines.push_back(nlohmann::json::parse(reference_out.substr(begin, end - begin)));
    }
    if (lines.empty()) throw std::runtime_error("no output from " + script);
    const nlohmann::json& env = lines.front();
    const char* coretype = std::getenv("OPENBLAS_CORETYPE");
    const char* l2 = std::getenv("OPENBLAS_L2_SIZE");
    std::printf("sklearn %s, numpy %s; numpy BLAS: %s\n", env.value("sklearn", "?").c_str(),
                env.value("numpy", "?").c_str(), env.value("blas", "?").c_str());
    std::printf("environment left as is: OPENBLAS_CORETYPE=%s OPENBLAS_L2_SIZE=%s (can slow numpy's BLAS)\n",
                coretype ? coretype : "(unset)", l2 ? l2 : "(unset)");
    std::printf("ours: single thread, timed in-process around fitGmm(); sklearn: timed around fit() in Python\n\n");

    const SampleMatrix data = readCsvMatrix(csv.string());
    std::filesystem::remove(csv);

    std::printf("%-7s %10s %12s %8s %14s %14s %11s %9s\n", "n_init", "ours [s]", "sklearn [s]", "ratio",
                "ours mean_ll", "sklearn mean_ll", "difference", "iters");
    for (std::size_t i = 1; i < lines.size(); ++i) {
      const nlohmann::json& ref = lines[i];
      EmOptions options;
      options.components = components;
      options.restarts = ref.at("n_init").get<int>();
      options.seed = seed;
      options.tolerance = tol;
      options.reg_covar = reg_covar;
      options.max_iterations = max_iter;
      const auto start = std::chrono::steady_clock::now();
      const EmResult ours = fitGmm(data, options);
      const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      const double ref_seconds = ref.at("seconds").get<double>();
      const double ref_ll = ref.at("mean_log_likelihood").get<double>();
      std::printf("%-7d %10.4f %12.4f %7.1fx %14.6f %15.6f %+11.6f %4d/%-4d\n", options.restarts, seconds,
                  ref_seconds, ref_seconds / seconds, ours.mean_log_likelihood, ref_ll,
                  ours.mean_log_likelihood - ref_ll, ours.iterations, ref.at("iterations").get<int>());
    }
    std::printf("\nratio = sklearn seconds / our seconds; difference = ours - sklearn (higher is better);\n"
                "iters = EM iterations of the winning restart, ours/sklearn\n");
    return 0;
  } catch (const std::exception& e) {
    std::error_code ignored;
    std::filesystem::remove(csv, ignored);
    std::fprintf(stderr, "bench-export: %s\n", e.what());
    return 1;
  }
}
