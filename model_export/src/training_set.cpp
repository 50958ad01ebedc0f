#include "training_set.hpp"

#include <algorithm>
#include <cmath>

#include "ilvs/interaction.hpp"

namespace ilvs::model_export {

GeometryTablesT<double> geometryOf(const DemoMetadata& m) {
  GeometryTablesT<double> geometry{};
  if (!makeGeometryTables<double>(m.camera, m.desired_px, m.depth_m, m.lambda, m.tag_size_m, geometry)) {
    throw TrainingError("the interaction matrix at the desired features is rank-deficient: check desired_px and depth_m");
  }
  return geometry;
}

TrainingSet buildTrainingSet(const Demonstrations& demos) {
  const DemoMetadata& m = demos.metadata;
  TrainingSet set;
  set.geometry = geometryOf(m);
  const Eigen::Map<const Eigen::Matrix<double, kTwistDim, kFeatureDim, Eigen::RowMajor>> lplus(&set.geometry.lplus[0][0]);
  set.joint.resize(static_cast<Eigen::Index>(demos.samples.size()), kJointDim);
  set.demo_of_row.reserve(demos.samples.size());
  Eigen::Index row = 0;
  for (const DemoSample& s : demos.samples) {
    const Eigen::Matrix<double, kTwistDim, 1> epsilon = lplus * s.e_px;  // ε = L̂⁺ e
    set.joint.row(row).head<kTwistDim>() = epsilon.transpose();
    set.joint.row(row).tail<kTwistDim>() = (s.v + m.lambda * epsilon).transpose();  // ρ = v + λ L̂⁺ e
    set.demo_of_row.push_back(s.demo);
    ++row;
  }
  return set;
}

namespace {
template <typename Keep>
TrainingSet selectRows(const TrainingSet& set, Keep keep) {
  TrainingSet out;
  out.geometry = set.geometry;
  std::vector<Eigen::Index> rows;
  for (std::size_t i = 0; i < set.demo_of_row.size(); ++i) {
    if (keep(set.demo_of_row[i])) rows.push_back(static_cast<Eigen::Index>(i));
  }
  out.joint.resize(static_cast<Eigen::Index>(rows.size()), kJointDim);
  for (std::size_t i = 0; i < rows.size(); ++i) {
    out.joint.row(static_cast<Eigen::Index>(i)) = set.joint.row(rows[i]);
    out.demo_of_row.push_back(set.demo_of_row[static_cast<std::size_t>(rows[i])]);
  }
  return out;
}
}  // namespace

TrainingSet selectDemos(const TrainingSet& set, int demo, bool keep) {
  return selectRows(set, [&](int d) { return (d == demo) == keep; });
}

TrainingSet selectFold(const TrainingSet& set, const std::map<int, int>& fold_of_demo, int fold, bool keep) {
  return selectRows(set, [&](int d) { return (fold_of_demo.at(d) == fold) == keep; });
}

Scaling fitScaling(const SampleMatrix& joint, double floor_fraction) {
  if (joint.rows() < 2) throw TrainingError("standardization needs at least 2 samples");
  Scaling scaling;
  scaling.shift = joint.colwise().mean().transpose();
  const SampleMatrix centred = joint.rowwise() - scaling.shift.transpose();
  scaling.scale = (centred.colwise().squaredNorm() / double(joint.rows())).cwiseSqrt().transpose();
  // Groups of 6: (ε, ρ) for the paper's GMM, (ε, Δ) for ILVS+'s (its trust, a 13th, stands alone).
  static const char* const kGroupNames[] = {"the first", "the second", "the third", "a later"};
  for (int group = 0; group < joint.cols() / kTwistDim; ++group) {
    auto block = scaling.scale.segment(group * kTwistDim, kTwistDim);
    const double largest = block.maxCoeff();
    if (!(largest > 0)) {
      throw TrainingError(std::string("every dimension of ") + kGroupNames[std::min(group, 3)] +
                          " group of 6 (epsilon, then rho or Delta) is constant in the training data: nothing to learn");
    }
    block = block.cwiseMax(floor_fraction * largest);
  }
  for (Eigen::Index i = (joint.cols() / kTwistDim) * kTwistDim; i < joint.cols(); ++i) {
    if (!(scaling.scale(i) > 0)) throw TrainingError("dimension " + std::to_string(i) + " is constant in the training data");
  }
  return scaling;
}

SampleMatrix standardize(const SampleMatrix& joint, const Scaling& scaling) {
  return ((joint.rowwise() - scaling.shift.transpose()).array().rowwise() / scaling.scale.transpose().array()).matrix();
}

}  // namespace ilvs::model_export
