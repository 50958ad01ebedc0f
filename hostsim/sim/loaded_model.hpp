// A model file (model_export's JSON) turned into firmware tables at run time: what `--model` loads
// in ilvs-sim and ilvs-experiments, and what a DAgger round or an ablation variant drives with.
// The tables are those `ilvs-export compile` would write (every value rounded to float), held as
// the firmware's Scalar. Not copyable: the view points into it.
#pragma once

#include <memory>
#include <string>

#include "ilvs/model.hpp"
#include "model_codegen.hpp"
#include "model_file.hpp"

namespace ilvs::sim {

class LoadedModel {
 public:
  // Throws model_export::FormatError or TrainingError (a file the firmware would refuse is refused).
  explicit LoadedModel(const model_export::ModelFile& file);
  static std::unique_ptr<LoadedModel> fromFile(const std::string& path);
  LoadedModel(const LoadedModel&) = delete;
  LoadedModel& operator=(const LoadedModel&) = delete;

  const ModelView& view() const { return view_; }

 private:
  GeometryTables geometry_{};
  codegen::GmrTables<Scalar> gmr_;
  codegen::GmrTables<Scalar, kIlvsPlusInputDim, kIlvsPlusOutputDim> plus_gmr_;
  IlvsPlusTables plus_{};
  ModelView view_;
};

}  // namespace ilvs::sim
