// Random full-covariance GMMs over (ε, ρ) for the firmware's GMR tests and benchmarks.
#pragma once

#include <random>

#include "model_codegen.hpp"

namespace ilvs::testing {

struct RandomGmr {
  codegen::GmmJoint gmm;                             // on standardized data
  GmrScalingT<double> scaling{};                     // raw ↔ standardized
  std::vector<GmrComponentT<double>> tables_double;  // precomputed from gmm
  codegen::GmrTables<float> tables_float;            // the same, rounded to float
  codegen::GmrTables<Scalar> tables;                 // ... as the firmware build stores them

  GmrViewT<double> viewDouble() const { return {&scaling, tables_double.data(), int(tables_double.size())}; }
  GmrViewT<float> viewFloat() const { return tables_float.view(); }
};

// K components with means spread over a few standard deviations and well-conditioned random
// covariances; the raw data scale of ε is ~1e-2 and of ρ ~1e-1 (metres and m/s as in the paper).
RandomGmr makeRandomGmr(int components, std::uint32_t seed);

}  // namespace ilvs::testing
