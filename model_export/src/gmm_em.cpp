// EM for full-covariance Gaussian mixtures: k-means++ / Lloyd initialization, log-domain E-step,
// M-step with a relative covariance floor, best of several restarts. See gmm_em.hpp.
#include "gmm_em.hpp"

#include <Eigen/Cholesky>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <optional>
#include <random>
#include <sstream>
#include <utility>

namespace ilvs::model_export {
namespace {

constexpr double kLog2Pi = 1.8378770664093454836;
// Below this effective number of samples a component's covariance is only the floor: the fit
// is degenerate rather than a model of the data.
constexpr double kMinComponentSamples = 2.0;

// Column-major copy of the samples: column operations (one dimension over a block of samples)
// are contiguous and vectorize.
using ColMatrix = Eigen::MatrixXd;

// SplitMix64 finalizer: turns (seed, restart) into well-separated mt19937_64 seeds.
std::uint64_t mixSeed(std::uint64_t seed, std::uint64_t stream) {
  std::uint64_t z = seed + 0x9E3779B97F4A7C15ull * (stream + 1);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

// Own uniform draws (not std::uniform_*_distribution) so a seed gives the same numbers with any
// standard library.
double uniform01(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }

Eigen::Index uniformIndex(std::mt19937_64& rng, Eigen::Index n) {
  return std::min<Eigen::Index>(static_cast<Eigen::Index>(uniform01(rng) * static_cast<double>(n)), n - 1);
}

// Index drawn with probability ∝ weight_n, given cumulative[n] = Σ_{m≤n} weight_m.
Eigen::Index sampleCumulative(std::mt19937_64& rng, const Eigen::VectorXd& cumulative) {
  const Eigen::Index n = cumulative.size();
  const double total = cumulative[n - 1];
  if (!(total > 0)) return uniformIndex(rng, n);  // every sample already sits on a centre
  const double target = uniform01(rng) * total;
  const double* begin = cumulative.data();
  const Eigen::Index index = std::upper_bound(begin, begin + n, target) - begin;
  return std::min(index, n - 1);
}

struct Collapse {
  int component = 0;
  int iteration = 0;  // 0 = the initial M-step from the k-means labels
  std::string reason;
};

// Mixture parameters while fitting, with each covariance's Cholesky factor and the constant part
// of each component's log density.
struct Parameters {
  Eigen::VectorXd weights;                   // K
  Eigen::MatrixXd means;                     // K × D, one row per component
  std::vector<Eigen::MatrixXd> covariances;  // K × (D × D)
  std::vector<Eigen::MatrixXd> cholesky;     // L_k, lower, Σ_k = L_k L_kᵀ
  Eigen::MatrixXd inverse_diagonal;          // D × K: 1 / L_k,jj
  Eigen::VectorXd log_norm;                  // log w_k − ½ (D log 2π + log|Σ_k|)

  void resize(int k, int d) {
    weights.resize(k);
    means.resize(k, d);
    covariances.assign(k, Eigen::MatrixXd(d, d));
    cholesky.assign(k, Eigen::MatrixXd(d, d));
    inverse_diagonal.resize(d, k);
    log_norm.resize(k);
  }
};

// Factorizes Σ_k and fills its Cholesky data and log_norm[k]; false if Σ_k is not positive definite.
bool factorize(Parameters& p, int k) {
  const Eigen::LLT<Eigen::MatrixXd> llt(p.covariances[k]);
  if (llt.info() != Eigen::Success) return false;
  p.cholesky[k] = llt.matrixL();
  const auto diag = p.cholesky[k].diagonal();
  if (!(diag.minCoeff() > 0) || !diag.allFinite()) return false;
  // log|Σ_k| = 2 Σ_j log L_k,jj
  const double log_det = 2.0 * diag.array().log().sum();
  if (!std::isfinite(log_det)) return false;
  p.inverse_diagonal.col(k) = diag.cwiseInverse();
  // A zero weight gives −∞ here, which the log-sum-exp handles (that component contributes 0).
  p.log_norm[k] = std::log(p.weights[k]) - 0.5 * (static_cast<double>(diag.size()) * kLog2Pi + log_det);
  return true;
}

// Rows per cache block. With D ≈ 12, Eigen's GEMM/TRSM kernels spend most of their time packing,
// so both steps instead sweep the data in blocks of rows whose working set (B × D samples, their
// whitened copy, B × K log densities) stays in L1/L2 while every component passes over it; each
// inner operation is a contiguous column segment, which vectorizes.
constexpr Eigen::Index kBlockRows = 256;

// Buffers shared by all restarts and iterations, so EM allocates nothing per iteration.
struct Workspace {
  ColMatrix resp;                            // N × K: ℓ_nk, then r_nk
  ColMatrix block;                           // B × D: y (E-step) or x − μ_k (M-step) of one block
  ColMatrix weighted;                        // B × D: r_nk (x_n − μ_k) of one block
  Eigen::VectorXd row_sq, row_max, row_sum;  // B
  Eigen::VectorXd counts;                    // K

  Workspace(Eigen::Index n, Eigen::Index d, Eigen::Index k)
      : resp(n, k), block(kBlockRows, d), weighted(kBlockRows, d), row_sq(kBlockRows), row_max(kBlockRows),
        row_sum(kBlockRows), counts(k) {}
};

// Terms exp(ℓ_nk − m_n) below e^−500 ≈ 7e−218 are set to exactly 0: relative to the largest term
// (1) they change no sum, and they would otherwise reach the subnormal range (in the exponential
// and in the M-step's products), where x86 arithmetic is ~100× slower.
constexpr double kNegligibleLogRatio = -500.0;

// Zeroes the values that came from exp(kNegligibleLogRatio), i.e. from clamped inputs.
void flushNegligible(double* values, Eigen::Index count) {
  static const double negligible = std::exp(kNegligibleLogRatio) * (1 + 1e-9);
  for (Eigen::Index i = 0; i < count; ++i) values[i] = values[i] > negligible ? values[i] : 0.0;
}

// E-step, per block of rows and per component:
//   ℓ_nk = log w_k − ½ (D log 2π + log|Σ_k| + ‖y_nk‖²),  y_nk = L_k⁻¹ (x_n − μ_k)
// with y by forward substitution on the block's columns,
//   y_j = (x_j − μ_kj − Σ_{i<j} L_k,ji y_i) / L_k,jj;
// then across components (log-sum-exp, so no underflow far from every mean):
//   log p(x_n) = m_n + log Σ_k exp(ℓ_nk − m_n),  m_n = max_k ℓ_nk,
//   r_nk = exp(ℓ_nk − log p(x_n)).
// w.resp receives r_nk if want_responsibilities (else exp(ℓ_nk − m_n)). Returns the mean of log p(x_n).
double eStep(const ColMatrix& x, const Parameters& p, Workspace& w, bool want_responsibilities) {
  const Eigen::Index n = x.rows();
  const Eigen::Index d = x.cols();
  const Eigen::Index k_count = p.weights.size();
  double total = 0;
  for (Eigen::Index r0 = 0; r0 < n; r0 += kBlockRows) {
    const Eigen::Index b = std::min(kBlockRows, n - r0);
    auto sq = w.row_sq.head(b);
    for (Eigen::Index k = 0; k < k_count; ++k) {
      const Eigen::MatrixXd& l = p.cholesky[k];
      sq.setZero();
      for (Eigen::Index j = 0; j < d; ++j) {
        auto y_j = w.block.col(j).head(b);
        y_j.array() = x.col(j).segment(r0, b).array() - p.means(k, j);
        if (j > 0) y_j.noalias() -= w.block.topLeftCorner(b, j) * l.row(j).head(j).transpose();
        y_j *= p.inverse_diagonal(j, k);
        sq += y_j.cwiseAbs2();
      }
      w.resp.col(k).segment(r0, b).array() = p.log_norm[k] - 0.5 * sq.array();
    }
    auto log_density = w.resp.middleRows(r0, b);
    auto log_p = w.row_max.head(b);
    auto sum = w.row_sum.head(b);
    log_p = log_density.col(0);
    for (Eigen::Index k = 1; k < k_count; ++k) log_p = log_p.cwiseMax(log_density.col(k));
    sum.setZero();
    for (Eigen::Index k = 0; k < k_count; ++k) {
      // Keep e_nk = exp(ℓ_nk − m_n) so each exponential is computed once; r_nk = e_nk / Σ_k e_nk.
      auto e = log_density.col(k);
      e = (e - log_p).cwiseMax(kNegligibleLogRatio).array().exp().matrix();
      flushNegligible(e.data(), b);
      sum += e;
    }
    log_p.array() += sum.array().log();  // sum ≥ 1 (the max term): finite whenever the ℓ_nk are
    total += log_p.sum();
    if (want_responsibilities) {
      w.row_sq.head(b) = sum.cwiseInverse();
      for (Eigen::Index k = 0; k < k_count; ++k) log_density.col(k).array() *= w.row_sq.head(b).array();
    }
  }
  return total / static_cast<double>(n);
}

// M-step from responsibilities r_nk (w.resp, N × K):
//   N_k = Σ_n r_nk,  w_k = N_k / N,  μ_k = Σ_n r_nk x_n / N_k,
//   Σ_k = Σ_n r_nk (x_n − μ_k)(x_n − μ_k)ᵀ / N_k + floor · I
// the scatter sum accumulated per block of rows as dot products of columns,
//   S_k,ij += (r_k ∘ c_i) · c_j,  c = x − μ_k  (lower triangle, i ≥ j).
// Returns the collapsed component, if any.
std::optional<Collapse> mStep(const ColMatrix& x, double covariance_floor, int iteration, Parameters& p,
                              Workspace& w) {
  const Eigen::Index n = x.rows();
  const Eigen::Index d = x.cols();
  const Eigen::Index k_count = w.resp.cols();
  w.counts = w.resp.colwise().sum().transpose();
  for (Eigen::Index k = 0; k < k_count; ++k) {
    if (!(w.counts[k] >= kMinComponentSamples)) {
      std::ostringstream reason;
      reason << "effective sample count " << w.counts[k] << " < " << kMinComponentSamples;
      return Collapse{static_cast<int>(k), iteration, reason.str()};
    }
  }
  p.weights = w.counts / static_cast<double>(n);
  p.means.noalias() = w.resp.transpose() * x;
  p.means.array().colwise() /= w.counts.array();

  for (Eigen::MatrixXd& cov : p.covariances) cov.setZero();
  for (Eigen::Index r0 = 0; r0 < n; r0 += kBlockRows) {
    const Eigen::Index b = std::min(kBlockRows, n - r0);
    for (Eigen::Index k = 0; k < k_count; ++k) {
      const auto r = w.resp.col(k).segment(r0, b);
      for (Eigen::Index j = 0; j < d; ++j) {
        w.block.col(j).head(b).array() = x.col(j).segment(r0, b).array() - p.means(k, j);
        w.weighted.col(j).head(b) = r.cwiseProduct(w.block.col(j).head(b));
      }
      Eigen::MatrixXd& cov = p.covariances[k];
      for (Eigen::Index j = 0; j < d; ++j) {
        cov.col(j).tail(d - j).noalias() +=
            w.weighted.block(0, j, b, d - j).transpose() * w.block.col(j).head(b);
      }
    }
  }
  for (Eigen::Index k = 0; k < k_count; ++k) {
    Eigen::MatrixXd& cov = p.covariances[k];
    cov /= w.counts[k];
    cov.triangularView<Eigen::StrictlyUpper>() = cov.transpose();
    cov.diagonal().array() += covariance_floor;
    if (!factorize(p, static_cast<int>(k))) {
      return Collapse{static_cast<int>(k), iteration, "covariance not positive definite even with the floor"};
    }
  }
  return std::nullopt;
}

// k-means++ seeding followed by Lloyd iterations; returns a label per sample.
class KMeans {
 public:
  KMeans(const ColMatrix& x, int clusters)
      : x_(x), k_(clusters), centres_(clusters, x.cols()), sq_norms_(x.rowwise().squaredNorm()),
        closest_(x.rows()), candidate_(x.rows()), best_candidate_(x.rows()), cumulative_(x.rows()),
        cross_(x.rows(), clusters), labels_(x.rows()), counts_(clusters) {}

  const std::vector<int>& run(std::mt19937_64& rng, int lloyd_iterations) {
    seed(rng);
    assign();
    for (int it = 0; it < lloyd_iterations; ++it) {
      updateCentres();
      if (!assign()) break;  // labels unchanged: converged
    }
    return labels_;
  }

 private:
  // ‖x_n − c‖² for every n, into `out`, with c = x_index.
  void distancesTo(Eigen::Index index, Eigen::VectorXd& out) const {
    out.setZero();
    for (Eigen::Index d = 0; d < x_.cols(); ++d) out.array() += (x_.col(d).array() - x_(index, d)).square();
  }

  // Greedy k-means++ (Arthur & Vassilvitskii 2007; greedy variant as in scikit-learn):
  // c_1 uniform; then draw L = 2 + ⌊ln K⌋ candidates with P(x_n) ∝ D²(x_n) = min_j ‖x_n − c_j‖²
  // and keep the one that minimizes the potential Σ_n min(D²(x_n), ‖x_n − c‖²).
  void seed(std::mt19937_64& rng) {
    const Eigen::Index first = uniformIndex(rng, x_.rows());
    centres_.row(0) = x_.row(first);
    distancesTo(first, closest_);
    const int trials = 2 + static_cast<int>(std::log(static_cast<double>(k_)));
    for (int c = 1; c < k_; ++c) {
      std::partial_sum(closest_.data(), closest_.data() + closest_.size(), cumulative_.data());
      double best_potential = std::numeric_limits<double>::infinity();
      Eigen::Index best_index = 0;
      for (int t = 0; t < trials; ++t) {
        const Eigen::Index index = sampleCumulative(rng, cumulative_);
        distancesTo(index, candidate_);
        candidate_ = candidate_.cwiseMin(closest_);
        const double potential = candidate_.sum();
        if (potential < best_potential) {
          best_potential = potential;
          best_index = index;
          std::swap(best_candidate_, candidate_);
        }
      }
      centres_.row(c) = x_.row(best_index);
      std::swap(closest_, best_candidate_);
    }
  }

  // label_n = argmin_k ‖x_n − c_k‖² = argmin_k (‖c_k‖² − 2 x_n·c_k); closest_ gets ‖x_n − c_label‖².
  // Returns whether any label changed.
  bool assign() {
    cross_.noalias() = x_ * centres_.transpose();
    const Eigen::VectorXd centre_norms = centres_.rowwise().squaredNorm();
    bool changed = false;
    for (Eigen::Index n = 0; n < x_.rows(); ++n) {
      int best = 0;
      double best_value = centre_norms[0] - 2.0 * cross_(n, 0);
      for (int k = 1; k < k_; ++k) {
        const double value = centre_norms[k] - 2.0 * cross_(n, k);
        if (value < best_value) {
          best_value = value;
          best = k;
        }
      }
      changed = changed || labels_[n] != best;
      labels_[n] = best;
      closest_[n] = std::max(0.0, sq_norms_[n] + best_value);
    }
    return changed;
  }

  // c_k = mean of the x_n labelled k. An empty cluster moves to the sample farthest from its
  // centre (as scikit-learn relocates them); if every sample is on a centre it stays empty and
  // the mixture initialization reports the collapse.
  void updateCentres() {
    centres_.setZero();
    counts_.setZero();
    for (Eigen::Index n = 0; n < x_.rows(); ++n) {
      centres_.row(labels_[n]) += x_.row(n);
      counts_[labels_[n]] += 1;
    }
    for (int k = 0; k < k_; ++k) {
      if (counts_[k] > 0) {
        centres_.row(k) /= counts_[k];
        continue;
      }
      Eigen::Index farthest = 0;
      if (closest_.maxCoeff(&farthest) > 0) {
        centres_.row(k) = x_.row(farthest);
        closest_[farthest] = 0;  // not the target of the next empty cluster too
      }
    }
  }

  const ColMatrix& x_;
  int k_;
  Eigen::MatrixXd centres_;  // K × D
  Eigen::VectorXd sq_norms_, closest_, candidate_, best_candidate_, cumulative_;
  Eigen::MatrixXd cross_;  // N × K
  std::vector<int> labels_ = {};
  Eigen::VectorXd counts_;
};

struct RestartOutcome {
  Parameters parameters;
  double mean_log_likelihood = -std::numeric_limits<double>::infinity();
  int iterations = 0;
  bool converged = false;
  std::vector<double> history;
  std::optional<Collapse> collapse;
};

void validateOptions(const EmOptions& o) {
  auto fail = [](const std::string& what) { throw TrainingError("fitGmm: " + what); };
  if (o.components < 1) fail("components must be >= 1 (got " + std::to_string(o.components) + ")");
  if (o.restarts < 1) fail("restarts must be >= 1 (got " + std::to_string(o.restarts) + ")");
  if (o.max_iterations < 1) fail("max_iterations must be >= 1 (got " + std::to_string(o.max_iterations) + ")");
  if (o.kmeans_iterations < 0)
    fail("kmeans_iterations must be >= 0 (got " + std::to_string(o.kmeans_iterations) + ")");
  if (!(o.tolerance >= 0) || !std::isfinite(o.tolerance)) fail("tolerance must be finite and >= 0");
  if (!(o.reg_covar >= 0) || !std::isfinite(o.reg_covar)) fail("reg_covar must be finite and >= 0");
}

void requireFinite(const SampleMatrix& data, const char* where) {
  for (Eigen::Index r = 0; r < data.rows(); ++r) {
    for (Eigen::Index c = 0; c < data.cols(); ++c) {
      const double v = data(r, c);
      if (!std::isfinite(v)) {
        throw TrainingError(std::string(where) + ": data contains " + (std::isnan(v) ? "NaN" : "Inf") + " at row " +
                            std::to_string(r) + ", column " + std::to_string(c) + " (0-based)");
      }
    }
  }
}

void validateData(const SampleMatrix& data, int components) {
  if (data.rows() == 0 || data.cols() == 0) {
    throw TrainingError("fitGmm: empty data (" + std::to_string(data.rows()) + " samples × " +
                        std::to_string(data.cols()) + " dimensions)");
  }
  requireFinite(data, "fitGmm");
  const long needed = freeParameters(components, static_cast<int>(data.cols()));
  if (data.rows() < needed) {
    throw TrainingError("fitGmm: too few samples: " + std::to_string(data.rows()) + " samples < " +
                        std::to_string(needed) + " free parameters of a " + std::to_string(components) +
                        "-component full-covariance mixture in " + std::to_string(data.cols()) +
                        " dimensions; use fewer components or more data");
  }
}

}  // namespace

long freeParameters(int components, int dimension) {
  if (components < 1 || dimension < 1) {
    throw TrainingError("freeParameters: components and dimension must be >= 1 (got " + std::to_string(components) +
                        ", " + std::to_string(dimension) + ")");
  }
  const long k = components;
  const long d = dimension;
  return (k - 1) + k * d + k * d * (d + 1) / 2;
}

EmResult fitGmm(const SampleMatrix& data, const EmOptions& options) {
  validateOptions(options);
  validateData(data, options.components);

  const ColMatrix x = data;
  const Eigen::Index n = x.rows();
  const int d = static_cast<int>(x.cols());
  const int k_count = options.components;

  // floor = reg_covar × mean_j Var(x_j)  (population variance)
  const Eigen::RowVectorXd mean = x.colwise().mean();
  const double mean_variance = (x.rowwise() - mean).array().square().sum() / static_cast<double>(n * d);
  if (!(mean_variance > 0)) {
    throw TrainingError("fitGmm: all " + std::to_string(n) +
                        " samples are identical (zero variance): no mixture can be fitted");
  }
  if (!std::isfinite(mean_variance)) {
    throw TrainingError("fitGmm: the data variance overflows a double; standardize the data first");
  }
  const double covariance_floor = options.reg_covar * mean_variance;

  Workspace workspace(n, d, k_count);
  KMeans kmeans(x, k_count);

  RestartOutcome best;
  int best_restart = -1;
  std::vector<Collapse> failures;
  for (int restart = 0; restart < options.restarts; ++restart) {
    std::mt19937_64 rng(mixSeed(options.seed, static_cast<std::uint64_t>(restart)));
    RestartOutcome run;
    run.parameters.resize(k_count, d);

    // Initial responsibilities: one-hot k-means labels (scikit-learn's init_params='kmeans').
    const std::vector<int>& labels = kmeans.run(rng, options.kmeans_iterations);
    workspace.resp.setZero();
    for (Eigen::Index i = 0; i < n; ++i) workspace.resp(i, labels[i]) = 1.0;
    run.collapse = mStep(x, covariance_floor, 0, run.parameters, workspace);

    double previous = 0;
    if (!run.collapse) previous = eStep(x, run.parameters, workspace, true);
    for (int it = 1; !run.collapse && it <= options.max_iterations; ++it) {
      run.collapse = mStep(x, covariance_floor, it, run.parameters, workspace);
      if (run.collapse) break;
      const double current = eStep(x, run.parameters, workspace, true);
      if (!std::isfinite(current)) {
        run.collapse = Collapse{-1, it, "mean log-likelihood is not finite"};
        break;
      }
      run.history.push_back(current);
      run.iterations = it;
      run.mean_log_likelihood = current;
      if (options.progress) options.progress(EmProgress{restart, options.restarts, it, current});
      if (std::abs(current - previous) < options.tolerance) {
        run.converged = true;
        break;
      }
      previous = current;
    }
    // Once converged, one more M-step on the last responsibilities (scikit-learn returns its
    // parameters one M-step past its last likelihood check); kept only if it really is better.
    if (!run.collapse && run.converged) {
      Parameters polished = run.parameters;
      if (!mStep(x, covariance_floor, run.iterations + 1, polished, workspace)) {
        const double polished_ll = eStep(x, polished, workspace, true);
        if (std::isfinite(polished_ll) && polished_ll > run.mean_log_likelihood) {
          run.parameters = std::move(polished);
          run.mean_log_likelihood = polished_ll;
          run.history.push_back(polished_ll);
          ++run.iterations;  // it is one more EM iteration
          if (options.progress) options.progress(EmProgress{restart, options.restarts, run.iterations, polished_ll});
        }
      }
    }

    if (run.collapse) {
      failures.push_back(*run.collapse);
    } else if (best_restart < 0 || run.mean_log_likelihood > best.mean_log_likelihood) {
      best = std::move(run);
      best_restart = restart;
    }
  }

  if (best_restart < 0) {
    std::ostringstream message;
    message << "fitGmm: every restart failed (" << k_count << " components, " << n << " samples, " << d
            << " dimensions):";
    for (std::size_t r = 0; r < failures.size(); ++r) {
      const Collapse& c = failures[r];
      message << " restart " << r << ": ";
      if (c.component >= 0) message << "component " << c.component << " collapsed ";
      message << "at iteration " << c.iteration << (c.iteration == 0 ? " (initialization)" : "") << " ("
              << c.reason << ");";
    }
    message << " try fewer components or a larger reg_covar (now " << options.reg_covar << ")";
    throw TrainingError(message.str());
  }

  EmResult result;
  Parameters& p = best.parameters;
  result.gmm.weights = p.weights;
  result.gmm.means.reserve(k_count);
  for (int k = 0; k < k_count; ++k) result.gmm.means.emplace_back(p.means.row(k).transpose());
  result.gmm.covariances = std::move(p.covariances);
  result.mean_log_likelihood = best.mean_log_likelihood;
  result.iterations = best.iterations;
  result.converged = best.converged;
  result.best_restart = best_restart;
  result.log_likelihood_history = std::move(best.history);
  return result;
}

double meanLogLikelihood(const Gmm& gmm, const SampleMatrix& data) {
  const int k_count = gmm.components();
  const int d = gmm.dimension();
  if (k_count < 1 || static_cast<int>(gmm.means.size()) != k_count ||
      static_cast<int>(gmm.covariances.size()) != k_count) {
    throw TrainingError("meanLogLikelihood: inconsistent mixture (" + std::to_string(k_count) + " weights, " +
                        std::to_string(gmm.means.size()) + " means, " + std::to_string(gmm.covariances.size()) +
                        " covariances)");
  }
  if (data.rows() == 0 || data.cols() != d) {
    throw TrainingError("meanLogLikelihood: data is " + std::to_string(data.rows()) + " × " +
                        std::to_string(data.cols()) + ", mixture dimension is " + std::to_string(d));
  }
  requireFinite(data, "meanLogLikelihood");
  if (!gmm.weights.allFinite() || !(gmm.weights.minCoeff() >= 0) || !(gmm.weights.sum() > 0)) {
    throw TrainingError("meanLogLikelihood: weights must be finite, >= 0 and not all zero");
  }
  Parameters p;
  p.resize(k_count, d);
  p.weights = gmm.weights;
  for (int k = 0; k < k_count; ++k) {
    if (gmm.means[k].size() != d || gmm.covariances[k].rows() != d || gmm.covariances[k].cols() != d) {
      throw TrainingError("meanLogLikelihood: component " + std::to_string(k) + " has the wrong dimension");
    }
    p.means.row(k) = gmm.means[k].transpose();
    p.covariances[k] = gmm.covariances[k];
    if (!factorize(p, k)) {
      throw TrainingError("meanLogLikelihood: covariance of component " + std::to_string(k) +
                          " is not positive definite");
    }
  }
  const ColMatrix x = data;
  Workspace workspace(x.rows(), d, k_count);
  return eStep(x, p, workspace, false);
}

double bic(const Gmm& gmm, const SampleMatrix& data) {
  const double n = static_cast<double>(data.rows());
  const double parameters = static_cast<double>(freeParameters(gmm.components(), gmm.dimension()));
  return -2.0 * n * meanLogLikelihood(gmm, data) + parameters * std::log(n);
}

}  // namespace ilvs::model_export
