// Reads a numeric CSV matrix (comma-separated, one row per line, no header) for the GMM tools.
#pragma once

#include <cerrno>
#include <cstdlib>
#include <fstream>
#include <string>
#include <vector>

#include "gmm_em.hpp"

namespace ilvs::model_export {

inline SampleMatrix readCsvMatrix(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw TrainingError("cannot open " + path);
  std::vector<double> values;
  long columns = -1;
  long rows = 0;
  std::string line;
  for (long line_number = 1; std::getline(in, line); ++line_number) {
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    long count = 0;
    const char* p = line.c_str();
    while (true) {
      char* end = nullptr;
      errno = 0;
      const double v = std::strtod(p, &end);
      if (end == p || errno == ERANGE) {
        throw TrainingError(path + ":" + std::to_string(line_number) + ": not a number in column " +
                            std::to_string(count));
      }
      values.push_back(v);
      ++count;
      p = end;
      while (*p == ' ' || *p == '\t' || *p == '\r') ++p;
      if (*p == ',') {
        ++p;
        continue;
      }
      if (*p == '\0') break;
      throw TrainingError(path + ":" + std::to_string(line_number) + ": unexpected character after column " +
                          std::to_string(count - 1));
    }
    if (columns < 0) columns = count;
    if (count != columns) {
      throw TrainingError(path + ":" + std::to_string(line_number) + ": " + std::to_string(count) +
                          " columns, expected " + std::to_string(columns));
    }
    ++rows;
  }
  if (rows == 0) throw TrainingError(path + ": no data");
  return Eigen::Map<const SampleMatrix>(values.data(), rows, columns);
}

}  // namespace ilvs::model_export
