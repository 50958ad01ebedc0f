// Demonstrations of the oracle: the data set D = {e_n^d, v_n^d} of paper eq. 6, with the metadata
// the training needs. File format: docs/model_export.md ("Demonstration file").
//
// Error contract: readDemonstrations() throws FormatError whose message names the file and the
// line ("demos.csv:17: expected 16 values, got 15"); it never returns a partial data set.
#pragma once

#include <functional>
#include <set>

#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "ilvs/types.hpp"

namespace ilvs::model_export {

class FormatError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

inline constexpr const char* kDemonstrationMagic = "# ilvs-demonstrations 1";

struct DemoMetadata {
  double lambda = 0;                             // gain of the oracle [1/s]
  double depth_m = 0;                            // Z* used for L̂⁺
  CameraIntrinsicsT<double> camera{};            // fx fy cx cy [px], width height
  Eigen::Matrix<double, kFeatureDim, 1> desired_px = Eigen::Matrix<double, kFeatureDim, 1>::Zero();  // s*
  double tag_size_m = 0;                         // 0 if not given
  std::string source;                            // free text: who recorded it, how
};

struct DemoSample {
  double t_s = 0;
  int demo = 0;
  Eigen::Matrix<double, kFeatureDim, 1> e_px = Eigen::Matrix<double, kFeatureDim, 1>::Zero();  // e = s − s*
  Eigen::Matrix<double, kTwistDim, 1> v = Eigen::Matrix<double, kTwistDim, 1>::Zero();  // commanded twist (v, ω)
};

struct Demonstrations {
  DemoMetadata metadata;
  std::vector<DemoSample> samples;
  std::vector<int> demoIds() const;  // sorted, unique
};

Demonstrations readDemonstrations(const std::string& path);
Demonstrations parseDemonstrations(const std::string& text, const std::string& name);
void writeDemonstrations(const std::string& path, const Demonstrations& demos);

// The whole file as bytes; FormatError "PATH: cannot open" if it cannot be read.
std::string readTextFile(const std::string& path);

// Intrinsics from (fx fy cx cy width height); returns an empty string, or what is wrong.
std::string cameraFromValues(const double (&values)[6], CameraIntrinsicsT<double>& camera);

// Hex SHA-256 of a file's bytes (identifies the training data in a model file).
std::string fileSha256(const std::string& path);
std::string formatDemonstrations(const Demonstrations& demos);

namespace detail {
// "NAME:LINE: message" errors of a text file.
class LineError {
 public:
  LineError(const std::string& name, int line) : prefix_(name + ":" + std::to_string(line) + ": ") {}
  [[noreturn]] void fail(const std::string& message) const { throw FormatError(prefix_ + message); }

 private:
  std::string prefix_;
};

// A table of samples in this file's layout: a magic first line, "# key: value" metadata (the
// geometry of DemoMetadata, plus what `extra_key` accepts), a column header starting
// "time_s,demo", then rows of numbers; time never goes backwards within a demonstration.
struct SampleTableSchema {
  const char* magic = "";
  const char* what = "";     // "ilvs demonstration", for messages
  const char* columns = "";  // the header line
  std::set<std::string> extra_required;
  std::string extra_keys;    // ", a, b": the known extra keys, for messages
  // Parses one extra metadata line; false if the key is unknown.
  std::function<bool(const std::string& key, const std::string& value, const LineError& where)> extra_key;
  std::function<void(const std::vector<double>& values)> row;  // one row, every value finite
};
DemoMetadata parseSampleTable(const std::string& text, const std::string& name, const SampleTableSchema& schema);
std::string formatMetadata(const DemoMetadata& metadata);  // the "# key: value" lines
std::vector<double> parseValues(const std::string& text, std::size_t count, const LineError& where, const std::string& what);
}  // namespace detail

}  // namespace ilvs::model_export
