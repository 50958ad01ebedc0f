#include "model_file.hpp"

#include <cmath>
#include <fstream>
#include <sstream>

#include <Eigen/Cholesky>

namespace ilvs::model_export {

namespace {

using nlohmann::json;

class Field {
 public:
  Field(const std::string& file, const json& value, std::string path) : file_(file), value_(value), path_(std::move(path)) {}
  [[noreturn]] void fail(const std::string& message) const {
    throw FormatError(file_ + ": " + (path_.empty() ? "" : path_ + ": ") + message);
  }
  Field at(const std::string& key) const {
    if (!value_.is_object()) fail("expected an object");
    const auto it = value_.find(key);
    if (it == value_.end()) Field(file_, value_, join(key)).fail("missing");
    return Field(file_, *it, join(key));
  }
  bool has(const std::string& key) const { return value_.is_object() && value_.contains(key); }
  Field at(std::size_t index) const { return Field(file_, value_.at(index), path_ + "[" + std::to_string(index) + "]"); }
  std::size_t arraySize(std::size_t expected) const {
    if (!value_.is_array()) fail("expected an array");
    if (expected != 0 && value_.size() != expected) {
      fail("expected " + std::to_string(expected) + " entries, got " + std::to_string(value_.size()));
    }
    return value_.size();
  }
  double number() const {
    if (!value_.is_number()) fail("expected a number");
    const double v = value_.get<double>();
    if (!std::isfinite(v)) fail("not finite");
    return v;
  }
  long integer() const {
    if (!value_.is_number_integer()) fail("expected a whole number");
    return value_.get<long>();
  }
  std::string text() const {
    if (!value_.is_string()) fail("expected a string");
    return value_.get<std::string>();
  }
  Eigen::VectorXd vector(std::size_t size) const {
    arraySize(size);
    Eigen::VectorXd v(static_cast<Eigen::Index>(size));
    for (std::size_t i = 0; i < size; ++i) v(static_cast<Eigen::Index>(i)) = at(i).number();
    return v;
  }
  Eigen::MatrixXd matrix(std::size_t rows, std::size_t cols) const {
    arraySize(rows);
    Eigen::MatrixXd m(static_cast<Eigen::Index>(rows), static_cast<Eigen::Index>(cols));
    for (std::size_t r = 0; r < rows; ++r) m.row(static_cast<Eigen::Index>(r)) = at(r).vector(cols).transpose();
    return m;
  }
  const json& raw() const { return value_; }

 private:
  std::string join(const std::string& key) const { return path_.empty() ? key : path_ + "." + key; }
  const std::string& file_;
  const json& value_;
  std::string path_;
};

json vectorJson(const Eigen::VectorXd& v) { return json(std::vector<double>(v.data(), v.data() + v.size())); }

json matrixJson(const Eigen::MatrixXd& m) {
  json rows = json::array();
  for (Eigen::Index r = 0; r < m.rows(); ++r) rows.push_back(vectorJson(m.row(r).transpose()));
  return rows;
}

}  // namespace

ModelFile parseModelFile(const std::string& text, const std::string& name) {
  json document;
  try {
    document = json::parse(text);
  } catch (const json::exception& e) {  // parse_error, and out_of_range for a number beyond double (1e400)
    throw FormatError(name + ": not valid JSON: " + e.what());
  }
  const Field root(name, document, "");
  if (root.at("format").text() != kModelFormat) root.at("format").fail(std::string("expected \"") + kModelFormat + "\"");
  if (root.at("format_version").integer() != kModelFileVersion) {
    root.at("format_version").fail("this tool reads version " + std::to_string(kModelFileVersion));
  }
  ModelFile model;
  const long version = root.at("model_version").integer();
  if (version < 0 || version > 0xFFFFFFFFL) root.at("model_version").fail("must fit in 32 bits");
  model.model_version = static_cast<std::uint32_t>(version);
  if (root.at("covariance_type").text() != "full") root.at("covariance_type").fail("only \"full\" is supported");

  const Field weights = root.at("weights");
  const std::size_t k = weights.arraySize(0);
  if (k == 0) weights.fail("at least one component is needed");
  if (k > static_cast<std::size_t>(kGmrMaxComponents)) {
    weights.fail(std::to_string(k) + " components; the firmware holds at most " + std::to_string(kGmrMaxComponents));
  }
  model.gmm.weights = weights.vector(k);
  for (std::size_t i = 0; i < k; ++i) {
    if (!(model.gmm.weights(static_cast<Eigen::Index>(i)) > 0)) weights.at(i).fail("weights must be positive");
  }
  if (std::abs(model.gmm.weights.sum() - 1.0) > 1e-6) weights.fail("weights must sum to 1");
  const Field means = root.at("means");
  const Field covariances = root.at("covariances");
  means.arraySize(k);
  covariances.arraySize(k);
  for (std::size_t i = 0; i < k; ++i) {
    model.gmm.means.push_back(means.at(i).vector(kJointDim));
    const Eigen::MatrixXd cov = covariances.at(i).matrix(kJointDim, kJointDim);
    if (!cov.isApprox(cov.transpose(), 1e-9)) covariances.at(i).fail("not symmetric");
    if (Eigen::LLT<Eigen::MatrixXd>(cov).info() != Eigen::Success) covariances.at(i).fail("not positive definite");
    model.gmm.covariances.push_back(cov);
  }

  const Field scaling = root.at("scaling");
  model.scaling.shift = scaling.at("shift").vector(kJointDim);
  model.scaling.scale = scaling.at("scale").vector(kJointDim);
  for (int i = 0; i < kJointDim; ++i) {
    if (!(model.scaling.scale(i) > 0)) scaling.at("scale").at(std::size_t(i)).fail("scales must be positive");
  }

  const Field meta = root.at("metadata");
  DemoMetadata& m = model.metadata;
  m.lambda = meta.at("lambda").number();
  m.depth_m = meta.at("depth_m").number();
  if (!(m.lambda > 0)) meta.at("lambda").fail("must be positive");
  if (!(m.depth_m > 0)) meta.at("depth_m").fail("must be positive");
  const Field camera = meta.at("camera_px");
  const Eigen::VectorXd c = camera.vector(6);
  const double values[6] = {c(0), c(1), c(2), c(3), c(4), c(5)};
  const std::string wrong = cameraFromValues(values, m.camera);
  if (!wrong.empty()) camera.fail(wrong);
  m.desired_px = meta.at("desired_px").vector(kFeatureDim);
  m.tag_size_m = meta.has("tag_size_m") ? meta.at("tag_size_m").number() : 0.0;
  if (meta.has("source")) m.source = meta.at("source").text();
  if (root.has("training")) {
    const Field training = root.at("training");
    if (training.has("data_sha256")) training.at("data_sha256").text();  // compile copies it into the header
    model.training = training.raw();
  }
  return model;
}

ModelFile readModelFile(const std::string& path) { return parseModelFile(readTextFile(path), path); }

json toJson(const ModelFile& model) {
  json document;
  document["format"] = kModelFormat;
  document["format_version"] = kModelFileVersion;
  document["model_version"] = model.model_version;
  document["covariance_type"] = "full";
  document["n_components"] = model.gmm.components();
  document["weights"] = vectorJson(model.gmm.weights);
  document["means"] = json::array();
  document["covariances"] = json::array();
  for (int k = 0; k < model.gmm.components(); ++k) {
    document["means"].push_back(vectorJson(model.gmm.means[static_cast<std::size_t>(k)]));
    document["covariances"].push_back(matrixJson(model.gmm.covariances[static_cast<std::size_t>(k)]));
  }
  document["scaling"] = {{"shift", vectorJson(model.scaling.shift)}, {"scale", vectorJson(model.scaling.scale)}};
  const DemoMetadata& m = model.metadata;
  document["metadata"] = {
      {"lambda", m.lambda},
      {"depth_m", m.depth_m},
      {"camera_px", {m.camera.fx_px, m.camera.fy_px, m.camera.cx_px, m.camera.cy_px, m.camera.width_px, m.camera.height_px}},
      {"desired_px", vectorJson(m.desired_px)},
  };
  if (m.tag_size_m > 0) document["metadata"]["tag_size_m"] = m.tag_size_m;
  if (!m.source.empty()) document["metadata"]["source"] = m.source;
  document["training"] = model.training;
  return document;
}

void writeModelFile(const std::string& path, const ModelFile& model) {
  std::ofstream out(path, std::ios::binary);
  out << toJson(model).dump(1) << "\n";
  if (!out) throw FormatError(path + ": cannot write");
}

}  // namespace ilvs::model_export
