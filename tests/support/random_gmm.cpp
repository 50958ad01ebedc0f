#include "random_gmm.hpp"

#include <stdexcept>

namespace ilvs::testing {

RandomGmr makeRandomGmr(int components, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(0.5, 2.0);
  RandomGmr out;
  double weight_sum = 0;
  for (int k = 0; k < components; ++k) {
    Eigen::Matrix<double, 12, 1> mean;
    for (int i = 0; i < 12; ++i) mean(i) = 1.5 * normal(rng);
    Eigen::Matrix<double, 12, 12> a;
    for (int i = 0; i < 12; ++i)
      for (int j = 0; j < 12; ++j) a(i, j) = 0.3 * normal(rng);
    const Eigen::Matrix<double, 12, 12> cov = a * a.transpose() + 0.05 * Eigen::Matrix<double, 12, 12>::Identity();
    const double w = uniform(rng);
    out.gmm.weights.push_back(w);
    out.gmm.means.push_back(mean);
    out.gmm.covariances.push_back(cov);
    weight_sum += w;
  }
  for (double& w : out.gmm.weights) w /= weight_sum;
  for (int i = 0; i < 6; ++i) {
    out.scaling.input_shift[i] = 0.01 * normal(rng);
    out.scaling.input_inv_scale[i] = 1.0 / (0.01 * uniform(rng));
    out.scaling.output_shift[i] = 0.05 * normal(rng);
    out.scaling.output_scale[i] = 0.1 * uniform(rng);
  }
  std::string error;
  if (!codegen::precomputeGmr(out.gmm, out.tables_double, &error)) throw std::runtime_error(error);
  out.tables_float = codegen::roundToFloat<float>(out.scaling, out.tables_double);
  out.tables = codegen::roundToFloat<Scalar>(out.scaling, out.tables_double);
  return out;
}

}  // namespace ilvs::testing
