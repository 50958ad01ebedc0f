// ilvs-gen-model OUTPUT.cpp — writes the default model tables (geometry only, no GMR).
//
// The numbers are the paper's set-up (Felici et al., Sec. 4.1): a 1920 × 1080 camera with a
// 69° horizontal field of view, square pixels (so fx = fy = 960 / tan(34.5°) and the vertical
// field of view is 42.3°, 0.7 % off the quoted 42°), features at depth Z* = 0.09116 m, λ = 2.
// The tag's black square is 30 mm: at Z* it spans ~460 px, well inside the 0.124 m × 0.069 m view.
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>

#include "ilvs/interaction.hpp"
#include "model_codegen.hpp"

int main(int argc, char** argv) {
  if (argc != 2 || std::string(argv[1]) == "--help") {
    std::cerr << "usage: ilvs-gen-model OUTPUT.cpp\n  writes the default model tables (geometry, L+, no GMR)\n";
    return argc == 2 ? 0 : 2;
  }
  constexpr double kPi = 3.14159265358979323846;
  const double f_px = 960.0 / std::tan(34.5 * kPi / 180.0);
  const ilvs::CameraIntrinsicsT<double> camera{f_px, f_px, 960.0, 540.0, 1920, 1080};
  ilvs::codegen::ModelData data;
  data.model_version = 1;
  if (!ilvs::makeGeometryTables<double>(camera, 0.030, 0.09116, 2.0, data.geometry)) {
    std::cerr << "ilvs-gen-model: L(s*, Z*) is rank-deficient\n";
    return 1;
  }
  data.provenance = {"Default model: geometry of the paper's set-up, no GMR (written by ilvs-gen-model)."};
  std::ofstream out(argv[1]);
  out << ilvs::codegen::generateModelSource(data, "defaultModel", "model/default_model.hpp");
  if (!out) {
    std::cerr << "ilvs-gen-model: cannot write " << argv[1] << "\n";
    return 1;
  }
  std::printf("ilvs-gen-model: wrote %s (CRC-32 0x%08X)\n", argv[1], ilvs::codegen::tablesCrc(data));
  return 0;
}
