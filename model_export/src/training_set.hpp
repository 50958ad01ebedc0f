// The training set T = {ε_n^d, ρ_n^d} of paper eq. 7, built from demonstrations:
//   ε = L̂⁺ e,   ρ = v + λ L̂⁺ e,
// with L̂⁺ the constant value at s*, Z* computed by the firmware's own code (interaction.hpp).
// And the per-dimension standardization the GMM is fitted in.
#pragma once

#include <map>
#include <vector>

#include <Eigen/Core>

#include "demonstrations.hpp"
#include "gmm_em.hpp"
#include "ilvs/model.hpp"

namespace ilvs::model_export {

inline constexpr int kJointDim = 12;  // (ε, ρ)

struct TrainingSet {
  SampleMatrix joint;                  // N × 12: ε (6) then ρ (6), raw units [m, rad, m/s, rad/s]
  std::vector<int> demo_of_row;        // demonstration id of each row
  GeometryTablesT<double> geometry{};  // s*, Z*, λ, camera and L̂⁺, from the demonstrations' metadata
};

TrainingSet buildTrainingSet(const Demonstrations& demos);

// s*, Z*, λ, camera and L̂⁺ of a data file's metadata (TrainingError if L̂ is rank-deficient).
GeometryTablesT<double> geometryOf(const DemoMetadata& metadata);

// The rows of `set` whose demonstration is (or is not) `demo`.
TrainingSet selectDemos(const TrainingSet& set, int demo, bool keep);
// The rows whose demonstration's fold (`fold_of_demo`, every demonstration of `set`) is (or is not) `fold`.
TrainingSet selectFold(const TrainingSet& set, const std::map<int, int>& fold_of_demo, int fold, bool keep);

// x_std = (x − shift) / scale, per dimension.
struct Scaling {
  Eigen::VectorXd shift = Eigen::VectorXd::Zero(kJointDim);
  Eigen::VectorXd scale = Eigen::VectorXd::Ones(kJointDim);
};

// Mean and standard deviation per dimension, each scale floored at `floor_fraction` of the
// largest scale in its group (ε or ρ): demonstrations that barely rotate give near-constant
// dimensions, and dividing by their ~1e-12 spread would turn image noise into huge commands.
Scaling fitScaling(const SampleMatrix& joint, double floor_fraction);
SampleMatrix standardize(const SampleMatrix& joint, const Scaling& scaling);

}  // namespace ilvs::model_export
