#include "demonstrations.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include <openssl/evp.h>

namespace ilvs::model_export {

namespace {

const char* const kColumns =
    "time_s,demo,e0_px,e1_px,e2_px,e3_px,e4_px,e5_px,e6_px,e7_px,vx_mps,vy_mps,vz_mps,wx_radps,wy_radps,wz_radps";

std::string trim(const std::string& text) {
  const auto first = text.find_first_not_of(" \t\r");
  if (first == std::string::npos) return "";
  const auto last = text.find_last_not_of(" \t\r");
  return text.substr(first, last - first + 1);
}

using detail::LineError;

double parseNumber(const std::string& token, const LineError& where, const std::string& what) {
  const std::string t = trim(token);
  char* end = nullptr;
  const double value = std::strtod(t.c_str(), &end);
  if (t.empty() || end != t.c_str() + t.size()) where.fail(what + ": '" + t + "' is not a number");
  if (!std::isfinite(value)) where.fail(what + ": '" + t + "' is not finite");
  return value;
}

std::vector<double> parseNumbers(const std::string& text, std::size_t count, const LineError& where,
                                 const std::string& what) {
  std::istringstream in(text);
  std::vector<double> values;
  std::string token;
  while (in >> token) values.push_back(parseNumber(token, where, what));
  if (values.size() != count) {
    where.fail(what + ": expected " + std::to_string(count) + " values, got " + std::to_string(values.size()));
  }
  return values;
}

std::vector<std::string> splitCsv(const std::string& line) {
  std::vector<std::string> fields;
  std::string field;
  std::istringstream in(line);
  while (std::getline(in, field, ',')) fields.push_back(field);
  if (!line.empty() && line.back() == ',') fields.emplace_back();
  return fields;
}

}  // namespace

std::vector<int> Demonstrations::demoIds() const {
  std::set<int> ids;
  for (const auto& s : samples) ids.insert(s.demo);
  return {ids.begin(), ids.end()};
}

namespace detail {

DemoMetadata parseSampleTable(const std::string& text, const std::string& name, const SampleTableSchema& schema) {
  DemoMetadata metadata;
  std::istringstream in(text);
  std::string raw;
  int line_number = 0;
  bool header_seen = false;
  int rows = 0;
  std::set<std::string> keys_seen;
  std::map<int, double> last_time_of_demo;
  std::set<std::string> required = {"lambda", "depth_m", "camera_px", "desired_px"};
  required.insert(schema.extra_required.begin(), schema.extra_required.end());
  const std::vector<std::string> columns = splitCsv(schema.columns);

  while (std::getline(in, raw)) {
    ++line_number;
    const LineError where(name, line_number);
    const std::string line = trim(raw);
    if (line_number == 1) {
      if (line != schema.magic) where.fail(std::string("not an ") + schema.what + " file: the first line must be '" + schema.magic + "'");
      continue;
    }
    if (line.empty()) continue;
    if (line[0] == '#') {
      if (header_seen) where.fail("metadata after the column header");
      const std::string body = trim(line.substr(1));
      const auto colon = body.find(':');
      if (colon == std::string::npos) where.fail("metadata must be '# key: value'");
      const std::string key = trim(body.substr(0, colon));
      const std::string value = trim(body.substr(colon + 1));
      if (!keys_seen.insert(key).second) where.fail("metadata '" + key + "' given twice");
      if (key == "lambda") {
        metadata.lambda = parseNumbers(value, 1, where, key)[0];
        if (metadata.lambda <= 0) where.fail("lambda must be positive");
      } else if (key == "depth_m") {
        metadata.depth_m = parseNumbers(value, 1, where, key)[0];
        if (metadata.depth_m <= 0) where.fail("depth_m must be positive");
      } else if (key == "tag_size_m") {
        metadata.tag_size_m = parseNumbers(value, 1, where, key)[0];
        if (metadata.tag_size_m <= 0) where.fail("tag_size_m must be positive");
      } else if (key == "camera_px") {
        const auto v = parseNumbers(value, 6, where, "camera_px (fx fy cx cy width height)");
        const double values[6] = {v[0], v[1], v[2], v[3], v[4], v[5]};
        const std::string wrong = cameraFromValues(values, metadata.camera);
        if (!wrong.empty()) where.fail("camera_px: " + wrong);
      } else if (key == "desired_px") {
        const auto v = parseNumbers(value, kFeatureDim, where, "desired_px (u0 v0 ... u3 v3)");
        for (int i = 0; i < kFeatureDim; ++i) metadata.desired_px(i) = v[static_cast<std::size_t>(i)];
      } else if (key == "source") {
        metadata.source = value;
      } else if (!schema.extra_key || !schema.extra_key(key, value, where)) {
        where.fail("unknown metadata '" + key + "' (known: lambda, depth_m, camera_px, desired_px, tag_size_m, source" +
                   schema.extra_keys + ")");
      }
      continue;
    }
    if (!header_seen) {
      for (const auto& key : required) {
        if (!keys_seen.count(key)) where.fail("metadata '" + key + "' is missing before the column header");
      }
      if (line != schema.columns) where.fail(std::string("the column header must be '") + schema.columns + "'");
      header_seen = true;
      continue;
    }
    const auto fields = splitCsv(line);
    if (fields.size() != columns.size()) {
      where.fail("expected " + std::to_string(columns.size()) + " values, got " + std::to_string(fields.size()));
    }
    std::vector<double> values(fields.size());
    for (std::size_t i = 0; i < fields.size(); ++i) values[i] = parseNumber(fields[i], where, columns[i]);
    const double demo = values[1];  // every table starts time_s, demo
    if (demo < 0 || demo != std::floor(demo) || demo > 1e6) where.fail("demo must be a whole number ≥ 0");
    const auto last = last_time_of_demo.find(static_cast<int>(demo));
    if (last != last_time_of_demo.end() && values[0] < last->second) {
      where.fail("time goes backwards in demonstration " + std::to_string(static_cast<int>(demo)));
    }
    last_time_of_demo[static_cast<int>(demo)] = values[0];
    schema.row(values);
    ++rows;
  }
  if (line_number == 0) throw FormatError(name + ": empty file");
  if (!header_seen) throw FormatError(name + ":" + std::to_string(line_number) + ": no column header");
  if (rows == 0) throw FormatError(name + ":" + std::to_string(line_number) + ": no samples");
  return metadata;
}

std::string formatMetadata(const DemoMetadata& m) {
  std::ostringstream out;
  out.precision(10);
  if (!m.source.empty()) out << "# source: " << m.source << "\n";
  out << "# lambda: " << m.lambda << "\n# depth_m: " << m.depth_m << "\n";
  if (m.tag_size_m > 0) out << "# tag_size_m: " << m.tag_size_m << "\n";
  out << "# camera_px: " << m.camera.fx_px << " " << m.camera.fy_px << " " << m.camera.cx_px << " " << m.camera.cy_px
      << " " << m.camera.width_px << " " << m.camera.height_px << "\n# desired_px:";
  for (int i = 0; i < kFeatureDim; ++i) out << " " << m.desired_px(i);
  out << "\n";
  return out.str();
}

std::vector<double> parseValues(const std::string& text, std::size_t count, const LineError& where, const std::string& what) {
  return parseNumbers(text, count, where, what);
}

}  // namespace detail

Demonstrations parseDemonstrations(const std::string& text, const std::string& name) {
  Demonstrations demos;
  detail::SampleTableSchema schema;
  schema.magic = kDemonstrationMagic;
  schema.what = "ilvs demonstration";
  schema.columns = kColumns;
  schema.row = [&demos](const std::vector<double>& v) {
    DemoSample sample;
    sample.t_s = v[0];
    sample.demo = static_cast<int>(v[1]);
    for (int i = 0; i < kFeatureDim; ++i) sample.e_px(i) = v[static_cast<std::size_t>(2 + i)];
    for (int i = 0; i < kTwistDim; ++i) sample.v(i) = v[static_cast<std::size_t>(2 + kFeatureDim + i)];
    demos.samples.push_back(sample);
  };
  demos.metadata = detail::parseSampleTable(text, name, schema);
  return demos;
}

std::string readTextFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw FormatError(path + ": cannot open");
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

std::string cameraFromValues(const double (&v)[6], CameraIntrinsicsT<double>& camera) {
  if (!(v[0] > 0 && v[1] > 0)) return "fx and fy must be positive";
  for (int i : {4, 5}) {
    if (!(v[i] >= 1 && v[i] <= 65535 && v[i] == std::floor(v[i]))) {
      return "width and height must be whole numbers of pixels in 1..65535";
    }
  }
  camera = {v[0], v[1], v[2], v[3], static_cast<std::uint16_t>(v[4]), static_cast<std::uint16_t>(v[5])};
  return "";
}

Demonstrations readDemonstrations(const std::string& path) { return parseDemonstrations(readTextFile(path), path); }

std::string formatDemonstrations(const Demonstrations& demos) {
  std::ostringstream out;
  out.precision(10);
  out << kDemonstrationMagic << "\n" << detail::formatMetadata(demos.metadata) << kColumns << "\n";
  for (const auto& s : demos.samples) {
    out << s.t_s << "," << s.demo;
    for (int i = 0; i < kFeatureDim; ++i) out << "," << s.e_px(i);
    for (int i = 0; i < kTwistDim; ++i) out << "," << s.v(i);
    out << "\n";
  }
  return out.str();
}

void writeDemonstrations(const std::string& path, const Demonstrations& demos) {
  std::ofstream out(path, std::ios::binary);
  out << formatDemonstrations(demos);
  if (!out) throw FormatError(path + ": cannot write");
}

std::string fileSha256(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw FormatError(path + ": cannot open");
  EVP_MD_CTX* context = EVP_MD_CTX_new();
  EVP_DigestInit_ex(context, EVP_sha256(), nullptr);
  char buffer[1 << 16];
  while (in) {
    in.read(buffer, sizeof buffer);
    EVP_DigestUpdate(context, buffer, static_cast<std::size_t>(in.gcount()));
  }
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int length = 0;
  EVP_DigestFinal_ex(context, digest, &length);
  EVP_MD_CTX_free(context);
  std::string hex;
  for (unsigned int i = 0; i < length; ++i) {
    char byte[3];
    std::snprintf(byte, sizeof byte, "%02x", digest[i]);
    hex += byte;
  }
  return hex;
}

}  // namespace ilvs::model_export
