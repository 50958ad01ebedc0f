// fitGmm(): recovery of a known mixture, monotone EM, determinism, rejection of degenerate
// input, and meanLogLikelihood / bic against direct formulas.
#include <cmath>
#include <limits>
#include <random>
#include <set>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <Eigen/QR>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "gmm_em.hpp"

namespace ilvs::model_export {
namespace {

using ::testing::AllOf;
using ::testing::HasSubstr;

constexpr double kPi = 3.14159265358979323846;

// N samples of the mixture, fixed by seed.
SampleMatrix sampleMixture(const Gmm& truth, int n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal;
  std::discrete_distribution<int> pick(truth.weights.data(), truth.weights.data() + truth.weights.size());
  const int d = truth.dimension();
  std::vector<Eigen::MatrixXd> factors;
  for (const auto& cov : truth.covariances) factors.emplace_back(Eigen::LLT<Eigen::MatrixXd>(cov).matrixL());
  SampleMatrix x(n, d);
  Eigen::VectorXd z(d);
  for (int i = 0; i < n; ++i) {
    const int k = pick(rng);
    for (int j = 0; j < d; ++j) z[j] = normal(rng);
    x.row(i) = (truth.means[k] + factors[k] * z).transpose();
  }
  return x;
}

// Random symmetric positive definite matrix with eigenvalues in [lo, hi].
Eigen::MatrixXd randomCovariance(int d, double lo, double hi, std::mt19937_64& rng) {
  std::normal_distribution<double> normal;
  std::uniform_real_distribution<double> uniform(lo, hi);
  Eigen::MatrixXd a(d, d);
  for (int i = 0; i < a.size(); ++i) a.data()[i] = normal(rng);
  const Eigen::HouseholderQR<Eigen::MatrixXd> qr(a);
  const Eigen::MatrixXd q = qr.householderQ();
  Eigen::VectorXd eig(d);
  for (int i = 0; i < d; ++i) eig[i] = uniform(rng);
  return q * eig.asDiagonal() * q.transpose();
}

Gmm threeComponentTruth() {
  std::mt19937_64 rng(7);
  Gmm g;
  g.weights = Eigen::Vector3d(0.5, 0.3, 0.2);
  g.means = {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(6, 0, 0), Eigen::Vector3d(0, 6, 3)};
  for (int k = 0; k < 3; ++k) g.covariances.push_back(randomCovariance(3, 0.5, 2.0, rng));
  return g;
}

// Overlapping blobs on a ring in 2-D: several EM local optima for K around 6.
SampleMatrix overlappingRing(int n, std::uint64_t seed) {
  Gmm g;
  const int k = 8;
  g.weights = Eigen::VectorXd::Constant(k, 1.0 / k);
  std::mt19937_64 rng(seed + 100);
  for (int i = 0; i < k; ++i) {
    const double a = 2 * kPi * i / k;
    g.means.push_back(Eigen::Vector2d(3 * std::cos(a), 3 * std::sin(a)));
    g.covariances.push_back(randomCovariance(2, 0.3, 1.2, rng));
  }
  return sampleMixture(g, n, seed);
}

// Samples along a few smooth curves with small noise, standardized: like the demonstrations
// (near-degenerate, elongated components, where a covariance floor matters).
SampleMatrix curves(int n, int d, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal;
  std::uniform_real_distribution<double> uniform(0, 1);
  const int demos = 4;
  std::vector<Eigen::VectorXd> start, bend, phase;
  std::vector<double> gain;
  for (int c = 0; c < demos; ++c) {
    start.push_back(Eigen::VectorXd::NullaryExpr(d, [&] { return normal(rng); }));
    bend.push_back(Eigen::VectorXd::NullaryExpr(d, [&] { return 0.5 * normal(rng); }));
    phase.push_back(Eigen::VectorXd::NullaryExpr(d, [&] { return 6.28 * uniform(rng); }));
    gain.push_back(1.5 + 2.5 * uniform(rng));
  }
  SampleMatrix x(n, d);
  for (int i = 0; i < n; ++i) {
    const int c = i % demos;
    const double t = 1.5 * uniform(rng);
    for (int j = 0; j < d; ++j) {
      x(i, j) = std::exp(-gain[c] * t) * (start[c][j] + bend[c][j] * std::sin(2.1 * t + phase[c][j])) +
                0.01 * normal(rng);
    }
  }
  const Eigen::RowVectorXd mean = x.colwise().mean();
  x.rowwise() -= mean;
  const Eigen::RowVectorXd sd = (x.array().square().colwise().sum() / n).sqrt();
  x.array().rowwise() /= sd.array();
  return x;
}

EmOptions optionsFor(int components, std::uint64_t seed = 1) {
  EmOptions o;
  o.components = components;
  o.seed = seed;
  return o;
}

// log N(x; μ, Σ) from the explicit inverse and determinant, one sample at a time.
double bruteForceLogLikelihood(const Gmm& g, const SampleMatrix& x) {
  double total = 0;
  for (int n = 0; n < x.rows(); ++n) {
    const Eigen::VectorXd xn = x.row(n).transpose();
    std::vector<double> terms;
    for (int k = 0; k < g.components(); ++k) {
      const Eigen::VectorXd diff = xn - g.means[k];
      const double quad = diff.dot(g.covariances[k].inverse() * diff);
      terms.push_back(std::log(g.weights[k]) -
                      0.5 * (g.dimension() * std::log(2 * kPi) + std::log(g.covariances[k].determinant()) + quad));
    }
    const double m = *std::max_element(terms.begin(), terms.end());
    double s = 0;
    for (double t : terms) s += std::exp(t - m);
    total += m + std::log(s);
  }
  return total / static_cast<double>(x.rows());
}

TEST(GmmEm, RecoversKnownThreeComponentMixture) {
  const Gmm truth = threeComponentTruth();
  const int n = 12000;
  const SampleMatrix x = sampleMixture(truth, n, 42);
  const EmResult r = fitGmm(x, optionsFor(3));
  ASSERT_EQ(r.gmm.components(), 3);
  EXPECT_TRUE(r.converged);
  EXPECT_NEAR(r.gmm.weights.sum(), 1.0, 1e-12);

  std::set<int> matched;
  for (int t = 0; t < 3; ++t) {
    int best = 0;
    for (int k = 1; k < 3; ++k) {
      if ((r.gmm.means[k] - truth.means[t]).norm() < (r.gmm.means[best] - truth.means[t]).norm()) best = k;
    }
    matched.insert(best);
    // Weight: the sampling s.d. of a proportion is √(w(1−w)/N) ≤ 0.0046 here; 0.03 is > 6 s.d.
    EXPECT_LT(std::abs(r.gmm.weights[best] - truth.weights[t]), 0.03) << "component " << t;
    // Mean, in the true component's σ units (Mahalanobis): ‖L⁻¹Δμ‖ ~ χ_3/√N_k ≈ 0.035 at
    // N_k ≥ 2400; 0.1 is P(χ²_3 > 24) ≈ 2e-5.
    const Eigen::LLT<Eigen::MatrixXd> llt(truth.covariances[t]);
    const double mean_error = llt.matrixL().solve(r.gmm.means[best] - truth.means[t]).norm();
    EXPECT_LT(mean_error, 0.1) << "component " << t;
    // Covariance: E‖Σ̂−Σ‖²_F = (tr Σ² + (tr Σ)²)/N_k ≤ (1 + D)‖Σ‖²_F / N_k, so the relative
    // Frobenius error is ≈ √(4/2400) ≈ 4 %; 15 % is ~3.7× that.
    const double cov_error =
        (r.gmm.covariances[best] - truth.covariances[t]).norm() / truth.covariances[t].norm();
    EXPECT_LT(cov_error, 0.15) << "component " << t;
  }
  EXPECT_EQ(matched.size(), 3u) << "two true components matched the same fitted one";
}

// EM never decreases the likelihood: each M-step maximizes the expected complete log-likelihood.
// That holds for the unfloored M-step; the covariance floor makes it an approximate maximizer and
// can dip the likelihood by ~1e-8 relative late in a run (seen with reg_covar = 1e-6 on curve
// data), so this runs with a negligible floor, where a decrease means a wrong E- or M-step.
TEST(GmmEm, LogLikelihoodHistoryNeverDecreases) {
  const SampleMatrix ring = overlappingRing(3000, 5);
  const SampleMatrix curve = curves(3000, 6, 21);
  for (const SampleMatrix* x : {&ring, &curve}) {
    for (int k : {2, 5, 9}) {
      for (std::uint64_t seed : {1u, 2u, 3u}) {
        EmOptions o = optionsFor(k, seed);
        o.tolerance = 0;  // run all iterations: the long tail is where a bug would show
        o.max_iterations = 60;
        o.restarts = 1;
        o.reg_covar = 1e-10;
        const EmResult r = fitGmm(*x, o);
        ASSERT_EQ(r.log_likelihood_history.size(), static_cast<std::size_t>(r.iterations));
        EXPECT_EQ(r.iterations, 60);
        EXPECT_FALSE(r.converged);
        const auto& h = r.log_likelihood_history;
        for (std::size_t i = 1; i < h.size(); ++i) {
          EXPECT_GE(h[i], h[i - 1] - 1e-9 * std::abs(h[i - 1]))
              << (x == &ring ? "ring" : "curves") << " K " << k << " seed " << seed << " iteration " << i + 1;
        }
        EXPECT_DOUBLE_EQ(r.mean_log_likelihood, h.back());
      }
    }
  }
}

TEST(GmmEm, ConvergesOnCurveDataWithDefaultOptions) {
  const SampleMatrix x = curves(4000, 12, 3);
  const EmResult r = fitGmm(x, optionsFor(11));
  EXPECT_TRUE(r.converged);
  EXPECT_LT(r.iterations, 100);
  ASSERT_GE(r.log_likelihood_history.size(), 2u);
  const auto& h = r.log_likelihood_history;
  EXPECT_LT(std::abs(h.back() - h[h.size() - 2]), 1e-3);  // the stopping rule
  EXPECT_GT(h.back(), h.front());
}

TEST(GmmEm, ProgressCalledOncePerIterationAndMatchesHistory) {
  const SampleMatrix x = overlappingRing(2000, 9);
  EmOptions o = optionsFor(5, 11);
  o.restarts = 3;
  std::vector<EmProgress> calls;
  o.progress = [&](const EmProgress& p) { calls.push_back(p); };
  const EmResult r = fitGmm(x, o);
  std::vector<double> winning;
  int previous_restart = -1, expected_iteration = 0;
  for (const EmProgress& p : calls) {
    EXPECT_EQ(p.restarts, 3);
    if (p.restart != previous_restart) {
      EXPECT_EQ(p.restart, previous_restart + 1);
      previous_restart = p.restart;
      expected_iteration = 0;
    }
    EXPECT_EQ(p.iteration, ++expected_iteration);
    if (p.restart == r.best_restart) winning.push_back(p.mean_log_likelihood);
  }
  EXPECT_EQ(previous_restart, 2);
  EXPECT_EQ(winning, r.log_likelihood_history);
}

TEST(GmmEm, SameSeedGivesBitwiseSameResult) {
  const SampleMatrix x = overlappingRing(2000, 3);
  EmOptions o = optionsFor(6, 1234);
  const EmResult a = fitGmm(x, o);
  const EmResult b = fitGmm(x, o);
  EXPECT_EQ(a.mean_log_likelihood, b.mean_log_likelihood);
  EXPECT_EQ(a.log_likelihood_history, b.log_likelihood_history);
  EXPECT_EQ(a.best_restart, b.best_restart);
  EXPECT_TRUE(a.gmm.weights == b.gmm.weights);
  for (int k = 0; k < 6; ++k) {
    EXPECT_TRUE(a.gmm.means[k] == b.gmm.means[k]) << k;
    EXPECT_TRUE(a.gmm.covariances[k] == b.gmm.covariances[k]) << k;
  }
}

TEST(GmmEm, DifferentSeedsExploreDifferentInitializations) {
  const SampleMatrix x = overlappingRing(2000, 3);
  EmOptions o = optionsFor(6, 0);
  o.restarts = 1;
  std::set<double> finals;
  for (std::uint64_t seed = 0; seed < 6; ++seed) {
    o.seed = seed;
    finals.insert(fitGmm(x, o).mean_log_likelihood);
  }
  EXPECT_GT(finals.size(), 1u) << "six seeds gave the same fit: the seed does not reach the initialization";
}

TEST(GmmEm, ReturnedLikelihoodIsThatOfTheReturnedModel) {
  const SampleMatrix x = overlappingRing(1500, 4);
  const EmResult r = fitGmm(x, optionsFor(4, 2));
  EXPECT_NEAR(meanLogLikelihood(r.gmm, x), r.mean_log_likelihood, 1e-12 * std::abs(r.mean_log_likelihood));
  for (int k = 0; k < 4; ++k) {
    EXPECT_TRUE(r.gmm.covariances[k].isApprox(r.gmm.covariances[k].transpose(), 0));
    EXPECT_EQ(Eigen::LLT<Eigen::MatrixXd>(r.gmm.covariances[k]).info(), Eigen::Success);
  }
}

TEST(GmmEm, MeanLogLikelihoodMatchesBruteForce) {
  const Gmm truth = threeComponentTruth();
  SampleMatrix x = sampleMixture(truth, 200, 3);
  x.row(0) << 1e3, -1e3, 5e2;  // far from every mean: per-component densities underflow to 0
  const double expected = bruteForceLogLikelihood(truth, x);
  ASSERT_TRUE(std::isfinite(expected));
  EXPECT_NEAR(meanLogLikelihood(truth, x), expected, 1e-10 * std::abs(expected));
}

TEST(GmmEm, BicMatchesFormula) {
  EXPECT_EQ(freeParameters(1, 1), 2);
  EXPECT_EQ(freeParameters(3, 2), 2 + 6 + 9);
  EXPECT_EQ(freeParameters(11, 12), 10 + 132 + 11 * 78);
  const Gmm truth = threeComponentTruth();
  const SampleMatrix x = sampleMixture(truth, 500, 8);
  const double expected = -2.0 * 500 * meanLogLikelihood(truth, x) + freeParameters(3, 3) * std::log(500.0);
  EXPECT_NEAR(bic(truth, x), expected, 1e-9 * std::abs(expected));
}

// The floor is relative to the data scale, so scaling the data by s scales the fit: μ → sμ,
// Σ → s²Σ, mean log-likelihood → ll − D log s (the same EM path in exact arithmetic).
TEST(GmmEm, FitIsEquivariantToDataScale) {
  const SampleMatrix x = overlappingRing(2000, 12);
  const double s = 1e-4;  // an absolute floor of 1e-6 would dominate variances of ~1e-8 here
  const SampleMatrix xs = s * x;
  EmOptions o = optionsFor(4, 3);
  o.reg_covar = 1e-3;  // large enough to matter, so a floor in the wrong units shows
  const EmResult a = fitGmm(x, o);
  const EmResult b = fitGmm(xs, o);
  EXPECT_NEAR(b.mean_log_likelihood, a.mean_log_likelihood - 2 * std::log(s), 1e-8 * std::abs(a.mean_log_likelihood));
  for (int k = 0; k < 4; ++k) {
    EXPECT_LT((b.gmm.means[k] / s - a.gmm.means[k]).norm(), 1e-7 * a.gmm.means[k].norm() + 1e-9) << k;
    EXPECT_LT((b.gmm.covariances[k] / (s * s) - a.gmm.covariances[k]).norm(), 1e-7 * a.gmm.covariances[k].norm()) << k;
  }
}

TEST(GmmEm, ConstantDimensionStillGivesFiniteModel) {
  SampleMatrix x = overlappingRing(1000, 6).leftCols(2);
  SampleMatrix y(x.rows(), 3);
  y << x, Eigen::VectorXd::Constant(x.rows(), 4.0);  // zero variance in dimension 2: only the floor
  const EmResult r = fitGmm(y, optionsFor(3));
  EXPECT_TRUE(std::isfinite(r.mean_log_likelihood));
  for (int k = 0; k < 3; ++k) {
    EXPECT_TRUE(r.gmm.means[k].allFinite());
    EXPECT_TRUE(r.gmm.covariances[k].allFinite());
  }
}

// Degenerate input: a TrainingError whose message says what is wrong.
template <class F>
std::string trainingErrorOf(F&& f) {
  try {
    f();
  } catch (const TrainingError& e) {
    return e.what();
  }
  ADD_FAILURE() << "no TrainingError";
  return {};
}

TEST(GmmEmRejects, NaNWithRowAndColumn) {
  SampleMatrix x = overlappingRing(500, 1);
  x(7, 1) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(trainingErrorOf([&] { fitGmm(x, optionsFor(2)); }),
              AllOf(HasSubstr("NaN"), HasSubstr("row 7"), HasSubstr("column 1")));
}

TEST(GmmEmRejects, InfWithRowAndColumn) {
  SampleMatrix x = overlappingRing(500, 1);
  x(123, 0) = -std::numeric_limits<double>::infinity();
  EXPECT_THAT(trainingErrorOf([&] { fitGmm(x, optionsFor(2)); }),
              AllOf(HasSubstr("Inf"), HasSubstr("row 123"), HasSubstr("column 0")));
}

TEST(GmmEmRejects, FewerSamplesThanParameters) {
  // K = 3 in D = 4: 2 + 12 + 30 = 44 parameters.
  std::mt19937_64 rng(1);
  std::normal_distribution<double> normal;
  SampleMatrix x(40, 4);
  for (int i = 0; i < x.size(); ++i) x.data()[i] = normal(rng);
  EXPECT_THAT(trainingErrorOf([&] { fitGmm(x, optionsFor(3)); }),
              AllOf(HasSubstr("too few samples"), HasSubstr("40"), HasSubstr("44")));
}

TEST(GmmEmRejects, BadOptions) {
  const SampleMatrix x = overlappingRing(500, 1);
  EXPECT_THAT(trainingErrorOf([&] { fitGmm(x, optionsFor(0)); }), HasSubstr("components must be >= 1"));
  EmOptions o = optionsFor(2);
  o.restarts = 0;
  EXPECT_THAT(trainingErrorOf([&] { fitGmm(x, o); }), HasSubstr("restarts"));
  o = optionsFor(2);
  o.max_iterations = 0;
  EXPECT_THAT(trainingErrorOf([&] { fitGmm(x, o); }), HasSubstr("max_iterations"));
  o = optionsFor(2);
  o.reg_covar = -1;
  EXPECT_THAT(trainingErrorOf([&] { fitGmm(x, o); }), HasSubstr("reg_covar"));
  o = optionsFor(2);
  o.tolerance = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(trainingErrorOf([&] { fitGmm(x, o); }), HasSubstr("tolerance"));
}

TEST(GmmEmRejects, EmptyData) {
  EXPECT_THAT(trainingErrorOf([&] { fitGmm(SampleMatrix(0, 3), optionsFor(1)); }), HasSubstr("empty"));
}

TEST(GmmEmRejects, AllPointsIdentical) {
  const SampleMatrix x = SampleMatrix::Constant(300, 2, 1.5);
  EXPECT_THAT(trainingErrorOf([&] { fitGmm(x, optionsFor(2)); }), HasSubstr("identical"));
}

TEST(GmmEmRejects, MoreComponentsThanDistinctPoints) {
  // Three distinct points, 100 copies each; five components with a tiny floor cannot all hold data.
  SampleMatrix x(300, 2);
  for (int i = 0; i < 300; ++i) x.row(i) << (i % 3 == 1 ? 1.0 : 0.0), (i % 3 == 2 ? 1.0 : 0.0);
  EmOptions o = optionsFor(5);
  o.reg_covar = 1e-12;
  EXPECT_THAT(trainingErrorOf([&] { fitGmm(x, o); }),
              AllOf(HasSubstr("every restart failed"), HasSubstr("component"), HasSubstr("collapsed"),
                    HasSubstr("iteration"), HasSubstr("fewer components"), HasSubstr("reg_covar")));
}

TEST(GmmEmRejects, ComponentHoldingASingleSample) {
  // A blob and one sample far away: k-means++ gives the outlier its own cluster (its D² is ~1000×
  // the blob's total), i.e. a component with N_k = 1 whose covariance would be the floor alone.
  SampleMatrix x = overlappingRing(300, 2);
  x.row(17) << 1000, 1000;
  EXPECT_THAT(trainingErrorOf([&] { fitGmm(x, optionsFor(2)); }),
              AllOf(HasSubstr("collapsed at iteration 0"), HasSubstr("effective sample count 1 < 2"),
                    HasSubstr("fewer components")));
}

TEST(GmmEmRejects, InconsistentMixtureInMeanLogLikelihood) {
  Gmm g = threeComponentTruth();
  const SampleMatrix x = sampleMixture(g, 50, 1);
  g.covariances[1](0, 0) = -1;
  EXPECT_THAT(trainingErrorOf([&] { meanLogLikelihood(g, x); }), HasSubstr("component 1"));
  EXPECT_THAT(trainingErrorOf([&] { meanLogLikelihood(threeComponentTruth(), SampleMatrix(5, 2)); }),
              HasSubstr("dimension"));
}

}  // namespace
}  // namespace ilvs::model_export
