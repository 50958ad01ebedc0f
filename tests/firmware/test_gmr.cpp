// GMR over static tables vs a straightforward double-precision reference computed from the GMM.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>

#include <Eigen/Dense>

#include "ilvs/gmr.hpp"
#include "random_gmm.hpp"

namespace ilvs {
namespace {

using Vec6d = Eigen::Matrix<double, 6, 1>;
using Vec6f = Eigen::Matrix<float, 6, 1>;

// The textbook GMR, written independently of gmr.hpp: Gaussian densities with explicit inverse
// and determinant, normalized with log-sum-exp (so inputs far from the data stay comparable).
Vec6d referenceGmr(const testing::RandomGmr& model, const Vec6d& epsilon) {
  const auto& gmm = model.gmm;
  const auto& sc = model.scaling;
  Vec6d x;
  for (int i = 0; i < 6; ++i) x(i) = (epsilon(i) - sc.input_shift[i]) * sc.input_inv_scale[i];
  const int k_count = int(gmm.weights.size());
  std::vector<double> log_density(k_count);
  std::vector<Vec6d> conditional(k_count);
  for (int k = 0; k < k_count; ++k) {
    const Eigen::Matrix<double, 6, 6> s_ee = gmm.covariances[k].topLeftCorner<6, 6>();
    const Eigen::Matrix<double, 6, 6> s_re = gmm.covariances[k].bottomLeftCorner<6, 6>();
    const Eigen::Matrix<double, 6, 6> s_ee_inv = s_ee.inverse();
    const Vec6d d = x - gmm.means[k].head<6>();
    log_density[k] = std::log(gmm.weights[k]) - 0.5 * (6 * std::log(2 * M_PI) + std::log(s_ee.determinant()) +
                                                        d.dot(s_ee_inv * d));
    conditional[k] = gmm.means[k].tail<6>() + s_re * s_ee_inv * d;
  }
  const double top = *std::max_element(log_density.begin(), log_density.end());
  double total = 0;
  Vec6d rho_std = Vec6d::Zero();
  for (int k = 0; k < k_count; ++k) {
    const double w = std::exp(log_density[k] - top);
    total += w;
    rho_std += w * conditional[k];
  }
  rho_std /= total;
  Vec6d rho;
  for (int i = 0; i < 6; ++i) rho(i) = sc.output_shift[i] + sc.output_scale[i] * rho_std(i);
  return rho;
}

// A raw ε whose standardized value is the given point.
Vec6d rawInput(const testing::RandomGmr& model, const Vec6d& standardized) {
  Vec6d raw;
  for (int i = 0; i < 6; ++i) raw(i) = model.scaling.input_shift[i] + standardized(i) / model.scaling.input_inv_scale[i];
  return raw;
}

double outputScale(const testing::RandomGmr& model) {
  double s = 0;
  for (double v : model.scaling.output_scale) s = std::max(s, v);
  return s;
}

class GmrVsReference : public ::testing::TestWithParam<int> {};

TEST_P(GmrVsReference, AgreesNearAndFarFromTheData) {
  const int k = GetParam();
  for (std::uint32_t seed = 1; seed <= 5; ++seed) {
    const testing::RandomGmr model = testing::makeRandomGmr(k, seed * 7919u + k);
    std::mt19937 rng(seed);
    std::normal_distribution<double> normal;
    // Distances in standard deviations from the origin of the standardized space.
    for (double radius : {0.0, 1.0, 3.0, 10.0, 30.0, 100.0}) {
      for (int trial = 0; trial < 20; ++trial) {
        Vec6d direction;
        for (int i = 0; i < 6; ++i) direction(i) = normal(rng);
        const Vec6d standardized = radius == 0.0 ? Vec6d(direction) : Vec6d(radius * direction.normalized());
        const Vec6d epsilon = rawInput(model, standardized);
        const Vec6d expected = referenceGmr(model, epsilon);

        Vec6d got_double;
        ASSERT_EQ(evaluateGmr<double>(model.viewDouble(), epsilon, got_double), GmrStatus::kOk);
        EXPECT_LT((got_double - expected).cwiseAbs().maxCoeff(), 1e-9 * (1 + expected.cwiseAbs().maxCoeff()))
            << "K=" << k << " radius=" << radius;

        // Float keeps ~7 digits; far inputs put ~radius² into the exponent, so allow that much.
        // Both kernels (the one this build uses and the other target's) are held to it.
        const double tolerance = 2e-5 * (1 + radius * radius) * outputScale(model) + 1e-5 * expected.cwiseAbs().maxCoeff();
        for (const bool scalar_kernel : {false, true}) {
          Vec6f got_float;
          const GmrStatus status =
              scalar_kernel ? detail::evaluateGmrWith<true>(model.viewFloat(), Vec6f(epsilon.cast<float>()), got_float)
                            : detail::evaluateGmrWith<false>(model.viewFloat(), Vec6f(epsilon.cast<float>()), got_float);
          ASSERT_EQ(status, GmrStatus::kOk);
          ASSERT_TRUE(got_float.allFinite());
          EXPECT_LT((got_float.cast<double>() - expected).cwiseAbs().maxCoeff(), tolerance)
              << "K=" << k << " radius=" << radius << " scalar kernel " << scalar_kernel << "\nfloat "
              << got_float.transpose() << "\nref   " << expected.transpose();
        }
      }
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Components, GmrVsReference, ::testing::Values(1, 2, 5, 11, 15));

TEST(Gmr, SingleComponentIsTheLinearRegression) {
  const testing::RandomGmr model = testing::makeRandomGmr(1, 42);
  const Vec6d epsilon = rawInput(model, Vec6d::Constant(0.7));
  Vec6d got;
  ASSERT_EQ(evaluateGmr<double>(model.viewDouble(), epsilon, got), GmrStatus::kOk);
  const auto& cov = model.gmm.covariances[0];
  const Vec6d x = Vec6d::Constant(0.7);
  const Vec6d rho_std = model.gmm.means[0].tail<6>() +
                        cov.bottomLeftCorner<6, 6>() * cov.topLeftCorner<6, 6>().inverse() * (x - model.gmm.means[0].head<6>());
  for (int i = 0; i < 6; ++i) {
    EXPECT_NEAR(got(i), model.scaling.output_shift[i] + model.scaling.output_scale[i] * rho_std(i), 1e-12);
  }
}

TEST(Gmr, NoNonFiniteValueEverLeaves) {
  const testing::RandomGmr model = testing::makeRandomGmr(11, 3);
  const float inf = std::numeric_limits<float>::infinity();
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float huge = std::numeric_limits<float>::max();
  const float cases[][6] = {{1e30f, -1e30f, 1e30f, 0, 0, 0}, {huge, huge, huge, huge, huge, huge},
                            {-huge, 0, 0, 0, 0, 0},          {1e-38f, 1e-45f, 0, 0, 0, 0},
                            {inf, 0, 0, 0, 0, 0},            {nan, 0, 0, 0, 0, 0},
                            {0, 0, 0, 0, 0, -inf}};
  for (const auto& c : cases) {
    const Vec6f epsilon = Eigen::Map<const Vec6f>(c);
    Vec6f rho = Vec6f::Constant(123), rho_other = Vec6f::Constant(123);
    const GmrStatus status = evaluateGmr<float>(model.viewFloat(), epsilon, rho);
    // The other target's kernel gives the same verdict.
    EXPECT_EQ(detail::evaluateGmrWith<!kGmrScalarKernel>(model.viewFloat(), epsilon, rho_other), status);
    EXPECT_TRUE(rho_other.allFinite());
    EXPECT_TRUE(rho.allFinite());
    if (epsilon.allFinite()) {
      EXPECT_EQ(status, GmrStatus::kOk) << epsilon.transpose();
    } else {
      EXPECT_EQ(status, GmrStatus::kNonFinite);
      EXPECT_TRUE(rho.isZero(0));
    }
  }
  // Random magnitudes over the whole float range.
  std::mt19937 rng(9);
  std::uniform_real_distribution<float> exponent(-40, 38);
  std::uniform_int_distribution<int> sign(0, 1);
  for (int trial = 0; trial < 20000; ++trial) {
    Vec6f epsilon;
    for (int i = 0; i < 6; ++i) epsilon(i) = (sign(rng) ? 1.f : -1.f) * std::pow(10.f, exponent(rng));
    Vec6f rho, rho_other;
    ASSERT_EQ(evaluateGmr<float>(model.viewFloat(), epsilon, rho), GmrStatus::kOk) << epsilon.transpose();
    ASSERT_TRUE(rho.allFinite()) << epsilon.transpose();
    ASSERT_EQ(detail::evaluateGmrWith<!kGmrScalarKernel>(model.viewFloat(), epsilon, rho_other), GmrStatus::kOk);
    ASSERT_TRUE(rho_other.allFinite()) << epsilon.transpose();
  }
}

// The two kernels differ only by rounding: the scalar one skips exact zeros of C⁻¹, sums the
// gain product column by column and uses expNonPositive().
TEST(Gmr, ScalarAndVectorKernelsAgree) {
  double worst = 0;
  for (int k : {1, 3, 11, 15}) {
    const testing::RandomGmr model = testing::makeRandomGmr(k, 101u + k);
    std::mt19937 rng(k);
    std::normal_distribution<double> normal(0.0, 2.0);
    for (int trial = 0; trial < 500; ++trial) {
      Vec6d standardized;
      for (int i = 0; i < 6; ++i) standardized(i) = normal(rng);
      const Vec6f epsilon = rawInput(model, standardized).cast<float>();
      Vec6f vector_out, scalar_out;
      ASSERT_EQ(detail::evaluateGmrWith<false>(model.viewFloat(), epsilon, vector_out), GmrStatus::kOk);
      ASSERT_EQ(detail::evaluateGmrWith<true>(model.viewFloat(), epsilon, scalar_out), GmrStatus::kOk);
      const double scale = outputScale(model) * (1 + standardized.squaredNorm());
      worst = std::max(worst, double((vector_out - scalar_out).cwiseAbs().maxCoeff()) / scale);
    }
  }
  EXPECT_LT(worst, 1e-5);
  EXPECT_GT(worst, 0.0);  // they are different code: identical results would mean one kernel was tested twice
}

// expNonPositive() over its whole range [−60, 0] against exp in double: within 2 ulp of float.
TEST(Gmr, FastExpIsWithinTwoUlp) {
  double worst_ulps = 0;
  for (int i = 0; i <= 600000; ++i) {
    const float x = -60.0f * float(i) / 600000.0f;
    const double exact = std::exp(double(x));
    const float got = detail::expNonPositive(x);
    ASSERT_TRUE(std::isfinite(got) && got > 0) << x;
    const double ulp = std::ldexp(1.0, std::ilogb(exact) - 23);  // spacing of floats near exact
    worst_ulps = std::max(worst_ulps, std::abs(double(got) - exact) / ulp);
  }
  EXPECT_EQ(detail::expNonPositive(0.0f), 1.0f);
  EXPECT_LE(worst_ulps, 2.0);
  std::printf("expNonPositive: worst %.2f ulp over [-60, 0]\n", worst_ulps);
}

TEST(Gmr, EmptyModelIsReportedAndGivesZero) {
  GmrViewT<float> empty;
  Vec6f rho = Vec6f::Constant(1);
  EXPECT_EQ(evaluateGmr<float>(empty, Vec6f(Vec6f::Zero()), rho), GmrStatus::kNoModel);
  EXPECT_TRUE(rho.isZero(0));
}

}  // namespace
}  // namespace ilvs
