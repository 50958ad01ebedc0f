// ILVS+ training (firmware control_law.hpp, CompensationMode::kIlvsPlus): samples of the states
// ILVS+'s two filters reach in the simulation, labelled with the truth, and the GMM of its trust
// τ(ε, Δ) in the slow filter fitted on them. File format: docs/model_export.md ("ILVS+ samples").
//
// A sample, at a control step where a camera frame arrived: ε = L̂⁺ e, the fast and the slow
// filters' estimates d̂_f, d̂_s of the target's motion, and the oracle's compensation ρ* = −L̂⁺ ∂e/∂t
// (paper eq. 3's feedforward, from the simulation's truth: the motion itself is d = −ρ*). The
// regression learns, on x = (ε, Δ = d̂_f − d̂_s),
//   τ* = ‖d̂_f − d‖² / (‖d̂_f − d‖² + ‖d̂_s − d‖²)   (each axis over its measurement noise σ)
// the blend of the two estimates that is closest to the truth when their errors are independent:
// 1 where the slow one is right, 0 where the fast one is.
//
// Error contract: readPlusSamples() throws FormatError naming the file and the line; training
// throws TrainingError saying what is wrong. Deterministic for a given seed.
#pragma once

#include <iosfwd>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "demonstrations.hpp"
#include "model_file.hpp"
#include "model_selection.hpp"

namespace ilvs::model_export {

inline constexpr const char* kPlusSamplesMagic = "# ilvs-plus-samples 2";

using Vector6d = Eigen::Matrix<double, kTwistDim, 1>;

struct PlusSample {
  double t_s = 0;
  int demo = 0;
  Vector6d epsilon = Vector6d::Zero();    // ε = L̂⁺ e [m, rad]
  Vector6d fast = Vector6d::Zero();       // d̂_f [m/s, rad/s]
  Vector6d slow = Vector6d::Zero();       // d̂_s
  Vector6d rho = Vector6d::Zero();        // ρ* = −L̂⁺ ∂e/∂t, the oracle's [m/s, rad/s]
  // The trust's input x as the firmware's law formed it (raw (ε, Δ) or in units of the noise), and
  // the law's estimate of the sensor: corner noise σ̂ [px], the set's age at arrival, the period [s].
  Eigen::Matrix<double, kIlvsPlusInputDim, 1> input = Eigen::Matrix<double, kIlvsPlusInputDim, 1>::Zero();
  double noise_px = 0, latency_s = 0, period_s = 0;
};

struct PlusSamples {
  DemoMetadata metadata;                   // λ, Z*, camera, s*, tag size, source
  IlvsPlusTablesT<double> filters{};       // the filters the samples were recorded behind (fade unused);
                                           // filters.input_normalized: how the samples' x was formed
  std::vector<PlusSample> samples;
  std::vector<int> demoIds() const;
};

PlusSamples readPlusSamples(const std::string& path);
PlusSamples parsePlusSamples(const std::string& text, const std::string& name);
std::string formatPlusSamples(const PlusSamples& samples);
void writePlusSamples(const std::string& path, const PlusSamples& samples);
// The union of several files recorded behind the same filters and geometry (DAgger rounds);
// demonstration ids are renumbered so they stay distinct.
PlusSamples mergePlusSamples(const std::vector<PlusSamples>& parts);

struct PlusTrainOptions {
  TrainOptions base;                  // EM options and scale floor, as for the paper's GMM
  int folds = 5;                      // K is chosen by this many folds over the demonstrations
  double fade_full_quantile = 0.02;   // full weight from this quantile of the training inputs' log p(x)
  double fade_width = 6.9;            // zero weight this many nats below it (p(x) 1000 times lower)
};

// The paper's training set (eq. 7) from ILVS+ samples: ε as recorded, ρ = ρ* = −L̂⁺ ∂e/∂t, the
// oracle's feedforward (eq. 3), which is what ρ = v + λ L̂⁺ e is on the oracle's own runs. Trains
// the paper's GMM on the oracle's envelope runs (round 0 of the ILVS+ plan).
TrainingSet paperTrainingSet(const PlusSamples& samples);

// The label τ* of a sample (above), given the filters' measurement variances.
double trustLabel(const PlusSample& sample, const IlvsPlusTablesT<double>& filters);

// N × 13: x (the law's, PlusSample::input), then τ*; and the demonstration of each row.
SampleMatrix plusJoint(const PlusSamples& samples, std::vector<int>* demo_of_row = nullptr);

// Fits the GMM with K components, fills the filters and the fade. `samples` must hold at least
// 2 samples per free parameter's worth (TrainingError otherwise).
IlvsPlusModel trainIlvsPlus(const PlusSamples& samples, int components, const PlusTrainOptions& options);

// The trust τ(x) and log p(x) through the firmware's evaluator (double; τ not yet clamped to [0, 1]).
class PlusPredictor {
 public:
  explicit PlusPredictor(const IlvsPlusModel& model);
  double predict(const Eigen::Matrix<double, kIlvsPlusInputDim, 1>& x, double* log_density = nullptr) const;

 private:
  codegen::ModelData data_;
};

// RMS over the samples of τ(x) − τ*.
double plusPredictionRmse(const IlvsPlusModel& model, const PlusSamples& samples);

// K from `k_min`..`k_max` by the mean held-out RMSE over `options.folds` folds of whole
// demonstrations; rows in the same layout as the paper's selection (lodo_rmse holds the fold RMSE).
// `chosen_model`, if given, receives the chosen K's fit on all the samples (trainIlvsPlus's result,
// fitted during the search anyway).
Selection selectPlusComponents(const PlusSamples& samples, int k_min, int k_max, const PlusTrainOptions& options,
                               std::ostream* log, IlvsPlusModel* chosen_model = nullptr);

}  // namespace ilvs::model_export
